"""The robot stores through their one interface, SQLite's files and import, and the journal."""

from __future__ import annotations

import asyncio
import json
import logging
import sqlite3
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.fleet.journal import Journal
from slipkb.service.fleet.robot_store import (
    FORMAT,
    MemoryRobotStore,
    Registered,
    Removed,
    RobotStore,
    StoredRobot,
    TaskSet,
)
from slipkb.service.fleet.sqlite_store import SqliteRobotStore, open_robot_store

#: Every store, made fresh; a test reopens it with the same factory to see what it kept.
STORES: dict[str, Callable[[Path], RobotStore]] = {
    "memory": lambda _: MemoryRobotStore(),
    "sqlite": lambda tmp: SqliteRobotStore(tmp / "robots.sqlite3"),
}


@pytest.fixture(params=sorted(STORES))
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[RobotStore]:
    made = STORES[request.param](tmp_path)
    yield made
    made.close()


def kept(store: RobotStore) -> set[tuple[str, float, str | None]]:
    return {(r.robot, r.registered, r.task) for r in store.load()}


def test_changes_are_applied_in_order(store: RobotStore) -> None:
    assert store.load() == []
    store.apply([Registered("a", 1.0), TaskSet("b", "pick", 2.0), TaskSet("a", "carry", 3.0)])
    # A task keeps the robot's registration time; registering again changes nothing.
    assert kept(store) == {("a", 1.0, "carry"), ("b", 2.0, "pick")}
    store.apply([Registered("a", 9.0), Removed("b"), Removed("nobody")])
    assert kept(store) == {("a", 1.0, "carry")}
    store.apply([Removed("a"), TaskSet("a", "pick", 5.0)])  # removed, then new again
    assert kept(store) == {("a", 5.0, "pick")}


def test_sqlite_keeps_every_committed_change_across_a_reopen(tmp_path: Path) -> None:
    path = tmp_path / "robots.sqlite3"
    store = SqliteRobotStore(path)
    store.apply([TaskSet(f"r{i}", "pick", float(i)) for i in range(100)])
    store.apply([Removed("r7")])
    store.close()
    reopened = SqliteRobotStore(path)
    try:
        assert len(reopened.load()) == 99
        assert StoredRobot("r3", 3.0, "pick") in reopened.load()
        journal_mode = reopened._db.execute("PRAGMA journal_mode").fetchone()[0]
        synchronous = reopened._db.execute("PRAGMA synchronous").fetchone()[0]
        assert (journal_mode, synchronous) == ("wal", 2)  # 2 = FULL: fsync on commit
    finally:
        reopened.close()
    # Only the database and SQLite's own log: no temporary files of ours.
    assert {p.name for p in tmp_path.iterdir()} <= {"robots.sqlite3", "robots.sqlite3-wal"}


def test_a_batch_that_fails_keeps_nothing_of_it(tmp_path: Path) -> None:
    store = SqliteRobotStore(tmp_path / "robots.sqlite3")
    try:
        store.apply([Registered("a", 1.0)])
        unstorable = TaskSet("c", object(), 3.0)  # type: ignore[arg-type]
        with pytest.raises(sqlite3.Error):
            store.apply([TaskSet("b", "pick", 2.0), unstorable])
        assert kept(store) == {("a", 1.0, None)}
    finally:
        store.close()


def test_a_second_service_cannot_open_the_same_state_file(tmp_path: Path) -> None:
    path = tmp_path / "robots.sqlite3"
    first = SqliteRobotStore(path)
    try:
        first.apply([Registered("a", 1.0)])
        with pytest.raises(KnowledgeBaseError, match="another process"):
            SqliteRobotStore(path)
    finally:
        first.close()


def test_a_file_that_is_no_database_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "robots.state"
    path.write_text('{"format": "slipkb-robot-tasks/1", "tasks": {}}')
    with pytest.raises(KnowledgeBaseError) as caught:
        open_robot_store(path)
    assert str(path) in str(caught.value) and "not a SQLite database" in str(caught.value)
    assert "ends in .json" in str(caught.value)


def test_a_json_task_file_is_imported_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    legacy = tmp_path / "robots.json"
    legacy.write_text(json.dumps({"format": FORMAT, "tasks": {"cob3": "carry", "r2": "pick"}}))
    with caplog.at_level(logging.WARNING):
        store = open_robot_store(legacy)
    try:
        assert {(r.robot, r.task) for r in store.load()} == {("cob3", "carry"), ("r2", "pick")}
        store.apply([Removed("r2")])
    finally:
        store.close()
    assert store.path == tmp_path / "robots.sqlite3"
    (line,) = [r.getMessage() for r in caplog.records if "imported" in r.getMessage()]
    assert "2 robots" in line and str(legacy) in line and str(store.path) in line
    caplog.clear()
    # The JSON file is left as it was and never read again: r2 stays removed.
    legacy.write_text(json.dumps({"format": FORMAT, "tasks": {"new": "pick"}}))
    with caplog.at_level(logging.WARNING):
        again = open_robot_store(legacy)
    try:
        assert {r.robot for r in again.load()} == {"cob3"}
    finally:
        again.close()
    assert not [r for r in caplog.records if "imported" in r.getMessage()]


def test_a_fresh_json_name_starts_an_empty_database(tmp_path: Path) -> None:
    store = open_robot_store(tmp_path / "state" / "robots.json")
    try:
        assert store.load() == []
        assert store.path == tmp_path / "state" / "robots.sqlite3"
    finally:
        store.close()


def test_a_broken_json_task_file_is_a_clear_error_and_imports_nothing(tmp_path: Path) -> None:
    legacy = tmp_path / "robots.json"
    legacy.write_text('{"format": "slipkb-robot-tasks/1", "tasks": {"cob3": 3}}')
    with pytest.raises(KnowledgeBaseError) as caught:
        open_robot_store(legacy)
    assert str(legacy) in str(caught.value)
    legacy.write_text(json.dumps({"format": FORMAT, "tasks": {"cob3": "carry"}}))
    store = open_robot_store(legacy)  # fixed: imported now
    try:
        assert [r.robot for r in store.load()] == ["cob3"]
    finally:
        store.close()


@pytest.mark.parametrize("thread", [False, True], ids=["inline", "writer-thread"])
def test_the_journal_keeps_the_order_and_flush_waits_for_the_commit(
    tmp_path: Path, thread: bool
) -> None:
    store = SqliteRobotStore(tmp_path / "robots.sqlite3")
    journal = Journal(store, thread=thread)

    async def burst() -> None:
        for i in range(300):
            journal.write(TaskSet("r", f"task{i}", 1.0))
            journal.write(TaskSet(f"r{i % 7}", f"task{i}", 1.0))
        await journal.flush()  # every write so far is committed once this returns
        assert ("r", 1.0, "task299") in kept(store)

    try:
        asyncio.run(burst())
    finally:
        journal.close()
    reopened = SqliteRobotStore(tmp_path / "robots.sqlite3")
    try:
        tasks = {r.robot: r.task for r in reopened.load()}
    finally:
        reopened.close()
    assert tasks["r"] == "task299" and tasks["r6"] == "task293"  # the last of each, in order


def test_a_failed_commit_reaches_the_one_who_waits(tmp_path: Path) -> None:
    class Broken(MemoryRobotStore):
        def apply(self, changes: object) -> None:
            raise OSError("disk full")

    journal = Journal(Broken(), thread=True)

    async def write() -> None:
        journal.write(Registered("a", 1.0))
        with pytest.raises(OSError, match="disk full"):
            await journal.flush()

    try:
        asyncio.run(write())
    finally:
        journal.close()
