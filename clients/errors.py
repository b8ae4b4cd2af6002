"""Errors of the planner client.

::

    SlipkbError                 (slipkb.ontology.errors; the CLI prints these as one message)
    └── ClientError             anything the client could not do
        ├── ProblemError        the service answered with an RFC 9457 problem detail (4xx/5xx)
        │   ├── AccessDenied    401: no token or a wrong one; 403: the token lacks the role
        │   ├── ChangeConflict  412: another change of the knowledge base came first
        │   └── ChangeRejected  422: the change fails the gate; every problem located, and
        │                       the impact when it got as far as being compared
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


class ChangeConflict(ProblemError):
    """A write made against a knowledge-base revision that is no longer the newest (412).

    ``current_etag`` is the ETag the service is at now (None if it did not say); fetch the
    knowledge base again and redo the change.
    """

    def __init__(
        self, method: str, url: str, status: int, problem: Mapping[str, Any],
        current_etag: str | None = None,
    ) -> None:
        self.current_etag = current_etag
        super().__init__(method, url, status, problem)

    def _message(self) -> str:
        now = f" (the ETag is {self.current_etag} now)" if self.current_etag else ""
        return (
            f"{self.method} {self.url} -> {self.status}: another change of the knowledge base "
            f"came first{now}: {self.detail}"
        )


class ChangeRejected(ProblemError):
    """A change of the knowledge base that cannot go live (422); nothing changed.

    ``errors`` holds every problem, each located (``field`` is ``file:line`` or the edit's
    ``changes.N.field``); ``impact`` is what the change would do (the wire form of the
    Outcome's ``impact``), or None when it failed before the decisions could be compared.
    The message lists each problem on a line of its own.
    """

    @property
    def impact(self) -> dict[str, Any] | None:
        impact = self.problem.get("impact")
        return dict(impact) if isinstance(impact, Mapping) else None

    def _message(self) -> str:
        lines = [f"{self.method} {self.url} -> {self.status} {self.title}: {self.detail}"]
        lines.extend(f"  {err.get('field')}: {err.get('message')}" for err in self.errors)
        return "\n".join(lines)


class ServiceUnavailable(ClientError):
    """The service did not answer (not running, unreachable, timed out, or not ready yet)."""


class BadResponse(ClientError):
    """The service answered something that is not the slipkb API."""


class AccessDenied(ProblemError):
    """401 (no token, or not a valid one) or 403 (the token lacks the role the call needs)."""

    def _message(self) -> str:
        hint = ("pass --token or set SLIPKB_TOKEN (a token from `slipkb token add`)"
                if self.status == 401 else "ask for a token with that role")
        return f"{self.method} {self.url} -> {self.status} {self.title}: {self.detail}; {hint}"
