"""The news between replicas: one listening connection per replica, and its heartbeat.

Each replica holds one autocommit connection that ``LISTEN``s on the shared channel
(:data:`~.database.CHANNEL`); every write a store commits carries a ``NOTIFY`` in its own
transaction (:func:`~.database.notify`), so a replica hears of a change only once it is
committed. The same connection keeps this replica's row in ``replicas`` fresh (``seen``), so
the others can tell a live replica from one that was killed.

Why PostgreSQL's own ``LISTEN/NOTIFY`` and not NATS: the news must follow the commit, and a
``NOTIFY`` is part of the writing transaction -- sent on commit, dropped on rollback --
where a second system would need its own delivery after the commit and a way to learn what a
crash between the two lost. What a replica learns is only *which* rows changed; it reads them
(level-triggered), so news that come late, twice, or in a burst give the same end state.

When the connection breaks (the server restarts) the bus says so (``on_state(False)``), tries
again every :data:`RETRY_SECONDS`, and once back it listens *first* and then says
``on_state(True)``, whose handler re-reads everything: no change made while it was away is
missed. Only once that re-read is done is the replica available again (takes writes).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import psycopg
from slipkb.service.replicas.database import (
    CHANNEL,
    StoreUnavailable,
    connect,
    ensure_schema,
    redacted,
)

log = logging.getLogger(__name__)

#: Seconds between heartbeats (and the longest a stop waits for the listener).
HEARTBEAT_SECONDS = 1.0
#: A replica not seen this long is gone (killed, or cut off from the store).
GONE_SECONDS = 5.0
#: Seconds between attempts to reach a store that is down.
RETRY_SECONDS = 0.5

SCHEMA = (
    """
    CREATE TABLE replicas (
        name text PRIMARY KEY,
        url text,               -- where its HTTP API answers (None: not said)
        pid integer NOT NULL,
        started timestamptz NOT NULL,
        seen timestamptz NOT NULL
    )
    """,
)

News = Mapping[str, Any]


class Bus:
    """Listens for the other replicas' news in a thread of its own.

    Args:
        url: the shared store.
        replica: this replica's name (its own news are not delivered back to it).
        deliver: called in the listener thread with each news item of another replica.
        on_state: called in the listener thread with True once listening (at start and after
            every reconnect: the moment to re-read everything; :attr:`available` turns True
            once it returned, and stays False when it raised) and False when the store is lost.
        on_gone: called in the listener thread, after each heartbeat, with the replicas not
            seen for :data:`GONE_SECONDS` (killed, or cut off from the store).
        public_url: where this replica answers, kept in its row for the others to show.
    """

    def __init__(
        self,
        url: str,
        replica: str,
        *,
        deliver: Callable[[News], None],
        on_state: Callable[[bool], None],
        on_gone: Callable[[frozenset[str]], None] | None = None,
        public_url: str | None = None,
    ) -> None:
        self.url, self.replica, self.public_url = url, replica, public_url
        self._deliver, self._on_state, self._on_gone = deliver, on_state, on_gone
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = time.time()
        self.available = False
        self.received = 0

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="slipkb-replica-bus",
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=HEARTBEAT_SECONDS * 3)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with connect(self.url, autocommit=True) as conn:
                    ensure_schema(conn, "replicas", SCHEMA)
                    conn.execute(f"LISTEN {CHANNEL}")
                    self._beat(conn)
                    self._set(True)
                    while not self._stop.is_set():
                        for note in conn.notifies(timeout=HEARTBEAT_SECONDS):
                            self._hear(note.payload)
                        self._beat(conn)
            except (psycopg.Error, StoreUnavailable) as exc:
                if self.available:
                    log.error("lost the shared store %s: %s; writes are refused until it is "
                              "back", redacted(self.url), exc)
                self._set(False)
                self._stop.wait(RETRY_SECONDS)
            except Exception:  # a handler's bug must not end the listening
                log.exception("the replica bus failed; listening again")
                self._set(False)
                self._stop.wait(RETRY_SECONDS)

    def _set(self, available: bool) -> None:
        if available == self.available:
            return
        if available:
            # Caught up first, then available: a write is taken only by a replica that holds
            # what the store holds. A catch-up that fails (the server went again) leaves the
            # replica unavailable, and the next connection tries again.
            self._on_state(True)
            self.available = True
            log.info("listening to the other replicas on %s", redacted(self.url))
        else:
            self.available = False
            self._on_state(False)

    def _beat(self, conn: psycopg.Connection) -> None:
        conn.execute(
            "INSERT INTO replicas (name, url, pid, started, seen) "
            "VALUES (%s, %s, %s, to_timestamp(%s), now()) "
            "ON CONFLICT (name) DO UPDATE SET url = EXCLUDED.url, pid = EXCLUDED.pid, "
            "started = EXCLUDED.started, seen = now()",
            (self.replica, self.public_url, os.getpid(), self._started),
        )
        if self._on_gone is not None:
            rows = conn.execute(
                "SELECT name FROM replicas WHERE seen < now() - make_interval(secs => %s)",
                (GONE_SECONDS,),
            ).fetchall()
            self._on_gone(frozenset(str(name) for (name,) in rows))

    def _hear(self, payload: str) -> None:
        try:
            news = json.loads(payload)
        except ValueError:
            log.warning("news that are not JSON on %s: %.200r", CHANNEL, payload)
            return
        if not isinstance(news, dict) or news.get("replica") == self.replica:
            return
        self.received += 1
        self._deliver(news)


def live_replicas(url: str) -> list[dict[str, object]]:
    """Every replica the store knows, newest first, with whether it was seen lately.

    Raises:
        StoreUnavailable: the store cannot be reached.
    """
    try:
        with connect(url, autocommit=True) as conn:
            ensure_schema(conn, "replicas", SCHEMA)
            rows = conn.execute(
                "SELECT name, url, pid, extract(epoch FROM started), "
                "extract(epoch FROM now() - seen) FROM replicas ORDER BY started DESC"
            ).fetchall()
    except psycopg.Error as exc:
        raise StoreUnavailable(f"the shared store {redacted(url)} failed: {exc}") from exc
    return [
        {"replica": name, "url": where, "pid": pid, "started": float(started),
         "seen_seconds_ago": round(float(ago), 3), "alive": float(ago) < GONE_SECONDS}
        for name, where, pid, started, ago in rows
    ]
