"""Accounts: the people who sign in (users, their roles and passwords), their server-side
sessions, the requests to lift a sign-in throttle, and the API tokens.

Theory of operation
-------------------
- Users: a name is kept NFKC-normalised and must not fold like another (`auth.fold_name`:
  case, accents, lookalike letters); the password is kept as an argon2id hash (`auth`). There
  is always an enabled admin: demoting or disabling the last one is refused (`conflict`).
- Sessions: the store keeps the SHA-256 of the cookie's session id with its user, issue and
  expiry times, and when and why it ended. A role change, a new password or disabling the user
  ends every live session of that user in the same transaction; a lookup (`live_session`) sees
  a session only while it has not ended or expired and its user is enabled.
- Sign-in blocks: the throttle itself lives in memory in the serving process (`auth.
  LoginThrottle`); `record_unlock` leaves a row in `login_unlocks` that the server polls
  (`unlocks_after`), so `satcompass user unlock` from another process lifts it.
- Tokens: only the SHA-256 of a token is kept, so the plaintext is shown once, at creation.
  `verify_token` refreshes `last_used_at` at most once a minute per token, best effort: while
  the database is locked or full, requests do not each wait out the busy timeout.
- `verify_password` costs the same for an unknown name as for a wrong password, and upgrades
  an outdated hash on success (a failed upgrade does not fail the sign-in).
"""

from __future__ import annotations

import math
import secrets
import sqlite3
import unicodedata
from contextlib import suppress
from dataclasses import replace
from functools import cached_property
from typing import Final, cast

from app import auth
from app.store.db import Db, existing, need, row
from app.store.errors import StoreError
from app.store.rows import SessionRecord, Token, User, to_session, to_token, to_user

TOKEN_TOUCH_INTERVAL_S: Final = 60.0  # last_used_at is refreshed at most this often


class Accounts(Db):
    """The users, sessions, sign-in unlock and token methods of `Store`."""

    @cached_property
    def _token_touched(self) -> dict[int, float]:
        """Token id -> when its `last_used_at` was last touched (or tried) by this process."""
        return {}

    def add_user(self, name: str, role: str, password: str, *, by: str) -> User:
        """Create a user (argon2id hash). The name is kept NFKC-normalised; `conflict` if it
        folds like an existing one (case, accents, lookalikes: see `auth.fold_name`);
        `invalid` for a bad name or role or a password the policy refuses."""
        need("name", name)
        need("by", by)
        try:
            name = auth.normalise_name(name)
        except ValueError as e:
            raise StoreError(str(e), "invalid") from None
        if role not in auth.ROLES:
            raise StoreError(f"role={role!r}: not one of {auth.ROLES}", "invalid")
        try:
            password_hash = auth.hash_password(password, name=name)
        except auth.PasswordPolicyError as e:
            raise StoreError(str(e), "invalid") from None
        now = self._clock()
        folded = auth.fold_name(name)
        with self._tx("add user") as c:
            for (other,) in c.execute("SELECT name FROM users").fetchall():
                if other.casefold() == name.casefold():
                    raise StoreError(f"user {name!r} already exists", "conflict")
                if auth.fold_name(other) == folded:
                    raise StoreError(
                        f"user name {name!r} looks like the existing user {other!r}", "conflict"
                    )
            new_id = c.execute(
                "INSERT INTO users (name, role, password_hash, created_at, created_by,"
                " password_changed_at) VALUES (?, ?, ?, ?, ?, ?)",
                (name, role, password_hash, now, by, now),
            ).lastrowid
            self._audit(c, by, "user.add", name, {"role": role})
            r = row(c, "users", new_id)
        return to_user(r)

    def add_user_unless_taken(self, name: str, role: str, password: str, *, by: str) -> User | None:
        """`add_user`, except that a name taken already (or one that folds like it) gives None
        instead of `conflict`: another process created that user at the same moment (the
        first-start admin)."""
        try:
            return self.add_user(name, role, password, by=by)
        except StoreError as e:
            if e.kind == "conflict":
                return None
            raise

    def get_user(self, name: str) -> User | None:
        with self._read("get user") as c:
            r = c.execute("SELECT * FROM users WHERE name = ?", (name,)).fetchone()
        return None if r is None else to_user(r)

    def list_users(self) -> list[User]:
        with self._read("list users") as c:
            rows = c.execute("SELECT * FROM users ORDER BY name").fetchall()
        return [to_user(r) for r in rows]

    def count_users(self) -> int:
        with self._read("count users") as c:
            return int(c.execute("SELECT COUNT(*) FROM users").fetchone()[0])

    def _user_for_change(self, c: sqlite3.Connection, name: str) -> sqlite3.Row:
        r = c.execute("SELECT * FROM users WHERE name = ?", (name,)).fetchone()
        if r is None:
            raise StoreError(f"user {name!r} does not exist", "not_found")
        return cast(sqlite3.Row, r)

    @staticmethod
    def _keep_an_admin(c: sqlite3.Connection, r: sqlite3.Row) -> None:
        if r["role"] == "admin" and not r["disabled"]:
            others = c.execute(
                "SELECT COUNT(*) FROM users WHERE role = 'admin' AND disabled = 0 AND id != ?",
                (r["id"],),
            ).fetchone()[0]
            if others == 0:
                raise StoreError(f"user {r['name']!r} is the last enabled admin", "conflict")

    def set_role(self, name: str, role: str, *, by: str) -> User:
        """Change a user's role; refuses (`conflict`) to demote the last enabled admin."""
        need("by", by)
        if role not in auth.ROLES:
            raise StoreError(f"role={role!r}: not one of {auth.ROLES}", "invalid")
        with self._tx("set role") as c:
            r = self._user_for_change(c, name)
            if role != "admin":
                self._keep_an_admin(c, r)
            c.execute("UPDATE users SET role = ? WHERE id = ?", (role, r["id"]))
            self._audit(c, by, "user.role", r["name"], {"from": r["role"], "to": role})
            if role != r["role"]:
                self._end_user_sessions(c, r["id"], "role changed")
            r = row(c, "users", r["id"])
        return to_user(r)

    def disable_user(self, name: str, *, by: str) -> User:
        """Disable a user (sign-in refused, sessions dropped); refuses the last enabled admin."""
        need("by", by)
        with self._tx("disable user") as c:
            r = self._user_for_change(c, name)
            if not r["disabled"]:
                self._keep_an_admin(c, r)
                c.execute(
                    "UPDATE users SET disabled = 1, disabled_at = ? WHERE id = ?",
                    (self._clock(), r["id"]),
                )
                self._audit(c, by, "user.disable", r["name"])
            self._end_user_sessions(c, r["id"], "user disabled")
            r = row(c, "users", r["id"])
        return to_user(r)

    def enable_user(self, name: str, *, by: str) -> User:
        need("by", by)
        with self._tx("enable user") as c:
            r = self._user_for_change(c, name)
            if r["disabled"]:
                c.execute(
                    "UPDATE users SET disabled = 0, disabled_at = NULL WHERE id = ?", (r["id"],)
                )
                self._audit(c, by, "user.enable", r["name"])
            r = row(c, "users", r["id"])
        return to_user(r)

    def set_password(self, name: str, password: str, *, by: str) -> User:
        """Replace a user's password; sessions issued before now stop being valid."""
        need("by", by)
        try:
            password_hash = auth.hash_password(password, name=name)
        except auth.PasswordPolicyError as e:
            raise StoreError(str(e), "invalid") from None
        with self._tx("set password") as c:
            r = self._user_for_change(c, name)
            c.execute(
                "UPDATE users SET password_hash = ?, password_changed_at = ? WHERE id = ?",
                (password_hash, self._clock(), r["id"]),
            )
            self._audit(c, by, "user.password", r["name"])
            self._end_user_sessions(c, r["id"], "password changed")
            r = row(c, "users", r["id"])
        return to_user(r)

    def verify_password(self, name: str, password: str) -> User | None:
        """The user when `password` is right and the user is enabled, else None. Unknown names
        cost the same time as wrong passwords. An outdated hash is upgraded on success (a
        failure to write the upgrade does not fail the sign-in)."""
        if len(password) > auth.MAX_PASSWORD_LENGTH:  # no hashing of megabytes on request
            auth.burn_verify_time("x")
            return None
        name = unicodedata.normalize("NFKC", name)
        with self._read("verify password") as c:
            r = c.execute("SELECT * FROM users WHERE name = ?", (name,)).fetchone()
        if r is None:
            auth.burn_verify_time(password)
            return None
        if not auth.verify_password(r["password_hash"], password) or r["disabled"]:
            return None
        if auth.needs_rehash(r["password_hash"]):
            new_hash = auth.hash_password(password, check_policy=False)
            with suppress(StoreError), self._tx("rehash password") as c:
                c.execute(
                    "UPDATE users SET password_hash = ? WHERE id = ? AND password_hash = ?",
                    (new_hash, r["id"], r["password_hash"]),
                )
                self._audit(c, "store", "user.rehash", r["name"])
        return to_user(r)

    # ---------------------------------------------------------------- sessions

    def create_session(
        self, name: str, sid_sha256: str, *, max_age_s: float, remote: str | None
    ) -> SessionRecord:
        """Keep a new session of user `name` (enabled), valid for `max_age_s` from now."""
        need("sid_sha256", sid_sha256)
        now = self._clock()
        with self._tx("create session") as c:
            u = self._user_for_change(c, name)
            if u["disabled"]:
                raise StoreError(f"user {u['name']!r} is disabled", "conflict")
            new_id = c.execute(
                "INSERT INTO sessions (sid_sha256, user_id, created_at, expires_at, remote)"
                " VALUES (?, ?, ?, ?, ?)",
                (sid_sha256, u["id"], now, now + max_age_s, remote),
            ).lastrowid
            r = row(c, "sessions", new_id)
        return to_session(r, u["name"])

    def live_session(self, sid_sha256: str) -> tuple[User, SessionRecord] | None:
        """The user and session for a session digest, when the session has not ended or
        expired and the user is enabled; else None."""
        with self._read("live session") as c:
            r = c.execute(
                "SELECT s.*, u.id AS u_id FROM sessions s JOIN users u ON u.id = s.user_id"
                " WHERE s.sid_sha256 = ? AND s.ended_at IS NULL AND u.disabled = 0",
                (sid_sha256,),
            ).fetchone()
            if r is None or not self._clock() < r["expires_at"]:
                return None
            u = row(c, "users", r["u_id"])
        user = to_user(u)
        return user, to_session(r, user.name)

    def end_session(self, sid_sha256: str, *, why: str, by: str) -> bool:
        """End one session (logout); False when it was not live."""
        with self._tx("end session") as c:
            n = c.execute(
                "UPDATE sessions SET ended_at = ?, ended_why = ? "
                "WHERE sid_sha256 = ? AND ended_at IS NULL",
                (self._clock(), why, sid_sha256),
            ).rowcount
            if n:
                self._audit(c, by, "session.end", by, {"why": why})
        return bool(n)

    def end_user_sessions(self, name: str, *, why: str, by: str) -> int:
        """End every live session of `name`; how many ended."""
        with self._tx("end sessions") as c:
            r = self._user_for_change(c, name)
            n = self._end_user_sessions(c, r["id"], why)
            if n:
                self._audit(c, by, "session.end", r["name"], {"why": why, "count": n})
        return n

    def _end_user_sessions(self, c: sqlite3.Connection, user_id: int, why: str) -> int:
        return int(
            c.execute(
                "UPDATE sessions SET ended_at = ?, ended_why = ? "
                "WHERE user_id = ? AND ended_at IS NULL",
                (self._clock(), why, user_id),
            ).rowcount
        )

    def count_live_sessions(self, name: str) -> int:
        with self._read("count sessions") as c:
            return int(
                c.execute(
                    "SELECT COUNT(*) FROM sessions s JOIN users u ON u.id = s.user_id"
                    " WHERE u.name = ? AND s.ended_at IS NULL AND s.expires_at > ?",
                    (name, self._clock()),
                ).fetchone()[0]
            )

    def record_unlock(self, name: str, *, by: str) -> int:
        """Ask the server to lift the sign-in throttle of `name` (every address): the row id."""
        need("name", name)
        need("by", by)
        with self._tx("unlock user") as c:
            new_id = c.execute(
                "INSERT INTO login_unlocks (name_fold, at, by) VALUES (?, ?, ?)",
                (auth.fold_name(name), self._clock(), by),
            ).lastrowid
            self._audit(c, by, "user.unlock", name)
        return int(new_id or 0)

    def unlocks_after(self, after_id: int) -> list[tuple[int, str, float]]:
        """(id, folded name, time) of the unlock requests after `after_id`, oldest first (at
        most 1000: ask again from the last id for more)."""
        with self._read("list unlocks") as c:
            rows = c.execute(
                "SELECT id, name_fold, at FROM login_unlocks WHERE id > ? ORDER BY id LIMIT 1000",
                (after_id,),
            ).fetchall()
        return [(int(r[0]), str(r[1]), float(r[2])) for r in rows]

    # ---------------------------------------------------------------- tokens

    def create_token(self, *, scope: str, name: str, by: str) -> tuple[Token, str]:
        """A new API token: (its record, the plaintext). The plaintext is not kept — only its
        SHA-256 — so this is the one time it can be shown."""
        need("name", name)
        need("by", by)
        if scope not in auth.SCOPES:
            raise StoreError(f"scope={scope!r}: not one of {auth.SCOPES}", "invalid")
        plaintext = auth.generate_token()
        with self._tx("create token") as c:
            new_id = c.execute(
                "INSERT INTO tokens (name, scope, token_sha256, created_at, created_by)"
                " VALUES (?, ?, ?, ?, ?)",
                (name, scope, auth.token_digest(plaintext), self._clock(), by),
            ).lastrowid
            self._audit(c, by, "token.create", new_id, {"name": name, "scope": scope})
            r = row(c, "tokens", new_id)
        return to_token(r), plaintext

    def verify_token(self, plaintext: str | None) -> Token | None:
        """The token's record when `plaintext` is a live (not revoked) token, else None.
        Refreshes `last_used_at` at most once a minute (best effort)."""
        if not plaintext or not plaintext.startswith(auth.TOKEN_PREFIX) or len(plaintext) > 200:
            return None
        digest = auth.token_digest(plaintext)
        with self._read("verify token") as c:
            r = c.execute("SELECT * FROM tokens WHERE token_sha256 = ?", (digest,)).fetchone()
        if r is None or r["revoked_at"] is not None:
            return None
        if not secrets.compare_digest(r["token_sha256"], digest):  # defence in depth
            return None
        now = self._clock()
        # Touch at most once per interval per token, counting attempts, not successes: while
        # the database is locked or full, requests must not each wait out busy_timeout here.
        last = max(r["last_used_at"] or -math.inf, self._token_touched.get(r["id"], -math.inf))
        if now - last >= TOKEN_TOUCH_INTERVAL_S:
            self._token_touched[r["id"]] = now
            with suppress(StoreError), self._tx("touch token") as c:
                c.execute("UPDATE tokens SET last_used_at = ? WHERE id = ?", (now, r["id"]))
                return replace(to_token(r), last_used_at=now)
        return to_token(r)

    def revoke_token(self, token_id: int, *, by: str) -> Token:
        """Revoke a token (idempotent); `not_found` for an unknown id."""
        need("by", by)
        with self._tx("revoke token") as c:
            r = existing(c, "tokens", token_id, "token")
            if r["revoked_at"] is None:
                c.execute(
                    "UPDATE tokens SET revoked_at = ?, revoked_by = ? WHERE id = ?",
                    (self._clock(), by, token_id),
                )
                self._audit(c, by, "token.revoke", token_id, {"name": r["name"]})
            r = row(c, "tokens", token_id)
        return to_token(r)

    def get_token(self, token_id: int) -> Token | None:
        return self._get("tokens", token_id, to_token, "get token")

    def list_tokens(self, *, include_revoked: bool = True) -> list[Token]:
        sql = "SELECT * FROM tokens" + ("" if include_revoked else " WHERE revoked_at IS NULL")
        with self._read("list tokens") as c:
            rows = c.execute(sql + " ORDER BY id").fetchall()
        return [to_token(r) for r in rows]
