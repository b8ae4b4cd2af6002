"""Errors of the planner client.

::

    SlipkbError                 (slipkb.ontology.errors; the CLI prints these as one message)
    └── ClientError             anything the client could not do
        ├── ProblemError        the service answered with an RFC 9457 problem detail (4xx/5xx)
        ├── ServiceUnavailable  no answer: connection refused, timeout, or 503 (not ready)
        └── BadResponse         an answer the client cannot read (not the slipkb API?)

Foreign errors (httpx) are translated at the boundary with ``raise ... from exc``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from slipkb.ontology.errors import SlipkbError


class ClientError(SlipkbError):
    """The client could not do what was asked."""


class ProblemError(ClientError):
    """The service refused the request; ``problem`` is the problem detail as sent.

    The message names the request, the status, the detail, and each bad field with its valid
    values, e.g. ``PUT /v1/robots/r1/task -> 422 Unknown task context: task: unknown task
    context 'fly' (valid: carry, hand_over, pick, place)``.
    """

    def __init__(self, method: str, url: str, status: int, problem: Mapping[str, Any]) -> None:
        self.method, self.url, self.status = method, url, status
        self.problem = dict(problem)
        self.title = str(self.problem.get("title", "error"))
        self.detail = str(self.problem.get("detail", ""))
        self.errors: list[dict[str, Any]] = list(self.problem.get("errors") or [])
        super().__init__(self._message())

    @property
    def fields(self) -> dict[str, list[str]]:
        """Bad field -> its valid values (empty when the set is open)."""
        return {str(e.get("field")): list(e.get("valid") or []) for e in self.errors}

    def _message(self) -> str:
        parts = []
        for err in self.errors:
            text = f"{err.get('field')}: {err.get('message')}"
            if err.get("valid") and "valid:" not in str(err.get("message")):
                text += f" (valid: {', '.join(map(str, err['valid']))})"
            parts.append(text)
        detail = "; ".join(parts) or self.detail
        return f"{self.method} {self.url} -> {self.status} {self.title}: {detail}"


class ServiceUnavailable(ClientError):
    """The service did not answer (not running, unreachable, timed out, or not ready yet)."""


class BadResponse(ClientError):
    """The service answered something that is not the slipkb API."""
