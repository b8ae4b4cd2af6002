"""Connections to the shared PostgreSQL database, and each store's part of its schema.

Every store here owns a few tables and declares them as numbered steps
(:func:`ensure_schema`); the table ``slipkb_schema`` counts the steps each part has applied,
and a transaction-scoped advisory lock keeps two replicas starting at once from applying the
same step twice.

An unreachable server is :class:`StoreUnavailable` everywhere (a clear 503 over HTTP), never
a driver's traceback; the URL in a message never shows a password.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

import psycopg
from slipkb.ontology.errors import SlipkbError

#: Seconds to wait for the server when connecting (a gone server must not hang a request).
CONNECT_TIMEOUT = 3
#: The advisory lock every schema change is made under (any fixed number of ours).
_SCHEMA_LOCK = 0x511B_0001
#: A statement that waits this long (a lock another replica holds, a stuck server) fails
#: instead of holding its caller: a revision's commit point runs on the event loop. And TCP
#: keepalives (below): a server that vanishes without closing the connection is noticed
#: within about 11 s.
_OPTIONS = "-c statement_timeout=10000 -c lock_timeout=5000"
_SCHEME = re.compile(r"postgres(?:ql)?://")
_PASSWORD = re.compile(r"(://[^:/@]*:)[^@]*@")
T = TypeVar("T")


class StoreUnavailable(SlipkbError):
    """The shared store cannot be reached (or answered with an error): nothing was changed."""


def is_store_url(value: str) -> bool:
    """Whether ``value`` names a PostgreSQL database (``postgresql://`` or ``postgres://``)."""
    return bool(_SCHEME.match(value))


def redacted(url: str) -> str:
    """``url`` without its password, for logs and messages."""
    return _PASSWORD.sub(r"\1***@", url)


def connect(url: str, *, autocommit: bool = False) -> psycopg.Connection:
    """A new connection to ``url``.

    Raises:
        StoreUnavailable: the server is not there or refuses (says which and why).
    """
    try:
        return psycopg.connect(url, autocommit=autocommit, connect_timeout=CONNECT_TIMEOUT,
                               application_name="slipkb", options=_OPTIONS, keepalives=1,
                               keepalives_idle=5, keepalives_interval=2, keepalives_count=3)
    except psycopg.Error as exc:
        raise StoreUnavailable(f"the shared store {redacted(url)} is unreachable: "
                               f"{_first_line(exc)}") from exc


def unavailable(url: str, exc: psycopg.Error) -> StoreUnavailable:
    """The :class:`StoreUnavailable` that says why a statement on ``url`` failed."""
    return StoreUnavailable(f"the shared store {redacted(url)} failed: {_first_line(exc)}")


class Link:
    """One kept connection to ``url`` under a lock, made again when the server dropped it.

    A kept connection outlives a server restart without knowing it: the first statement on
    it fails. So a read (:meth:`query`) is tried once more on a new connection, and a write
    starts with ``BEGIN`` alone (:meth:`begin`), which fails before anything of the caller's
    was sent. Either way the first request after a restart is served, not refused.
    """

    def __init__(self, url: str) -> None:
        self.url = url
        #: Reentrant: a store may read (``query``) while it holds the lock for a write.
        self.lock = threading.RLock()
        self._conn: psycopg.Connection | None = None

    def fresh(self) -> psycopg.Connection:
        """A connection that has not been used: made now (raises ``StoreUnavailable``)."""
        self.drop()
        self._conn = connect(self.url, autocommit=True)
        try:
            # Durable once committed is the store's promise: a server whose default is
            # synchronous_commit=off would acknowledge a commit it may still lose.
            if self._conn.execute("SHOW synchronous_commit").fetchone() == ("off",):
                self._conn.execute("SET synchronous_commit = on")
        except psycopg.Error as exc:
            self.drop()
            raise unavailable(self.url, exc) from exc
        return self._conn

    def begin(self) -> psycopg.Connection:
        """A connection in a new transaction (the caller holds :attr:`lock`, and ends it with
        ``COMMIT`` or :meth:`abandon`)."""
        kept = self._conn
        if kept is not None and not kept.closed:
            try:
                kept.execute("BEGIN")
                return kept
            except psycopg.OperationalError:
                pass  # dropped while idle: a new connection below
        conn = self.fresh()
        try:
            conn.execute("BEGIN")
        except psycopg.Error as exc:
            self.drop()
            raise unavailable(self.url, exc) from exc
        return conn

    def abandon(self, conn: psycopg.Connection) -> None:
        """Leave ``conn``'s failed transaction (or drop it when broken, for a new one next
        time)."""
        try:
            if not conn.closed:
                conn.execute("ROLLBACK")
        except psycopg.Error:
            self.drop()
        if conn.closed:
            self.drop()

    def query(self, work: Callable[[psycopg.Connection], T]) -> T:
        """``work`` (reads only) on this link's connection, under its lock; tried once more on
        a new one when the kept one fails to reach the server (a read twice changes nothing).

        Raises:
            StoreUnavailable: the server is not there or fails.
        """
        with self.lock:
            kept = self._conn
            if kept is not None and not kept.closed:
                try:
                    return work(kept)
                except psycopg.OperationalError:
                    self.drop()
                except psycopg.Error as exc:
                    raise unavailable(self.url, exc) from exc
            conn = self.fresh()
            try:
                return work(conn)
            except psycopg.Error as exc:
                if conn.closed:
                    self.drop()
                raise unavailable(self.url, exc) from exc

    def drop(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None


def ensure_schema(conn: psycopg.Connection, part: str, steps: Sequence[str]) -> None:
    """Apply the steps of ``part``'s schema that ``conn``'s database lacks, in one transaction.

    Raises:
        StoreUnavailable: the database's ``part`` is newer than these ``steps`` know.
        psycopg.Error: a step failed (nothing of it was kept).
    """
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (_SCHEMA_LOCK,))
        conn.execute("CREATE TABLE IF NOT EXISTS slipkb_schema "
                     "(part text PRIMARY KEY, version integer NOT NULL)")
        row = conn.execute("SELECT version FROM slipkb_schema WHERE part = %s",
                           (part,)).fetchone()
        version = 0 if row is None else int(row[0])
        if version > len(steps):
            raise StoreUnavailable(
                f"the shared store's {part} schema is at version {version}, newer than this "
                f"slipkb knows ({len(steps)}): upgrade slipkb"
            )
        for step in steps[version:]:
            conn.execute(step)
        if version < len(steps):
            conn.execute(
                "INSERT INTO slipkb_schema (part, version) VALUES (%s, %s) "
                "ON CONFLICT (part) DO UPDATE SET version = EXCLUDED.version",
                (part, len(steps)),
            )


def ensure_schema_at(url: str, part: str, steps: Sequence[str]) -> None:
    """:func:`ensure_schema` on a connection of its own, for a store that connects per call.

    Raises:
        StoreUnavailable: the server is not there or fails, or its ``part`` is newer.
    """
    with connect(url) as conn:
        try:
            ensure_schema(conn, part, steps)
        except psycopg.Error as exc:
            raise unavailable(url, exc) from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


#: The one ``LISTEN/NOTIFY`` channel replicas tell each other what changed on.
CHANNEL = "slipkb"
#: PostgreSQL refuses a NOTIFY payload of 8000 bytes or more; news larger says "all".
_MAX_PAYLOAD = 7900


def notify(conn: psycopg.Connection, replica: str, kind: str, **data: object) -> None:
    """Tell every replica ``kind`` changed (in ``conn``'s transaction: sent on its commit only,
    so no replica hears of a change that is not committed).

    The payload is ``{"replica": replica, "kind": kind, **data}``; when it would be too large
    for PostgreSQL it is ``{"replica": ..., "kind": ..., "all": true}`` instead, and the
    listener re-reads everything of that kind.
    """
    payload = json.dumps({"replica": replica, "kind": kind, **data}, separators=(",", ":"))
    if len(payload.encode()) > _MAX_PAYLOAD:
        payload = json.dumps({"replica": replica, "kind": kind, "all": True},
                             separators=(",", ":"))
    conn.execute("SELECT pg_notify(%s, %s)", (CHANNEL, payload))
