"""Accounts: the users, the sessions and the API tokens, as the faces ask for them.

The faces check credentials and the console's admin pages manage users and tokens; they do it
through this object (``runtime.accounts``), never through the store. Every method blocks (it
reads or writes the store): the faces call it from a worker thread, as they called the store.
Failures are the store's (``StoreError`` of app/errors.py, a refusal by its ``kind``).
"""

from __future__ import annotations

from app import auth
from app.auth import Session
from app.store import Store
from app.store.rows import Token, User


class Accounts:
    """Users, sessions and tokens over one store, with the app's session secret."""

    def __init__(self, store: Store, session_secret: str) -> None:
        self._store = store
        self._secret = session_secret

    # ---------------------------------------------------------------------------- credentials

    def verify_token(self, plaintext: str | None) -> Token | None:
        return self._store.verify_token(plaintext)

    def session_user(self, cookie: str | None) -> tuple[User, Session] | None:
        return auth.session_user(self._store, self._secret, cookie)

    def verify_csrf(self, session: Session, submitted: str | None) -> bool:
        """Whether ``submitted`` is the CSRF token of ``session`` (no store: the secret's)."""
        return auth.verify_csrf(self._secret, session, submitted)

    def session_alive(self, session: Session) -> bool:
        return auth.session_alive(self._store, session)

    def verify_password(self, name: str, password: str) -> User | None:
        return self._store.verify_password(name, password)

    def new_session(self, user: str, *, remote: str | None = None) -> tuple[str, Session]:
        return auth.new_session(self._store, self._secret, user, remote=remote)

    def end_session(self, nonce: str, *, why: str, by: str) -> bool:
        return self._store.end_session(nonce, why=why, by=by)

    def unlocks_after(self, after_id: int) -> list[tuple[int, str, float]]:
        return self._store.unlocks_after(after_id)

    def record_unlock(self, name: str, *, by: str) -> int:
        return self._store.record_unlock(name, by=by)

    # ---------------------------------------------------------------------------- users

    def list_users(self) -> list[User]:
        return self._store.list_users()

    def add_user(self, name: str, role: str, password: str, *, by: str) -> User:
        return self._store.add_user(name, role, password, by=by)

    def set_role(self, name: str, role: str, *, by: str) -> User:
        return self._store.set_role(name, role, by=by)

    def disable_user(self, name: str, *, by: str) -> User:
        return self._store.disable_user(name, by=by)

    def enable_user(self, name: str, *, by: str) -> User:
        return self._store.enable_user(name, by=by)

    def set_password(self, name: str, password: str, *, by: str) -> User:
        return self._store.set_password(name, password, by=by)

    # ---------------------------------------------------------------------------- tokens

    def list_tokens(self, *, include_revoked: bool = True) -> list[Token]:
        return self._store.list_tokens(include_revoked=include_revoked)

    def create_token(self, *, scope: str, name: str, by: str) -> tuple[Token, str]:
        return self._store.create_token(scope=scope, name=name, by=by)

    def revoke_token(self, token_id: int, *, by: str) -> Token:
        return self._store.revoke_token(token_id, by=by)
