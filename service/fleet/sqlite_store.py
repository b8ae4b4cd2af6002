"""The robots in a SQLite database: one row per robot, each batch of changes one transaction.

Why SQLite: it is in the standard library, a change writes one row (so it costs the same at 10
robots as at 10,000, where rewriting a JSON file grew with the fleet), and its write-ahead log
with ``synchronous=FULL`` makes a committed transaction survive a crash or a power cut (fsync
on commit) without temporary files of ours: after a ``kill -9`` only SQLite's own ``-wal``
file is left, which the next open replays. ``locking_mode=EXCLUSIVE`` keeps a second service
from writing the same file (it is refused at start with a clear message), and means SQLite
needs no ``-shm`` file either.

File naming: ``--state FILE`` is the database, except that a ``FILE`` ending in ``.json``
names the JSON task file of earlier versions (``slipkb-robot-tasks/1``): the database is then
``FILE`` with ``.sqlite3`` in place of ``.json``, and when the database is created the JSON
file's tasks are imported into it, once (a log line says so); the JSON file is left as it was
and never read again. So an operator's ``--state robots.json`` keeps working unchanged.

What is kept: a robot's registration, its task and the motion commanded for it. Which replica
holds a robot's worker (:class:`~slipkb.service.fleet.robot_store.WorkerMoved`) is not: with
one process there is one place a worker can be, and a restart drops every worker (each
attaches again with a ``hello``), so a kept worker would only ever be stale.

The connection is made in the thread that opens the store and used afterwards by the one
writer thread of :class:`~slipkb.service.fleet.journal.Journal`, never by two at once.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from collections.abc import Sequence
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.service.fleet.robot_store import (
    Change,
    MotionCommanded,
    Registered,
    Removed,
    StoredCommand,
    StoredRobot,
    TaskSet,
    load_tasks,
)

log = logging.getLogger(__name__)

#: The schema, one step per version (``PRAGMA user_version`` counts the steps applied).
MIGRATIONS = (
    """
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL) WITHOUT ROWID;
    CREATE TABLE robots (
        robot TEXT PRIMARY KEY,
        registered REAL NOT NULL,  -- Unix time
        task TEXT
    ) WITHOUT ROWID;
    """,
    # The motion commanded for a robot (all four null: none), so a restarted service still
    # forwards a command that has not run out to the worker that attaches. duration in s,
    # issued in Unix time.
    """
    ALTER TABLE robots ADD COLUMN motion TEXT;
    ALTER TABLE robots ADD COLUMN duration REAL;
    ALTER TABLE robots ADD COLUMN source TEXT;
    ALTER TABLE robots ADD COLUMN issued REAL;
    """,
)
#: The meta key that says the JSON task file was imported (so it is never imported twice).
IMPORTED = "json_import"
SQLITE_HEADER = b"SQLite format 3\x00"


def database_path(state: Path) -> tuple[Path, Path | None]:
    """The database for ``--state state``, and the JSON task file to import (if any)."""
    if state.suffix == ".json":
        return state.with_suffix(".sqlite3"), state
    return state, None


class SqliteRobotStore:
    """A :class:`~slipkb.service.fleet.robot_store.RobotStore` in one SQLite file.

    Args:
        path: the database (created with its schema when missing).

    Raises:
        KnowledgeBaseError: ``path`` is not a SQLite database, another process holds it, or
            it cannot be opened (says which file and why).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            with path.open("rb") as existing:
                header = existing.read(len(SQLITE_HEADER))
        except FileNotFoundError:
            header = None
        except OSError as exc:
            raise _problem(path, f"cannot read it: {exc}") from exc
        if header not in (None, b"", SQLITE_HEADER):
            raise _problem(
                path,
                "not a SQLite database (a JSON task file of an earlier version is imported "
                "when its name ends in .json: rename it so)",
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            # Autocommit mode: every write below says BEGIN and COMMIT itself.
            self._db = sqlite3.connect(
                path, timeout=1.0, isolation_level=None, check_same_thread=False
            )
        except sqlite3.Error as exc:
            raise _problem(path, f"cannot open it: {exc}") from exc
        try:
            # Before the first access: then the log needs no shared-memory (-shm) file.
            self._db.execute("PRAGMA locking_mode=EXCLUSIVE")
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._migrate()
        except sqlite3.OperationalError as exc:
            self._db.close()
            if "locked" in str(exc):
                raise _problem(
                    path, "another process (a second slipkb serve?) has it open; one service "
                    "per state file"
                ) from exc
            raise _problem(path, str(exc)) from exc
        except sqlite3.Error as exc:
            self._db.close()
            raise _problem(path, str(exc)) from exc

    def _migrate(self) -> None:
        version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
        if version > len(MIGRATIONS):
            raise sqlite3.DatabaseError(
                f"schema version {version} is newer than this slipkb knows ({len(MIGRATIONS)})"
            )
        for number in range(version, len(MIGRATIONS)):
            with self._transaction():
                for statement in MIGRATIONS[number].split(";"):
                    if statement.strip():
                        self._db.execute(statement)
                self._db.execute(f"PRAGMA user_version = {number + 1}")

    def _transaction(self) -> _Transaction:
        return _Transaction(self._db)

    def import_json(self, source: Path) -> int | None:
        """Import the JSON task file ``source`` once; returns how many robots it had, or None
        when an import was done before (by an earlier start)."""
        done = self._db.execute("SELECT value FROM meta WHERE key = ?", (IMPORTED,)).fetchone()
        if done is not None:
            return None
        tasks = load_tasks(source)  # before the transaction: a bad file changes nothing
        now = time.time()
        with self._transaction():
            self._db.executemany(
                "INSERT INTO robots (robot, registered, task) VALUES (?, ?, ?) "
                "ON CONFLICT (robot) DO NOTHING",
                [(robot, now, task) for robot, task in sorted(tasks.items())],
            )
            what = f"{len(tasks)} robots from {source}" if source.exists() else "no file"
            self._db.execute("INSERT INTO meta VALUES (?, ?)", (IMPORTED, what))
        return len(tasks) if source.exists() else None

    def load(self) -> list[StoredRobot]:
        rows = self._db.execute(
            "SELECT robot, registered, task, motion, duration, source, issued FROM robots"
        ).fetchall()
        return [
            StoredRobot(robot, registered, task,
                        None if motion is None else StoredCommand(motion, duration, source,
                                                                  issued))
            for robot, registered, task, motion, duration, source, issued in rows
        ]

    def apply(self, changes: Sequence[Change]) -> None:
        with self._transaction():
            for change in changes:
                if isinstance(change, Registered):
                    self._db.execute(
                        "INSERT INTO robots (robot, registered) VALUES (?, ?) "
                        "ON CONFLICT (robot) DO NOTHING",
                        (change.robot, change.registered),
                    )
                elif isinstance(change, TaskSet):
                    self._db.execute(
                        "INSERT INTO robots (robot, registered, task) VALUES (?, ?, ?) "
                        "ON CONFLICT (robot) DO UPDATE SET task = excluded.task",
                        (change.robot, change.registered, change.task),
                    )
                elif isinstance(change, Removed):
                    self._db.execute("DELETE FROM robots WHERE robot = ?", (change.robot,))
                elif isinstance(change, MotionCommanded):
                    # No row (a robot not registered): nothing to change, as in memory.
                    command = change.command
                    self._db.execute(
                        "UPDATE robots SET motion = ?, duration = ?, source = ?, issued = ? "
                        "WHERE robot = ?",
                        (None, None, None, None, change.robot) if command is None else
                        (command.motion, command.duration, command.source, command.issued,
                         change.robot),
                    )
                # WorkerMoved: not kept with one process (see the module's docstring).

    def close(self) -> None:
        self._db.close()


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (fsync'd: ``synchronous=FULL``), or ``ROLLBACK``."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind: type[BaseException] | None, *rest: object) -> None:
        if kind is None:
            self._db.execute("COMMIT")
        else:
            self._db.execute("ROLLBACK")


def open_robot_store(state: Path) -> SqliteRobotStore:
    """The store of ``--state state``, with a JSON task file imported on first use (see the
    module's docstring for the file names).

    Raises:
        KnowledgeBaseError: the database or the JSON file is unusable (says which and why).
    """
    path, legacy = database_path(state)
    store = SqliteRobotStore(path)
    if legacy is not None:
        try:
            count = store.import_json(legacy)
        except BaseException:
            store.close()
            raise
        if count is not None:
            log.warning(
                "imported the tasks of %d robots from the JSON task file %s into %s; "
                "from now on the robots are kept in %s and %s is not read again",
                count, legacy, path, path, legacy,
            )
    return store


def _problem(path: Path, message: str) -> KnowledgeBaseError:
    return KnowledgeBaseError([Problem("state_file", message, str(path))])
