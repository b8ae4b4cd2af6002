"""The tokens in PostgreSQL: the replicas' :class:`~slipkb.service.access.store.TokenStore`.

One row per token, its secret's hash only (never the secret)::

    tokens (id text PRIMARY KEY, subject text NOT NULL, roles text[] NOT NULL,
            robots text[],  -- null: any robot
            hash text NOT NULL, created text NOT NULL,  -- ISO 8601, as the tokens file has it
            rate double precision,
            added bigint GENERATED ALWAYS AS IDENTITY UNIQUE)  -- the order of adding

``add`` and ``remove`` are each one transaction that also sends the news ``{"kind":
"tokens"}`` (:func:`~slipkb.service.replicas.database.notify`), so every replica hears of a
change once it is committed and re-reads the tokens (its
:class:`~slipkb.service.access.registry.TokenRegistry` reloads): a removed token is refused
everywhere within the news' delay. A change is durable once it returns (``synchronous_commit``
on for the transaction, whatever the server's default). Every psycopg error is
:class:`~slipkb.service.replicas.database.StoreUnavailable`: nothing was changed.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from typing import Any

import psycopg
from slipkb.service.access import TokenNotFound, TokenRecord, new_token
from slipkb.service.replicas.database import (
    connect,
    ensure_schema_at,
    notify,
    redacted,
    unavailable,
)

#: This store's part of the schema, one step per version (see ``ensure_schema``).
SCHEMA = (
    """
    CREATE TABLE tokens (
        id text PRIMARY KEY,
        subject text NOT NULL,
        roles text[] NOT NULL,
        robots text[],
        hash text NOT NULL UNIQUE,
        created text NOT NULL,
        rate double precision,
        -- the order they were added in, as a tokens file lists them (created is in seconds)
        added bigint GENERATED ALWAYS AS IDENTITY UNIQUE
    )
    """,
)
_COLUMNS = "id, subject, roles, robots, hash, created, rate"


class PostgresTokenStore:
    """The ``tokens`` table of the shared store ``url``, changed by ``replica`` (a replica's
    name, or the CLI's) -- who the news say sent them.

    Raises:
        StoreUnavailable: the store cannot be reached, or its tokens schema is newer.
    """

    def __init__(self, url: str, replica: str) -> None:
        self.url, self.replica = url, replica
        self.where = f"the shared store {redacted(url)}"
        self._lock = threading.Lock()
        ensure_schema_at(url, "tokens", SCHEMA)

    def records(self) -> list[TokenRecord]:
        """The tokens, oldest first."""
        try:
            with self._lock, connect(self.url, autocommit=True) as conn:
                rows = conn.execute(
                    f"SELECT {_COLUMNS} FROM tokens ORDER BY added").fetchall()
        except psycopg.Error as exc:
            raise unavailable(self.url, exc) from exc
        return [_record(row) for row in rows]

    def add(
        self,
        subject: str,
        roles: Iterable[str],
        robots: Iterable[str] | None = None,
        *,
        rate: float | None = None,
    ) -> tuple[TokenRecord, str]:
        """Create a token (committed and announced when this returns); its secret is
        returned once and not kept.

        Raises:
            TokenInputError: a subject, role or robot id that is not valid.
            StoreUnavailable: the store failed; no token was added.
        """
        try:
            with self._lock, connect(self.url) as conn, conn.transaction():
                conn.execute("SET LOCAL synchronous_commit = on")
                taken = [str(row[0]) for row in conn.execute("SELECT id FROM tokens")]
                record, secret = new_token(subject, roles, robots, rate=rate, taken=taken)
                conn.execute(
                    f"INSERT INTO tokens ({_COLUMNS}) VALUES (%s, %s, %s, %s, %s, %s, %s)",
                    (record.id, record.subject, list(record.roles),
                     None if record.robots is None else list(record.robots),
                     record.hash, record.created, record.rate),
                )
                notify(conn, self.replica, "tokens", added=record.id)
        except psycopg.Error as exc:
            raise unavailable(self.url, exc) from exc
        return record, secret

    def remove(self, token_id: str) -> TokenRecord:
        """Remove the token ``token_id`` (committed and announced when this returns).

        Raises:
            TokenNotFound: there is no such token (the message lists the ids); nothing changed.
            StoreUnavailable: the store failed; the token is still there.
        """
        try:
            with self._lock, connect(self.url) as conn, conn.transaction():
                conn.execute("SET LOCAL synchronous_commit = on")
                row = conn.execute(f"DELETE FROM tokens WHERE id = %s RETURNING {_COLUMNS}",
                                   (token_id,)).fetchone()
                if row is None:
                    known = [str(r[0]) for r in conn.execute(
                        "SELECT id FROM tokens ORDER BY added")]
                    raise TokenNotFound(self.where, token_id, known)
                notify(conn, self.replica, "tokens", removed=token_id)
        except psycopg.Error as exc:
            raise unavailable(self.url, exc) from exc
        return _record(row)

    def stamp(self) -> None:
        """Constant: a change is told as news (the registry reloads then), never polled."""
        return None


def _record(row: tuple[Any, ...]) -> TokenRecord:
    token_id, subject, roles, robots, digest, created, rate = row
    return TokenRecord(str(token_id), str(subject), tuple(roles),
                       None if robots is None else tuple(robots), str(digest), str(created),
                       None if rate is None else float(rate))
