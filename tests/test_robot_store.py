"""The robot stores through their one interface, SQLite's files and import, the journal, and
the PostgreSQL store replicas share (two instances on one database, its news, a server
restart, a bad URL)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import random
import sqlite3
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import psycopg
import pytest
from postgres import cluster, postgres_server, postgres_url  # noqa: F401
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.fleet.journal import Journal
from slipkb.service.fleet.robot_store import (
    FORMAT,
    Change,
    MemoryRobotStore,
    MotionCommanded,
    Registered,
    Removed,
    RobotStore,
    StoredCommand,
    StoredRobot,
    TaskSet,
    WorkerMoved,
)
from slipkb.service.fleet.sqlite_store import MIGRATIONS, SqliteRobotStore, open_robot_store
from slipkb.service.replicas.database import CHANNEL, StoreUnavailable
from slipkb.service.replicas.robot_store import PostgresRobotStore

#: The stores that keep what they were told across a reopen; "memory" keeps nothing.
DURABLE = ("postgresql", "sqlite")
#: What a store raises for a batch it cannot keep.
FAILED = (sqlite3.Error, StoreUnavailable)
CARRY = StoredCommand("carry", 2.5, "planner", 1_700_000_000.25)


@pytest.fixture
def opener(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[[], RobotStore]:
    """Opens the store of the test's backend; a second call opens the same data again (a
    restart, or another replica on the same database)."""
    backend = request.param
    if backend == "memory":
        return MemoryRobotStore
    if backend == "sqlite":
        return lambda: SqliteRobotStore(tmp_path / "robots.sqlite3")
    url = request.getfixturevalue("postgres_url")
    return lambda: PostgresRobotStore(url, "replica-a")


every_store = pytest.mark.parametrize("opener", ["memory", *DURABLE], indirect=True)
durable_store = pytest.mark.parametrize("opener", DURABLE, indirect=True)


@pytest.fixture
def store(opener: Callable[[], RobotStore]) -> Iterator[RobotStore]:
    made = opener()
    yield made
    made.close()


def kept(store: RobotStore) -> set[tuple[str, float, str | None]]:
    return {(r.robot, r.registered, r.task) for r in store.load()}


@every_store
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


@every_store
def test_a_command_is_kept_until_cancelled_and_only_for_a_registered_robot(
    store: RobotStore,
) -> None:
    store.apply([Registered("a", 1.0), MotionCommanded("a", CARRY),
                 MotionCommanded("nobody", CARRY), TaskSet("a", "pick", 2.0)])
    # A task leaves the command as it is; a command for an unknown robot is no robot.
    assert store.load() == [StoredRobot("a", 1.0, "pick", CARRY)]
    store.apply([MotionCommanded("a", None)])
    assert store.load() == [StoredRobot("a", 1.0, "pick")]
    store.apply([MotionCommanded("a", CARRY), Removed("a"), Registered("a", 3.0)])
    assert store.load() == [StoredRobot("a", 3.0)]  # a new registration has no command


@every_store
def test_a_worker_is_kept_where_replicas_share_the_store(store: RobotStore) -> None:
    store.apply([Registered("a", 1.0), WorkerMoved("a", "replica-b", attached=True),
                 WorkerMoved("nobody", "replica-b", attached=True)])
    # One process (SQLite) keeps no worker: a restart drops every one anyway.
    held = None if isinstance(store, SqliteRobotStore) else "replica-b"
    assert store.load() == [StoredRobot("a", 1.0, worker=held)]
    # The worker moved on to replica c before replica b noticed its connection was gone:
    # b's late "it left me" must not undo c's hello.
    store.apply([WorkerMoved("a", "replica-c", attached=True),
                 WorkerMoved("a", "replica-b", attached=False)])
    held = None if isinstance(store, SqliteRobotStore) else "replica-c"
    assert store.load() == [StoredRobot("a", 1.0, worker=held)]
    store.apply([WorkerMoved("a", "replica-c", attached=False)])
    assert store.load() == [StoredRobot("a", 1.0)]


def random_changes(rng: random.Random, count: int) -> list[Change]:
    """``count`` changes of a few robots of every kind, so a batch changes a robot many times."""
    robots, out = ["a", "b", "c", "d"], []
    for k in range(count):
        name, kind = rng.choice(robots), rng.randrange(6)
        out.append(
            Registered(name, float(k)) if kind == 0 else
            TaskSet(name, rng.choice(["pick", "carry"]), float(k)) if kind == 1 else
            Removed(name) if kind == 2 else
            MotionCommanded(name, None if rng.random() < 0.3 else
                            StoredCommand("carry", float(k), "planner", float(k))) if kind == 3 else
            WorkerMoved(name, rng.choice(["replica-a", "replica-b"]), rng.random() < 0.6)
        )
    return out


@durable_store
def test_random_batches_end_as_in_memory(store: RobotStore) -> None:
    # The memory store is the reference: a dict, applied change by change.
    rng, reference = random.Random(16), MemoryRobotStore()
    for _ in range(30):
        batch = random_changes(rng, rng.randrange(1, 40))
        store.apply(batch)
        reference.apply(batch)
        expected = reference.load()
        if isinstance(store, SqliteRobotStore):  # keeps no worker
            expected = [dataclasses.replace(r, worker=None) for r in expected]
        assert sorted(store.load(), key=str) == sorted(expected, key=str)


@durable_store
def test_a_command_survives_a_reopen(opener: Callable[[], RobotStore]) -> None:
    first = opener()
    try:
        first.apply([TaskSet("a", "carry", 1.0), MotionCommanded("a", CARRY),
                     TaskSet("b", "pick", 2.0)])
    finally:
        first.close()
    again = opener()
    try:
        assert {r.robot: r.command for r in again.load()} == {"a": CARRY, "b": None}
    finally:
        again.close()


@durable_store
def test_a_batch_that_fails_keeps_nothing_of_it(store: RobotStore) -> None:
    store.apply([Registered("a", 1.0)])
    unstorable = TaskSet("c", object(), 3.0)  # type: ignore[arg-type]
    with pytest.raises(FAILED):
        store.apply([TaskSet("b", "pick", 2.0), MotionCommanded("a", CARRY), unstorable])
    assert store.load() == [StoredRobot("a", 1.0)]
    store.apply([TaskSet("b", "pick", 2.0)])  # and the store goes on
    assert kept(store) == {("a", 1.0, None), ("b", 2.0, "pick")}


def test_a_state_file_of_the_first_schema_gains_the_command_columns(tmp_path: Path) -> None:
    path = tmp_path / "robots.sqlite3"
    old = sqlite3.connect(path)
    old.executescript(MIGRATIONS[0])
    old.execute("INSERT INTO robots VALUES ('a', 1.0, 'pick')")
    old.execute("PRAGMA user_version = 1")
    old.commit()
    old.close()
    store = SqliteRobotStore(path)
    try:
        assert store.load() == [StoredRobot("a", 1.0, "pick")]
        store.apply([MotionCommanded("a", CARRY)])
        assert store.load() == [StoredRobot("a", 1.0, "pick", CARRY)]
        assert store._db.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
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


# Inline is for a store in memory (the service never writes a database inline): SQLite's
# stands for it, as it did before PostgreSQL.
@pytest.mark.parametrize(("opener", "thread"),
                         [("sqlite", False), ("sqlite", True), ("postgresql", True)],
                         indirect=["opener"],
                         ids=["inline-sqlite", "writer-thread-sqlite", "writer-thread-postgresql"])
def test_the_journal_keeps_the_order_and_flush_waits_for_the_commit(
    opener: Callable[[], RobotStore], thread: bool
) -> None:
    store = opener()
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
    reopened = opener()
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


# PostgreSQL only: what replicas rely on.


@pytest.fixture
def database(request: pytest.FixtureRequest) -> str:
    """A fresh database on the tests' PostgreSQL (``postgres_url``, by its name: a parameter
    of that name would shadow the import that makes it a fixture here)."""
    return str(request.getfixturevalue("postgres_url"))


def test_two_replicas_on_one_database_see_each_other_s_changes(database: str) -> None:
    a = PostgresRobotStore(database, "replica-a")
    b = PostgresRobotStore(database, "replica-b")  # the schema is there already
    try:
        a.apply([TaskSet("r1", "pick", 1.0), MotionCommanded("r1", CARRY),
                 Registered("r2", 2.0), WorkerMoved("r2", "replica-a", attached=True)])
        assert sorted(b.load(), key=lambda r: r.robot) == [
            StoredRobot("r1", 1.0, "pick", CARRY),
            StoredRobot("r2", 2.0, worker="replica-a"),
        ]
        b.apply([Removed("r1"), WorkerMoved("r2", "replica-b", attached=True)])
        assert a.read(["r1", "r2", "r3", "r2"]) == {
            "r1": None, "r2": StoredRobot("r2", 2.0, worker="replica-b"), "r3": None,
        }
        assert a.read([]) == {}
    finally:
        a.close()
        b.close()


def test_news_of_a_batch_arrive_once_it_is_committed_and_never_for_a_rolled_back_one(
    database: str,
) -> None:
    store = PostgresRobotStore(database, "replica-a")
    other = PostgresRobotStore(database, "replica-b")
    listener = psycopg.connect(database, autocommit=True)
    try:
        listener.execute(f"LISTEN {CHANNEL}")
        # The server refuses the command (no duration): rolled back, and no news of "lost".
        broken = StoredCommand("carry", None, "planner", 1.0)  # type: ignore[arg-type]
        with pytest.raises(StoreUnavailable, match="command_whole"):
            store.apply([TaskSet("lost", "pick", 1.0), MotionCommanded("lost", broken)])
        store.apply([TaskSet("r2", "pick", 1.0), Registered("r1", 1.0),
                     TaskSet("r2", "carry", 1.0), MotionCommanded("r1", CARRY)])
        news = next(listener.notifies(timeout=30, stop_after=1))
        assert news.channel == CHANNEL
        assert json.loads(news.payload) == {"replica": "replica-a", "kind": "robots",
                                            "robots": ["r1", "r2"]}
        # Heard of only after the commit: what another replica reads then is the change.
        assert other.read(["r1", "r2", "lost"]) == {
            "r1": StoredRobot("r1", 1.0, command=CARRY), "r2": StoredRobot("r2", 1.0, "carry"),
            "lost": None,
        }
    finally:
        listener.close()
        store.close()
        other.close()


def test_a_server_restart_refuses_writes_until_it_is_back_then_they_go_on() -> None:
    with cluster(Path(tempfile.mkdtemp(prefix="slipkb-postgres-restart-"))) as server:
        store = PostgresRobotStore(server.url, "replica-a")
        try:
            store.apply([TaskSet("r1", "pick", 1.0)])
            # Restarted while the store is idle: the next write goes through at once.
            server.stop("fast")
            server.start()
            store.apply([TaskSet("r2", "pick", 2.0)])
            assert {r.robot for r in store.load()} == {"r1", "r2"}
            server.stop("immediate")
            with pytest.raises(StoreUnavailable, match=f"{server.url} is unreachable"):
                store.apply([TaskSet("r3", "pick", 3.0)])
            with pytest.raises(StoreUnavailable):
                store.read(["r1"])
            server.start()
            store.apply([TaskSet("r4", "pick", 4.0)])  # the store is not useless forever
            assert {r.robot for r in store.load()} == {"r1", "r2", "r4"}
        finally:
            store.close()


def test_a_bad_url_is_store_unavailable_without_the_password() -> None:
    with pytest.raises(StoreUnavailable) as caught:
        PostgresRobotStore("postgresql://slipkb:s3cret@127.0.0.1:1/robots", "replica-a")
    message = str(caught.value)
    assert "s3cret" not in message and "slipkb:***@127.0.0.1:1/robots" in message
    assert "unreachable" in message
