"""The HTTP side of replicas: writes refused while the shared store is away.

With ``--store postgresql://...`` every write (a task, a command, a registration, an edit, a
strategy swap) is committed in the shared store before it is acknowledged. While the store
cannot be reached the replica keeps serving what it has -- reads, decisions, pushes on
motion changes -- and answers every write with a 503 that says so, before the write touches
anything: nothing is half changed, and nothing acknowledged is lost. It catches up once the
store is back (:meth:`~slipkb.service.replicas.replica.Replica.catch_up`).
"""

from __future__ import annotations

from collections.abc import Callable

from slipkb.service.http.problems import problem_response
from starlette.types import ASGIApp, Receive, Scope, Send

#: Methods that change nothing; and the one POST that only reads (a what-if decision).
_READS = frozenset({"GET", "HEAD", "OPTIONS"})
_READ_POSTS = frozenset({"/v1/decide"})
RETRY_AFTER_SECONDS = 1


class StoreGuard:
    """ASGI middleware: a 503 ``store-unavailable`` to a write while ``available()`` is False."""

    def __init__(self, app: ASGIApp, available: Callable[[], bool | None]) -> None:
        self.app = app
        self.available = available

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (scope["type"] != "http" or scope["method"] in _READS
                or scope.get("path") in _READ_POSTS or self.available() is not False):
            await self.app(scope, receive, send)
            return
        detail = ("the shared store (PostgreSQL) cannot be reached, so this replica cannot "
                  "commit a change; it still serves reads, decisions and pushes. Retry once "
                  "the store is back (GET /health says when)")
        response = problem_response(
            scope.get("path", ""), 503, "store-unavailable", "Shared store unavailable",
            detail, headers={"Retry-After": str(RETRY_AFTER_SECONDS)},
        )
        await response(scope, receive, send)
