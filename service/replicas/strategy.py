"""The fleet's selection strategy, shared by the replicas (``PUT /v1/strategy`` on any one).

One row in ``fleet_settings``; a swap writes it and tells the others in the same transaction.
The first replica to start on an empty store writes its own (``--strategy`` or the knowledge
base's default); later ones take what is there.
"""

from __future__ import annotations

import threading

import psycopg
from slipkb.service.replicas.database import connect, ensure_schema_at, notify, unavailable

SCHEMA = ("CREATE TABLE fleet_settings (key text PRIMARY KEY, value text NOT NULL)",)
_KEY = "strategy"
_UPSERT = ("INSERT INTO fleet_settings (key, value) VALUES (%s, %s) "
           "ON CONFLICT (key) DO UPDATE SET value = EXCLUDED.value")
_INSERT_IF_UNSET = ("INSERT INTO fleet_settings (key, value) VALUES (%s, %s) "
                    "ON CONFLICT (key) DO NOTHING")


class SharedStrategy:
    """The strategy row of the shared store ``url``, written by replica ``replica``."""

    def __init__(self, url: str, replica: str) -> None:
        self.url, self.replica = url, replica
        self._lock = threading.Lock()
        ensure_schema_at(url, "fleet_settings", SCHEMA)

    def get(self) -> str | None:
        """The fleet's strategy (None: none written yet)."""
        try:
            with self._lock, connect(self.url, autocommit=True) as conn:
                row = conn.execute("SELECT value FROM fleet_settings WHERE key = %s",
                                   (_KEY,)).fetchone()
        except psycopg.Error as exc:
            raise unavailable(self.url, exc) from exc
        return None if row is None else str(row[0])

    def set(self, strategy: str, *, only_if_unset: bool = False) -> str:
        """Make ``strategy`` the fleet's (or, ``only_if_unset``, keep one already there);
        returns the fleet's strategy after it, committed and announced."""
        insert = _INSERT_IF_UNSET if only_if_unset else _UPSERT
        try:
            with self._lock, connect(self.url) as conn, conn.transaction():
                conn.execute(insert, (_KEY, strategy))
                row = conn.execute("SELECT value FROM fleet_settings WHERE key = %s",
                                   (_KEY,)).fetchone()
                assert row is not None
                if not only_if_unset:
                    notify(conn, self.replica, "strategy", strategy=strategy)
        except psycopg.Error as exc:
            raise unavailable(self.url, exc) from exc
        return str(row[0])
