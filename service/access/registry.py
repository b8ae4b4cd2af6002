"""The tokens in force: a presented secret -> its :class:`~.roles.Principal`, or None.

The registry re-reads its file when it changes (its mtime, size or inode, looked at no more
than once a second), so tokens are added and removed without a restart. A changed file that
does not read (half-written by hand, a typo) is logged with the file, the token's index and
the field, and the last good version stays in force: a slip of an editor does not lock
everyone out, nor let anyone in.
"""

from __future__ import annotations

import hmac
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from slipkb.service.access.roles import Principal
from slipkb.service.access.tokens import (
    TokenRecord,
    TokensFileError,
    hash_secret,
    read_tokens,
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
    """The tokens of one file.

    Args:
        path: the tokens file (it must read now; later bad versions are skipped).
        clock: seconds, monotonic (the tests step it).

    Raises:
        TokensFileError: the file cannot be read or is malformed at start.
    """

    def __init__(self, path: Path, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.path = path
        self._clock = clock
        self._entries: dict[str, _Entry] = {}
        self._stamp: tuple[int, int, int] | None = None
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
        """Read the file now.

        Raises:
            TokensFileError: it does not read; the tokens in force stay as they were.
        """
        stamp = self._stat()
        try:
            records = read_tokens(self.path)
        except TokensFileError as exc:
            self.problem = str(exc)
            self._stamp = stamp  # logged once per version, not once a second
            raise
        self._entries = {
            r.id: _Entry(r, Principal(r.subject, frozenset(r.roles),
                                      None if r.robots is None else frozenset(r.robots), r.id))
            for r in records
        }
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

    def _stat(self) -> tuple[int, int, int] | None:
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size, st.st_ino)

    def _maybe_reload(self) -> None:
        now = self._clock()
        if now - self._checked < CHECK_SECONDS:
            return
        self._checked = now
        stamp = self._stat()
        if stamp == self._stamp:
            return
        try:
            self.reload()
        except TokensFileError as exc:
            log.error("tokens file changed but does not read, the last good one stays: %s", exc)
        else:
            log.info("tokens file %s reloaded: %d tokens", self.path, len(self._entries))
