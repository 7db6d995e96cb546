"""`satcompass user ...` and `satcompass token ...`: real processes, passwords on stdin."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.store import Store
from tests.conftest import ROOT


def run(*args: str, stdin: str = "", cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        input=stdin,
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=60,
    )


def call(monkeypatch: pytest.MonkeyPatch, *args: str, stdin: str = "") -> int:
    """In-process `main`, with stdin replaced by a string (not a terminal, like a pipe)."""
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    return main(list(args))


def one_line_error(p: subprocess.CompletedProcess[str]) -> str:
    assert p.returncode == 2, p
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    return lines[0]


def test_token_create_prints_the_token_alone_as_last_line(tmp_path: Path) -> None:
    db = tmp_path / "t.db"
    p = run("token", "create", "--scope", "operate", "--db", str(db), "--name", "fire control")
    assert p.returncode == 0, p.stderr
    token = p.stdout.splitlines()[-1]
    assert token.startswith("sct_") and " " not in token
    with Store(db) as s:
        tok = s.verify_token(token)
        assert tok is not None and (tok.scope, tok.name) == ("operate", "fire control")


def test_default_db_path_is_created(tmp_path: Path) -> None:
    p = run("token", "create", "--scope", "read", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    db = tmp_path / "var" / "satcompass.db"
    with Store(db) as s:
        assert s.verify_token(p.stdout.splitlines()[-1]) is not None


def test_user_add_reads_the_password_from_stdin(tmp_path: Path) -> None:
    db = tmp_path / "u.db"
    p = run("user", "add", "kim", "--role", "operator", "--db", str(db), stdin="correct horse\n")
    assert p.returncode == 0, p.stderr
    p2 = run("user", "add", "lee", "--role", "viewer", "--db", str(db), stdin="battery staple\r\n")
    assert p2.returncode == 0, p2.stderr
    with Store(db) as s:
        kim = s.verify_password("kim", "correct horse")
        assert kim is not None and kim.role == "operator"
        assert s.verify_password("lee", "battery staple") is not None


@pytest.mark.parametrize(
    ("stdin", "why"), [("", "empty"), ("\n", "empty"), ("seven77\n", "too short")]
)
def test_user_add_refuses_a_bad_password(tmp_path: Path, stdin: str, why: str) -> None:
    db = tmp_path / "u.db"
    p = run("user", "add", "kim", "--role", "operator", "--db", str(db), stdin=stdin)
    assert why in one_line_error(p)
    with Store(db) as s:
        assert s.get_user("kim") is None


def test_user_add_errors_are_one_line_exit_2(tmp_path: Path) -> None:
    db = tmp_path / "u.db"
    assert (
        run(
            "user", "add", "kim", "--role", "admin", "--db", str(db), stdin="correct horse\n"
        ).returncode
        == 0
    )
    dup = run("user", "add", "KIM", "--role", "viewer", "--db", str(db), stdin="correct horse\n")
    assert "already exists" in one_line_error(dup)
    bad_role = run("user", "add", "x", "--role", "root", "--db", str(db), stdin="correct horse\n")
    assert "invalid choice" in one_line_error(bad_role)
    no_dir = run("token", "create", "--scope", "read", "--db", "/proc/nope/x.db")
    assert "/proc/nope" in one_line_error(no_dir)
    pg = run("token", "create", "--scope", "read", "--db", "postgresql://h/db")
    assert "not supported" in one_line_error(pg)


def test_token_list_and_revoke(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    db = str(tmp_path / "t.db")
    assert (
        call(monkeypatch, "token", "create", "--scope", "read", "--db", db, "--name", "display")
        == 0
    )
    token = capsys.readouterr().out.splitlines()[-1]
    assert call(monkeypatch, "token", "list", "--db", db, "--json") == 0
    listed = json.loads(capsys.readouterr().out)
    assert [(t["id"], t["scope"], t["name"], t["revoked"]) for t in listed] == [
        (1, "read", "display", False)
    ]
    assert token not in json.dumps(listed)
    assert call(monkeypatch, "token", "revoke", "1", "--db", db) == 0
    assert call(monkeypatch, "token", "list", "--db", db) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "1\tread\tdisplay\trevoked"
    with Store(db) as s:
        assert s.verify_token(token) is None
    assert call(monkeypatch, "token", "revoke", "7", "--db", db) == 2
    assert "token 7 does not exist" in capsys.readouterr().err


def test_user_list_passwd_role_disable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    db = str(tmp_path / "u.db")
    assert (
        call(
            monkeypatch,
            "user",
            "add",
            "boss",
            "--role",
            "admin",
            "--db",
            db,
            stdin="correct horse\n",
        )
        == 0
    )
    assert (
        call(
            monkeypatch,
            "user",
            "add",
            "kim",
            "--role",
            "viewer",
            "--db",
            db,
            stdin="correct horse\n",
        )
        == 0
    )
    assert call(monkeypatch, "user", "passwd", "kim", "--db", db, stdin="battery staple\n") == 0
    assert call(monkeypatch, "user", "role", "kim", "operator", "--db", db) == 0
    assert call(monkeypatch, "user", "disable", "kim", "--db", db) == 0
    assert call(monkeypatch, "user", "disable", "boss", "--db", db) == 2  # the last admin stays
    capsys.readouterr()
    assert call(monkeypatch, "user", "list", "--db", db) == 0
    assert capsys.readouterr().out.splitlines() == ["boss\tadmin", "kim\toperator\tdisabled"]
    assert call(monkeypatch, "user", "passwd", "kim", "--db", db, stdin="short\n") == 2
    with Store(db) as s:
        assert s.verify_password("kim", "battery staple") is None  # disabled
        s.enable_user("kim", by="t")
        assert s.verify_password("kim", "battery staple") is not None
        (change,) = s.list_audit(what="user.role")
        assert change.who.startswith("cli") and change.detail == {
            "from": "viewer",
            "to": "operator",
        }
