"""Where the tokens are kept: a tokens file (one process) or the shared store (replicas).

Both are a :class:`TokenStore`: ``records()`` reads them, ``add`` and ``remove`` change them
(each change whole or not at all), and ``stamp()`` is a cheap look at whether they may have
changed, which :class:`~.registry.TokenRegistry` takes at most once a second. A file's stamp
is its mtime, size and inode; the shared store's is constant (None), because the replicas
hear of a change as news and reload then (``service/replicas/token_store.py``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol

from slipkb.ontology.errors import SlipkbError
from slipkb.service.access.tokens import TokenRecord, new_token, read_tokens, update_tokens


class TokenNotFound(SlipkbError, KeyError):
    """No token has the id given (the message lists the ids there are)."""

    def __init__(self, where: str, token_id: str, known: Iterable[str]) -> None:
        ids = ", ".join(known) or "none"
        super().__init__(f"{where}: no token {token_id!r} (ids: {ids})")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class TokenStore(Protocol):
    """The tokens of one deployment, by hash (see the module)."""

    #: What the store is, for messages (``tokens.json``, ``the shared store postgresql://...``).
    where: str

    def records(self) -> list[TokenRecord]:
        """The tokens now (raises the store's error when it does not read)."""
        ...

    def add(
        self,
        subject: str,
        roles: Iterable[str],
        robots: Iterable[str] | None = None,
        *,
        rate: float | None = None,
    ) -> tuple[TokenRecord, str]:
        """Create a token; returns it and its secret (shown once, only its hash is kept)."""
        ...

    def remove(self, token_id: str) -> TokenRecord:
        """Remove the token ``token_id``; returns what it was (TokenNotFound: no such token)."""
        ...

    def stamp(self) -> object:
        """Something that differs after a change, or a constant when changes are told."""
        ...


class TokensFile:
    """The tokens file at ``path`` (:mod:`.tokens`): every change under the file's lock."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.where = str(path)

    def records(self) -> list[TokenRecord]:
        return read_tokens(self.path)

    def add(
        self,
        subject: str,
        roles: Iterable[str],
        robots: Iterable[str] | None = None,
        *,
        rate: float | None = None,
    ) -> tuple[TokenRecord, str]:
        made: list[tuple[TokenRecord, str]] = []

        def add(records: list[TokenRecord]) -> list[TokenRecord]:
            made.append(new_token(subject, roles, robots, rate=rate,
                                  taken=[r.id for r in records]))
            return [*records, made[0][0]]

        update_tokens(self.path, add)
        return made[0]

    def remove(self, token_id: str) -> TokenRecord:
        read_tokens(self.path)  # a missing or malformed file is said as such, before any lock
        gone: list[TokenRecord] = []

        def remove(records: list[TokenRecord]) -> list[TokenRecord]:
            kept = [r for r in records if r.id != token_id]
            if len(kept) == len(records):
                raise TokenNotFound(self.where, token_id, (r.id for r in records))
            gone.extend(r for r in records if r.id == token_id)
            return kept

        update_tokens(self.path, remove)
        return gone[0]

    def stamp(self) -> tuple[int, int, int] | None:
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size, st.st_ino)
