"""Errors as RFC 9457 problem details (``application/problem+json``).

Every 4xx answer has ``type``, ``title``, ``status``, ``detail`` and ``instance``; validation
errors add ``errors: [{field, message, valid}]`` naming the bad field and, where the set is
known, the valid values. A full bounded room (:class:`~slipkb.ontology.errors.CapacityError`,
e.g. too many event streams open) is a 503 with ``Retry-After``. :class:`BodySizeLimit`
refuses oversized bodies (413) before anything parses them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from slipkb.ontology.errors import (
    CapacityError,
    KnowledgeBaseError,
    UnknownNameError,
    UnknownNamesError,
)
from slipkb.service.replicas.database import StoreUnavailable
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

PROBLEM_BASE = "https://slipkb.org/problems/"
MEDIA_TYPE = "application/problem+json"
#: Seconds a client refused for capacity is asked to wait (``Retry-After``).
RETRY_AFTER_SECONDS = 5

#: UnknownNameError.kind -> the request field that carries such a name.
KIND_FIELDS = {
    "motion context": "motion",
    "task context": "task",
    "sensor": "sensors",
    "strategy": "strategy",
    "robot": "robot",
    "detector": "strategy",
}


class ProblemError(Exception):
    """Raised by a route to answer with a problem detail."""

    def __init__(
        self,
        status: int,
        slug: str,
        title: str,
        detail: str,
        errors: Sequence[dict[str, Any]] | None = None,
        *,
        headers: dict[str, str] | None = None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status, self.slug, self.title, self.detail = status, slug, title, detail
        self.errors = list(errors or [])
        self.headers = headers
        #: Extension members of the problem (RFC 9457 §3.2), e.g. a rejected change's impact.
        self.extra = extra or {}


def field_error(field: str, message: str, valid: Iterable[str] = ()) -> dict[str, Any]:
    return {"field": field, "message": message, "valid": list(valid)}


def unknown_name(
    exc: UnknownNameError, *, field: str | None = None, status: int = 422
) -> ProblemError:
    """An unknown name as a problem that lists the valid names."""
    where = field or KIND_FIELDS.get(exc.kind, exc.kind.replace(" ", "_"))
    slug = "unknown-robot" if exc.kind == "robot" else "unknown-name"
    title = "Unknown robot" if exc.kind == "robot" else f"Unknown {exc.kind}"
    return ProblemError(status, slug, title, str(exc), [field_error(where, str(exc), exc.valid)])


def unknown_names(exc: UnknownNamesError) -> ProblemError:
    """Every unknown name of one query as one 422 problem, each error located by its field."""
    errors = [field_error(bad.field, bad.message, bad.valid) for bad in exc.names]
    detail = "; ".join(bad.message for bad in exc.names)
    return ProblemError(422, "unknown-name", "Unknown name", detail, errors)


def problem_response(
    request_path: str,
    status: int,
    slug: str,
    title: str,
    detail: str,
    errors: Sequence[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
    extra: dict[str, Any] | None = None,
) -> Response:
    body: dict[str, Any] = {
        **(extra or {}),
        "type": PROBLEM_BASE + slug,
        "title": title,
        "status": status,
        "detail": detail,
        "instance": request_path,
    }
    if errors:
        body["errors"] = list(errors)
    return Response(json.dumps(body), status_code=status, media_type=MEDIA_TYPE, headers=headers)


def _field(loc: Sequence[Any]) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in {"body", "query", "path", "header", "cookie"}:
        parts = parts[1:]
    return ".".join(parts) or "body"


def _valid(error: dict[str, Any]) -> list[str]:
    expected = (error.get("ctx") or {}).get("expected")
    if not isinstance(expected, str):
        return []
    # pydantic writes literal choices as "'a', 'b' or 'c'".
    return [part.strip(" '\"") for part in expected.replace(" or ", ",").split(",") if part.strip()]


async def _validation_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)  # registered for this type only
    errors = list(exc.errors())
    malformed = [e for e in errors if e.get("type") == "json_invalid"]
    if malformed:
        err = malformed[0]
        message = str(err.get("msg", "invalid JSON"))
        detail = f"the request body is not valid JSON: {message}"
        return problem_response(
            request.url.path,
            400,
            "malformed-json",
            "Malformed JSON",
            detail,
            [field_error("body", message)],
        )
    items = [
        field_error(_field(e.get("loc", ())), str(e.get("msg", "invalid")), _valid(e))
        for e in errors
    ]
    detail = "; ".join(f"{i['field']}: {i['message']}" for i in items)
    return problem_response(request.url.path, 422, "validation", "Invalid request", detail, items)


async def _problem_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ProblemError)
    return problem_response(
        request.url.path, exc.status, exc.slug, exc.title, exc.detail, exc.errors,
        headers=exc.headers, extra=exc.extra,
    )


async def _unknown_name_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, UnknownNameError)
    p = unknown_name(exc, status=404 if exc.kind == "robot" else 422)
    return problem_response(request.url.path, p.status, p.slug, p.title, p.detail, p.errors)


async def _capacity_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, CapacityError)
    return problem_response(
        request.url.path,
        503,
        "at-capacity",
        "At capacity",
        str(exc),
        headers={"Retry-After": str(RETRY_AFTER_SECONDS)},
    )


async def _store_handler(request: Request, exc: Exception) -> Response:
    # The shared store failed during a write: nothing of it was committed there.
    return problem_response(
        request.url.path, 503, "store-unavailable", "Shared store unavailable",
        f"{exc}; nothing was committed: retry once the store is back",
        headers={"Retry-After": str(RETRY_AFTER_SECONDS)},
    )


async def _kb_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, KnowledgeBaseError)
    items = [field_error(p.location(), f"[{p.check}] {p.message}") for p in exc.problems]
    return problem_response(
        request.url.path, 422, "invalid-knowledge-base", "Invalid knowledge base", str(exc), items
    )


async def _http_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code == 404:
        detail = f"no route {request.method} {request.url.path}; the API is listed at /docs"
        return problem_response(request.url.path, 404, "not-found", "Not found", detail)
    if exc.status_code == 405:
        detail = f"{request.method} is not allowed on {request.url.path}"
        return problem_response(
            request.url.path,
            405,
            "method-not-allowed",
            "Method not allowed",
            detail,
            headers=dict(exc.headers or {}),
        )
    return problem_response(
        request.url.path,
        exc.status_code,
        "http-error",
        str(exc.detail),
        str(exc.detail),
        headers=dict(exc.headers or {}),
    )


def install(app: FastAPI) -> None:
    """Register the problem-detail handlers on ``app``."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(ProblemError, _problem_handler)
    app.add_exception_handler(UnknownNameError, _unknown_name_handler)
    app.add_exception_handler(KnowledgeBaseError, _kb_handler)
    app.add_exception_handler(CapacityError, _capacity_handler)
    app.add_exception_handler(StoreUnavailable, _store_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)


class BodySizeLimit:
    """ASGI middleware: answer 413 to a body larger than ``max_bytes`` before it is parsed.

    A declared ``Content-Length`` is checked at once; a chunked body is counted as it arrives
    and buffered (at most the limit), then replayed to the app. Paths under a prefix of
    ``larger`` (knowledge-base files) have that limit instead.
    """

    def __init__(
        self, app: ASGIApp, max_bytes: int, larger: Mapping[str, int] | None = None
    ) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.larger = dict(larger or {})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        limit = next((n for p, n in self.larger.items() if path.startswith(p)), self.max_bytes)
        length: int | None = None
        chunked = False
        for name, value in scope["headers"]:
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    length = None
            elif name == b"transfer-encoding" and b"chunked" in value.lower():
                chunked = True
        if length is not None:
            if length > limit:
                await self._too_large(scope, send, f"{length} bytes declared", limit)
                return
            await self.app(scope, receive, send)
            return
        if not chunked:
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                await self._too_large(scope, send, f"more than {limit} bytes sent", limit)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _too_large(self, scope: Scope, send: Send, what: str, limit: int) -> None:
        detail = f"the request body is too large ({what}); the limit is {limit} bytes"
        response = problem_response(
            scope.get("path", ""),
            413,
            "body-too-large",
            "Request body too large",
            detail,
            [field_error("body", detail)],
        )
        await response(scope, _no_receive, send)


async def _no_receive() -> Message:
    return {"type": "http.disconnect"}
