"""The tokens in force: a presented secret -> its :class:`~.roles.Principal`, or None.

The registry holds the tokens of a :class:`~.store.TokenStore` in memory (a verify reads no
file and no database). It re-reads a tokens file when it changes (its mtime, size or inode,
looked at no more than once a second), so tokens are added and removed without a restart. A
changed file that does not read (half-written by hand, a typo) is logged with the file, the
token's index and the field, and the last good version stays in force: a slip of an editor
does not lock everyone out, nor let anyone in. The shared store of replicas is re-read on
:meth:`TokenRegistry.reload` only, which the replica's listener calls on the news of a change
(from its own thread: the tokens in force are swapped whole, never changed in place).
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from slipkb.service.access.roles import Principal
from slipkb.service.access.store import TokensFile, TokenStore
from slipkb.service.access.tokens import (
    TokenRecord,
    TokensFileError,
    hash_secret,
    split_secret,
)

log = logging.getLogger(__name__)

#: Seconds between two looks at the file.
CHECK_SECONDS = 1.0
#: Compared with when the presented id is unknown, so that an unknown id costs what a known
#: one does (no timing hint of which ids exist).
_DUMMY_HASH = hash_secret("slipkb_unknown_" + "x" * 32)


@dataclass(frozen=True)
class _Entry:
    record: TokenRecord
    principal: Principal


class TokenRegistry:
    """The tokens of one store (a tokens file, or the shared store of replicas).

    Args:
        source: the store, or the path of a tokens file (it must read now; later bad
            versions are skipped).
        clock: seconds, monotonic (the tests step it).

    Raises:
        TokensFileError: the file cannot be read or is malformed at start.
        StoreUnavailable: the shared store cannot be read at start.
    """

    def __init__(
        self, source: Path | TokenStore, *, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.store: TokenStore = TokensFile(source) if isinstance(source, Path) else source
        self._clock = clock
        #: Replaced whole by a reload, never changed in place: a verify in another thread
        #: sees the old tokens or the new ones.
        self._entries: dict[str, _Entry] = {}
        self._stamp: object = None
        self._reloading = threading.Lock()
        self._checked = clock()
        #: The problem of the newest version of the file, when it did not read (else None).
        self.problem: str | None = None
        #: Counts the versions read, so a user of the ids can tell they changed.
        self.version = 0
        self.reload()

    @property
    def records(self) -> list[TokenRecord]:
        return [e.record for e in self._entries.values()]

    def reload(self) -> list[TokenRecord]:
        """Read the store now.

        Raises:
            TokensFileError: the file does not read; the tokens in force stay as they were.
            StoreUnavailable: the shared store cannot be read; the tokens in force stay.
        """
        with self._reloading:  # the listener's thread and POST /v1/tokens/reload
            stamp = self.store.stamp()
            try:
                records = self.store.records()
            except TokensFileError as exc:
                self.problem = str(exc)
                self._stamp = stamp  # logged once per version, not once a second
                raise
            entries = {
                r.id: _Entry(r, Principal(r.subject, frozenset(r.roles),
                                          None if r.robots is None else frozenset(r.robots),
                                          r.id))
                for r in records
            }
            self._entries = entries  # one assignment: the swap is atomic
            self._stamp, self.problem = stamp, None
            self.version += 1
            return records

    @property
    def ids(self) -> set[str]:
        """The ids of the tokens in force."""
        return set(self._entries)

    def verify(self, secret: str) -> Principal | None:
        """The principal of ``secret``, or None when it is no valid token's."""
        self._maybe_reload()
        token_id = split_secret(secret)
        entry = self._entries.get(token_id) if token_id is not None else None
        expected = entry.record.hash if entry is not None else _DUMMY_HASH
        if hmac.compare_digest(hash_secret(secret), expected) and entry is not None:
            return entry.principal
        return None

    def rate(self, token_id: str) -> float | None:
        """The token's own request rate (None: the default)."""
        entry = self._entries.get(token_id)
        return entry.record.rate if entry is not None else None

    def _maybe_reload(self) -> None:
        now = self._clock()
        if now - self._checked < CHECK_SECONDS:
            return
        self._checked = now
        stamp = self.store.stamp()
        if stamp == self._stamp:
            return
        try:
            self.reload()
        except TokensFileError as exc:
            log.error("tokens file changed but does not read, the last good one stays: %s", exc)
        else:
            log.info("tokens file %s reloaded: %d tokens", self.store.where, len(self._entries))
