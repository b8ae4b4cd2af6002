"""Typed clients of the slipkb service for task planners (sync and async, on httpx).

>>> client = PlannerClient("http://127.0.0.1:8000")
>>> client.set_task("cob3", "carry")
>>> client.decide("move_base", "carry").detector
'combined_slip_detector'
>>> for event in client.events("cob3", limit=3):
...     print(event.type, event.data)
>>> for event in client.fleet_events(limit=3):  # every robot's, and fleet events (revision)
...     print(event.type, event.data["robot"], event.data)

The HTTP layer is injectable (``http=httpx.Client(transport=...)``), so tests can hand the
clients the service's in-process transport. Errors: see :mod:`slipkb.clients.errors`.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import quote

import httpx
from slipkb.clients.errors import BadResponse, ClientError, ProblemError, ServiceUnavailable

# --- results -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CandidateResult:
    kind: str
    name: str
    score: int | None
    selected: bool
    reason: str


@dataclass(frozen=True)
class DecisionResult:
    """A decision as the service answered it; ``raw`` is the JSON object."""

    motion: str
    task: str
    sensors: tuple[str, ...]
    detector: str | None
    controller: str | None
    strategy: str
    kb_hash: str
    summary: str
    candidates: tuple[CandidateResult, ...]
    raw: Mapping[str, Any] = field(repr=False, compare=False)
    kb_revision: int | None = None

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> DecisionResult:
        try:
            explanation = data.get("explanation") or {}
            return cls(
                motion=data["motion"],
                task=data["task"],
                sensors=tuple(data.get("sensors") or ()),
                detector=data.get("detector"),
                controller=data.get("controller"),
                strategy=data["strategy"],
                kb_hash=data["kb_hash"],
                kb_revision=data.get("kb_revision"),
                summary=explanation.get("summary", ""),
                candidates=tuple(
                    CandidateResult(
                        c["kind"],
                        c["name"],
                        c.get("score"),
                        bool(c["selected"]),
                        c.get("reason", ""),
                    )
                    for c in explanation.get("candidates", ())
                ),
                raw=data,
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise BadResponse(f"not a slipkb decision: {exc!r} in {data!r:.200}") from exc


@dataclass(frozen=True)
class ActiveState:
    """What a robot's worker acknowledged as running."""

    decision_seq: int
    detector: str | None
    controller: str | None


@dataclass(frozen=True)
class RobotState:
    """A robot as the service holds it; ``raw`` is the JSON object."""

    robot: str
    task: str | None
    motion: str | None
    confidence: float | None
    sensors: tuple[str, ...] | None
    strategy: str
    decision_seq: int
    decision: DecisionResult | None
    acknowledged: ActiveState | None
    worker_connected: bool
    raw: Mapping[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RobotState:
        try:
            ack = data.get("acknowledged")
            sensors = data.get("sensors")
            return cls(
                robot=data["robot"],
                task=data.get("task"),
                motion=data.get("motion"),
                confidence=data.get("confidence"),
                sensors=tuple(sensors) if sensors is not None else None,
                strategy=data["strategy"],
                decision_seq=int(data["decision_seq"]),
                decision=DecisionResult.from_json(data["decision"])
                if data.get("decision")
                else None,
                acknowledged=ActiveState(
                    ack["decision_seq"], ack.get("detector"), ack.get("controller")
                )
                if ack
                else None,
                worker_connected=bool(data.get("worker_connected")),
                raw=data,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise BadResponse(f"not a slipkb robot state: {exc!r} in {data!r:.200}") from exc


@dataclass(frozen=True)
class Strategies:
    names: tuple[str, ...]
    current: str
    default: str
    kb_hash: str


@dataclass(frozen=True)
class StrategyChange:
    strategy: str
    previous: str
    changed: tuple[str, ...]  # robots whose decision changed (and got a push)


@dataclass(frozen=True)
class KbReload:
    kb_hash: str
    previous_kb_hash: str
    changed: tuple[str, ...]  # robots whose decision changed (and got a push)


@dataclass(frozen=True)
class Event:
    """One server-sent event: ``type`` is state, decision, task, slip, action, worker or lost,
    or on the fleet stream also a fleet event such as ``revision``. ``data["robot"]`` names
    the robot (None for a fleet event and the fleet stream's ``state``)."""

    type: str
    data: Mapping[str, Any]
    id: int | None = None


class SSEParser:
    """Turns the lines of a ``text/event-stream`` into :class:`Event` values."""

    def __init__(self) -> None:
        self._event = "message"
        self._data: list[str] = []
        self._id: int | None = None

    def feed(self, line: str) -> Event | None:
        """Feed one line (without its newline); returns an event when a blank line ends one."""
        if line == "":
            if not self._data:
                self._event = "message"
                return None
            text = "\n".join(self._data)
            event_type, event_id = self._event, self._id
            self._event, self._data, self._id = "message", [], None
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise BadResponse(f"event {event_type!r} carries no JSON: {text!r:.200}") from exc
            return Event(event_type, data, event_id)
        if line.startswith(":"):
            return None  # a comment: the heartbeat
        name, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if name == "event":
            self._event = value
        elif name == "data":
            self._data.append(value)
        elif name == "id":
            self._id = int(value) if value.isdigit() else None
        return None


# --- shared request building and answer reading ------------------------------------------------


def _robot_path(robot: str) -> str:
    return f"/v1/robots/{quote(robot, safe='')}"


def _decide_body(
    motion: str, task: str, sensors: Iterable[str] | None, strategy: str | None
) -> dict[str, Any]:
    body: dict[str, Any] = {"motion": motion, "task": task}
    if sensors is not None:
        body["sensors"] = list(sensors)
    if strategy is not None:
        body["strategy"] = strategy
    return body


def _unreachable(method: str, url: str, exc: Exception) -> ServiceUnavailable:
    return ServiceUnavailable(
        f"{method} {url}: cannot reach the slipkb service ({type(exc).__name__}: {exc}); "
        "is `slipkb serve` running there?"
    )


def _read(response: httpx.Response) -> Any:
    method, url = response.request.method, str(response.request.url)
    if response.status_code >= 400:
        try:
            problem = response.json()
            if not isinstance(problem, dict):
                raise ValueError("not an object")
        except ValueError:
            problem = {"title": response.reason_phrase, "detail": response.text[:200]}
        if response.status_code == 503:
            raise ServiceUnavailable(
                f"{method} {url} -> 503: {problem.get('detail', 'not ready')}; retry shortly"
            )
        raise ProblemError(method, url, response.status_code, problem)
    try:
        return response.json()
    except ValueError as exc:
        raise BadResponse(
            f"{method} {url}: the answer is not JSON: {response.text[:200]!r}"
        ) from exc


def _strategies(data: Mapping[str, Any]) -> Strategies:
    return Strategies(
        tuple(data["strategies"]), data["current"], data["default"], data["kb_hash"]
    )


def _change(data: Mapping[str, Any]) -> StrategyChange:
    return StrategyChange(data["strategy"], data["previous"], tuple(data["changed"]))


def _reload(data: Mapping[str, Any]) -> KbReload:
    return KbReload(data["kb_hash"], data["previous_kb_hash"], tuple(data["changed"]))


def _stream_timeout(timeout: float) -> httpx.Timeout:
    # An event stream may stay quiet between heartbeats: no read timeout.
    return httpx.Timeout(timeout, read=None)


class PlannerClient:
    """Synchronous client of every slipkb endpoint.

    Args:
        base_url: where the service runs, e.g. ``http://127.0.0.1:8000``.
        http: the httpx client to use (tests pass one over an in-process transport); by default
            the client makes and owns one.
        timeout: seconds per request of the client it makes (an ``http`` client passed in
            keeps its own timeouts, except that event streams never time out between events).
    """

    def __init__(
        self, base_url: str, *, http: httpx.Client | None = None, timeout: float = 5.0
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self._owned = http is None
        self._http = http or httpx.Client(timeout=timeout)
        self.timeout = timeout

    def close(self) -> None:
        if self._owned:
            self._http.close()

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, body: Any = None) -> Any:
        url = self.base_url + path
        try:
            response = self._http.request(method, url, json=body)
        except (httpx.TransportError, httpx.TimeoutException) as exc:
            raise _unreachable(method, url, exc) from exc
        except httpx.HTTPError as exc:
            raise ClientError(f"{method} {url}: {exc}") from exc
        return _read(response)

    def health(self) -> dict[str, Any]:
        return dict(self._call("GET", "/v1/health"))

    def ready(self) -> dict[str, Any]:
        """Readiness (knowledge base compiled); raises :class:`ServiceUnavailable` if not."""
        return dict(self._call("GET", "/v1/ready"))

    def motion_contexts(self) -> list[dict[str, Any]]:
        return list(self._call("GET", "/v1/motion-contexts")["motion_contexts"])

    def task_contexts(self) -> list[dict[str, Any]]:
        return list(self._call("GET", "/v1/task-contexts")["task_contexts"])

    def detectors(self) -> list[dict[str, Any]]:
        return list(self._call("GET", "/v1/detectors")["detectors"])

    def controllers(self) -> list[dict[str, Any]]:
        return list(self._call("GET", "/v1/controllers")["controllers"])

    def strategies(self) -> Strategies:
        return _strategies(self._call("GET", "/v1/strategies"))

    def decide(
        self,
        motion: str,
        task: str,
        *,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> DecisionResult:
        """What the robot would run in this context (a what-if; changes nothing)."""
        body = _decide_body(motion, task, sensors, strategy)
        return DecisionResult.from_json(self._call("POST", "/v1/decide", body))

    def set_task(self, robot: str, task: str) -> RobotState:
        """Set the robot's task context; its worker gets the new decision pushed."""
        data = self._call("PUT", _robot_path(robot) + "/task", {"task": task})
        return RobotState.from_json(data)

    def robot(self, robot: str) -> RobotState:
        return RobotState.from_json(self._call("GET", _robot_path(robot)))

    def robots(self) -> list[RobotState]:
        return [RobotState.from_json(r) for r in self._call("GET", "/v1/robots")["robots"]]

    def set_strategy(self, name: str) -> StrategyChange:
        return _change(self._call("PUT", "/v1/strategy", {"strategy": name}))

    def reload_kb(self) -> KbReload:
        """Make the service load its knowledge base again (after edits) and swap it in."""
        return _reload(self._call("POST", "/v1/kb/reload"))

    def events(self, robot: str, *, limit: int | None = None) -> Iterator[Event]:
        """Follow the robot's events: first its ``state``, then each event as it happens.

        A robot the service has not seen yet can be followed too: its ``state`` is blank and
        its events come once its task is set or its worker connects.
        ``limit`` ends the stream after that many events (the state not counted).
        """
        return self._events(_robot_path(robot) + "/events", limit)

    def fleet_events(self, *, limit: int | None = None) -> Iterator[Event]:
        """Follow every robot's events and the fleet's (``revision``, ...): first a ``state``
        with every robot (``data["robots"]``), then each event, naming its robot in
        ``data["robot"]`` (None for a fleet event).

        ``limit`` ends the stream after that many events (the state not counted).
        """
        return self._events("/v1/events", limit)

    def _events(self, path: str, limit: int | None) -> Iterator[Event]:
        url = self.base_url + path
        params = {"limit": limit} if limit is not None else None
        try:
            with self._http.stream(
                "GET", url, params=params, timeout=_stream_timeout(self.timeout)
            ) as response:
                if response.status_code >= 400:
                    response.read()
                    _read(response)
                parser = SSEParser()
                for line in response.iter_lines():
                    event = parser.feed(line)
                    if event is not None:
                        yield event
        except (httpx.TransportError, httpx.TimeoutException) as exc:
            raise _unreachable("GET", url, exc) from exc


class AsyncPlannerClient:
    """The asynchronous twin of :class:`PlannerClient` (same methods, awaited)."""

    def __init__(
        self, base_url: str, *, http: httpx.AsyncClient | None = None, timeout: float = 5.0
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self._owned = http is None
        self._http = http or httpx.AsyncClient(timeout=timeout)
        self.timeout = timeout

    async def aclose(self) -> None:
        if self._owned:
            await self._http.aclose()

    async def __aenter__(self) -> AsyncPlannerClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _call(self, method: str, path: str, body: Any = None) -> Any:
        url = self.base_url + path
        try:
            response = await self._http.request(method, url, json=body)
        except (httpx.TransportError, httpx.TimeoutException) as exc:
            raise _unreachable(method, url, exc) from exc
        except httpx.HTTPError as exc:
            raise ClientError(f"{method} {url}: {exc}") from exc
        return _read(response)

    async def health(self) -> dict[str, Any]:
        return dict(await self._call("GET", "/v1/health"))

    async def ready(self) -> dict[str, Any]:
        return dict(await self._call("GET", "/v1/ready"))

    async def motion_contexts(self) -> list[dict[str, Any]]:
        return list((await self._call("GET", "/v1/motion-contexts"))["motion_contexts"])

    async def task_contexts(self) -> list[dict[str, Any]]:
        return list((await self._call("GET", "/v1/task-contexts"))["task_contexts"])

    async def detectors(self) -> list[dict[str, Any]]:
        return list((await self._call("GET", "/v1/detectors"))["detectors"])

    async def controllers(self) -> list[dict[str, Any]]:
        return list((await self._call("GET", "/v1/controllers"))["controllers"])

    async def strategies(self) -> Strategies:
        return _strategies(await self._call("GET", "/v1/strategies"))

    async def decide(
        self,
        motion: str,
        task: str,
        *,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> DecisionResult:
        body = _decide_body(motion, task, sensors, strategy)
        return DecisionResult.from_json(await self._call("POST", "/v1/decide", body))

    async def set_task(self, robot: str, task: str) -> RobotState:
        data = await self._call("PUT", _robot_path(robot) + "/task", {"task": task})
        return RobotState.from_json(data)

    async def robot(self, robot: str) -> RobotState:
        return RobotState.from_json(await self._call("GET", _robot_path(robot)))

    async def robots(self) -> list[RobotState]:
        data = await self._call("GET", "/v1/robots")
        return [RobotState.from_json(r) for r in data["robots"]]

    async def set_strategy(self, name: str) -> StrategyChange:
        return _change(await self._call("PUT", "/v1/strategy", {"strategy": name}))

    async def reload_kb(self) -> KbReload:
        return _reload(await self._call("POST", "/v1/kb/reload"))

    def events(self, robot: str, *, limit: int | None = None) -> AsyncIterator[Event]:
        """Follow the robot's events (see :meth:`PlannerClient.events`)."""
        return self._events(_robot_path(robot) + "/events", limit)

    def fleet_events(self, *, limit: int | None = None) -> AsyncIterator[Event]:
        """Follow the fleet's events (see :meth:`PlannerClient.fleet_events`)."""
        return self._events("/v1/events", limit)

    async def _events(self, path: str, limit: int | None) -> AsyncIterator[Event]:
        url = self.base_url + path
        params = {"limit": limit} if limit is not None else None
        try:
            async with self._http.stream(
                "GET", url, params=params, timeout=_stream_timeout(self.timeout)
            ) as response:
                if response.status_code >= 400:
                    await response.aread()
                    _read(response)
                parser = SSEParser()
                async for line in response.aiter_lines():
                    event = parser.feed(line)
                    if event is not None:
                        yield event
        except (httpx.TransportError, httpx.TimeoutException) as exc:
            raise _unreachable("GET", url, exc) from exc
