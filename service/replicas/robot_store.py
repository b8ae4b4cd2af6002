"""The robots in PostgreSQL: one row per robot, each batch of changes one transaction.

What replicas share of a robot is the planner's part (its registration, task and commanded
motion) and which replica holds its worker; the row has them all::

    robots (robot text PRIMARY KEY, registered double precision NOT NULL,  -- Unix time
            task text,
            motion text, duration double precision, source text, issued double precision,
            worker text)

The four command columns are null together (no command) or set together (a ``CHECK`` says
so). A batch (:meth:`PostgresRobotStore.apply`) is one transaction, durable once it returns
(PostgreSQL's commit; ``synchronous_commit`` is turned back on for our session where the
server has it off), and in the same transaction it sends the news ``{"kind": "robots",
"robots": [...]}`` (:func:`~slipkb.service.replicas.database.notify`): the other replicas hear
of a change once it is committed, never before, and re-read those robots with
:meth:`PostgresRobotStore.read`.

Two connections, each under its own lock: the writer's (the journal's one writer thread,
:class:`~slipkb.service.fleet.journal.Journal`) and the reader's (:meth:`~PostgresRobotStore.
load` at start-up and :meth:`~PostgresRobotStore.read` from the listener's thread), so a read
never waits behind a batch's commit nor shares a connection with it. A connection the server
dropped (a restart) is made again by the next call; every psycopg error is
:class:`~slipkb.service.replicas.database.StoreUnavailable`, and nothing of the batch is kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import psycopg
from slipkb.service.fleet.robot_store import (
    Change,
    MotionCommanded,
    Registered,
    Removed,
    StoredCommand,
    StoredRobot,
    TaskSet,
    WorkerMoved,
)
from slipkb.service.replicas.database import (
    Link,
    ensure_schema,
    notify,
    redacted,
    unavailable,
)

#: This store's part of the schema, one step per version (see ``ensure_schema``).
SCHEMA = (
    """
    CREATE TABLE robots (
        robot text PRIMARY KEY,
        registered double precision NOT NULL,
        task text,
        motion text,
        duration double precision,
        source text,
        issued double precision,
        worker text,
        CONSTRAINT command_whole CHECK (
            (motion IS NULL) = (duration IS NULL) AND (motion IS NULL) = (source IS NULL)
            AND (motion IS NULL) = (issued IS NULL)
        )
    )
    """,
)
PART = "robots"
COLUMNS = "robot, registered, task, motion, duration, source, issued, worker"

#: One statement per kind of change, for any number of robots (each once: see _layers), their
#: values as arrays: a batch costs a few statements, not a round trip or a statement per change.
_STATEMENTS: dict[type, str] = {
    Registered: "INSERT INTO robots (robot, registered) "
                "SELECT * FROM unnest(%s::text[], %s::float8[]) ON CONFLICT (robot) DO NOTHING",
    TaskSet: "INSERT INTO robots (robot, registered, task) "
             "SELECT * FROM unnest(%s::text[], %s::float8[], %s::text[]) "
             "ON CONFLICT (robot) DO UPDATE SET task = EXCLUDED.task",
    Removed: "DELETE FROM robots WHERE robot = ANY(%s::text[])",
    # A command or a worker for a robot that is not there changes nothing (no row to join).
    MotionCommanded: "UPDATE robots AS r SET motion = c.motion, duration = c.duration, "
                     "source = c.source, issued = c.issued "
                     "FROM unnest(%s::text[], %s::text[], %s::float8[], %s::text[], %s::float8[]) "
                     "AS c (robot, motion, duration, source, issued) WHERE r.robot = c.robot",
    # A worker that left clears the row only if no later hello elsewhere took it.
    WorkerMoved: "UPDATE robots AS r "
                 "SET worker = CASE WHEN c.attached THEN c.worker ELSE NULL END "
                 "FROM unnest(%s::text[], %s::text[], %s::bool[]) AS c (robot, worker, attached) "
                 "WHERE r.robot = c.robot AND (c.attached OR r.worker = c.worker)",
}

Row = tuple[Any, ...]


def _values(change: Change) -> Row:
    """The values ``change`` gives its statement's arrays, in their order."""
    if isinstance(change, Registered):
        return (change.robot, change.registered)
    if isinstance(change, TaskSet):
        return (change.robot, change.registered, change.task)
    if isinstance(change, Removed):
        return (change.robot,)
    if isinstance(change, MotionCommanded):
        command = change.command
        if command is None:
            return (change.robot, None, None, None, None)
        return (change.robot, command.motion, command.duration, command.source, command.issued)
    return (change.robot, change.replica, change.attached)


def _layers(changes: Sequence[Change]) -> list[list[Change]]:
    """``changes`` in layers: layer k holds each robot's k-th change.

    A change touches its robot's row only, so changes of different robots commute: the layers
    applied in order apply every robot's changes in their order, and no statement of a layer
    meets a robot twice (which ``INSERT ... ON CONFLICT DO UPDATE`` refuses). A batch of the
    journal is mostly one layer.
    """
    count: dict[str, int] = {}
    layers: list[list[Change]] = []
    for change in changes:
        k = count.get(change.robot, 0)
        count[change.robot] = k + 1
        if k == len(layers):
            layers.append([])
        layers[k].append(change)
    return layers


def _statements(changes: Sequence[Change]) -> list[tuple[str, list[list[Any]]]]:
    """The statements that apply ``changes`` in order, each with its arrays."""
    out = []
    for layer in _layers(changes):
        for kind, statement in _STATEMENTS.items():
            rows = [_values(change) for change in layer if type(change) is kind]
            if rows:
                out.append((statement, [list(column) for column in zip(*rows, strict=True)]))
    return out


def _robot(row: Row) -> StoredRobot:
    robot, registered, task, motion, duration, source, issued, worker = row
    command = None if motion is None else StoredCommand(motion, duration, source, issued)
    return StoredRobot(robot, registered, task, command, worker)


class PostgresRobotStore:
    """A :class:`~slipkb.service.fleet.robot_store.RobotStore` in a PostgreSQL database that
    several replicas share.

    Args:
        url: the database (``postgresql://user:password@host:port/name``); the ``robots``
            table is made there when missing.
        replica: this replica's name, which its news carry (so it can ignore its own).

    Raises:
        StoreUnavailable: the server cannot be reached, or its schema is newer than ours.
    """

    def __init__(self, url: str, replica: str) -> None:
        self.url = url
        self.replica = replica
        self._writer = Link(url)
        self._reader = Link(url)
        with self._writer.lock:
            conn = self._writer.fresh()
            try:
                ensure_schema(conn, PART, SCHEMA)
            except BaseException as exc:
                self._writer.drop()  # a store that is not made holds no connection
                if isinstance(exc, psycopg.Error):
                    raise unavailable(url, exc) from exc
                raise

    def __repr__(self) -> str:
        return f"PostgresRobotStore({redacted(self.url)!r}, replica={self.replica!r})"

    def load(self) -> list[StoredRobot]:
        """Every robot in the store."""
        return self._reader.query(
            lambda conn: [_robot(row) for row in
                          conn.execute(f"SELECT {COLUMNS} FROM robots").fetchall()]
        )

    def read(self, robots: Sequence[str]) -> dict[str, StoredRobot | None]:
        """``robots`` as the store has them now (None: not there, or removed).

        Safe from any thread (the reader's connection, under its lock).
        """
        names = sorted(set(robots))

        def work(conn: psycopg.Connection) -> dict[str, StoredRobot | None]:
            rows = conn.execute(f"SELECT {COLUMNS} FROM robots WHERE robot = ANY(%s)",
                                (names,)).fetchall()
            found: dict[str, StoredRobot | None] = dict.fromkeys(names)
            found.update((row[0], _robot(row)) for row in rows)
            return found

        return self._reader.query(work) if names else {}

    def apply(self, changes: Sequence[Change]) -> None:
        """Apply ``changes`` in order in one transaction, and tell the other replicas which
        robots changed when it commits; durable once this returns.

        The statements and the ``COMMIT`` go in one pipeline (one round trip after
        ``BEGIN``): one statement per kind of change and layer (see :func:`_layers`).

        Raises:
            StoreUnavailable: the server is gone or refused the batch: nothing of it was kept
                (but for a connection lost while the ``COMMIT`` itself was on its way, which
                no client can tell apart: then it may have been kept, as with any database).
        """
        if not changes:
            return
        with self._writer.lock:
            conn = self._writer.begin()
            try:
                with conn.pipeline():
                    for statement, arrays in _statements(changes):
                        conn.execute(statement, arrays)
                    notify(conn, self.replica, PART,
                           robots=sorted({change.robot for change in changes}))
                    conn.execute("COMMIT")
            except BaseException as exc:
                self._writer.abandon(conn)
                if isinstance(exc, psycopg.Error):
                    raise unavailable(self.url, exc) from exc
                raise

    def close(self) -> None:
        for link in (self._writer, self._reader):
            with link.lock:
                link.drop()

