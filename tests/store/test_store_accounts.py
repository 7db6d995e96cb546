"""The first-start admin when two processes start on one database at the same moment: the one
that loses the race neither fails nor prints a password nobody can use."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from app import auth
from app.store import Store, StoreError


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "accounts.db"


@pytest.fixture
def store(db: Path) -> Iterator[Store]:
    s = Store(db)
    yield s
    s.close()


def test_adding_a_user_whose_name_is_taken_gives_none_instead_of_a_conflict(store: Store) -> None:
    assert store.add_user_unless_taken("admin", "admin", "correct horse", by="t") is not None
    assert store.add_user_unless_taken("admin", "admin", "battery staple", by="t") is None
    assert store.add_user_unless_taken("Adm1n", "viewer", "battery staple", by="t") is None
    assert [u.name for u in store.list_users()] == ["admin"]
    assert store.verify_password("admin", "correct horse") is not None


def test_adding_a_user_unless_taken_still_refuses_a_bad_password(store: Store) -> None:
    with pytest.raises(StoreError) as e:
        store.add_user_unless_taken("kim", "operator", "short", by="t")
    assert e.value.kind == "invalid"


class _SecondProcessFirst(Store):
    """A store whose user count is taken just before another process creates the admin."""

    def __init__(self, path: Path, other: Store) -> None:
        super().__init__(path)
        self._other = other

    def count_users(self) -> int:
        n = super().count_users()
        self._other.add_user("admin", "admin", "the other process", by="bootstrap")
        return n


def test_the_process_that_loses_the_first_start_race_creates_nothing_and_prints_nothing(
    db: Path, store: Store
) -> None:
    late = _SecondProcessFirst(db, store)
    try:
        assert auth.bootstrap_admin(late, {}) is None
    finally:
        late.close()
    assert [u.name for u in store.list_users()] == ["admin"]
    assert store.verify_password("admin", "the other process") is not None
