"""Robots: registered and removed, the planner sets the task and announces motions, reads the
state (the list in pages), and follows the events (SSE).

Every answer to a change (registration, task, removal) is sent once the change is committed
to the robot store (:meth:`~slipkb.service.fleet.hub.Hub.committed`). An unknown robot is a
404 that names no other robot. The event stream's shape is :mod:`slipkb.service.http.sse`'s;
the fleet's is :mod:`slipkb.service.http.routes_events`.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from typing import Annotated, Any, get_args
from urllib.parse import urlencode

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator
from slipkb.ontology.errors import UnknownNameError
from slipkb.ontology.protocol import (
    MAX_COMMAND_SECONDS,
    MAX_NAME_LENGTH,
    NAME_PATTERN,
    ROBOT_PATTERN,
    MotionSource,
)
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.robots import FleetFullError
from slipkb.service.http.deps import HubDep, RuntimeDep
from slipkb.service.http.problems import ProblemError, unknown_name
from slipkb.service.http.sse import (
    AT_CAPACITY,
    EVENT_STREAM,
    EventStream,
    LimitQuery,
    SecondsQuery,
)
from slipkb.service.http.views import RobotPage, RobotState
from slipkb.service.replicas.database import StoreUnavailable

log = logging.getLogger(__name__)

router = APIRouter(prefix="/v1/robots", tags=["robots"])

RobotName = Annotated[
    str,
    Path(
        pattern=ROBOT_PATTERN,
        description="robot id (letters, digits, _ . -; not starting with a dot)",
        examples=["cob3"],
    ),
]
#: Robots per page of ``GET /v1/robots``: by default, and at most.
PAGE_DEFAULT, PAGE_MAX = 100, 1000

#: What the OpenAPI schema says of the refusals below.
_UNKNOWN: dict[int | str, dict[str, Any]] = {
    404: {"description": "the robot is not registered (no other robot is named)"}
}
_FULL: dict[int | str, dict[str, Any]] = {
    409: {
        "description": "the fleet is full: `max_robots` robots are registered; remove one or "
        "raise the maximum (waiting does not help, so no Retry-After)"
    }
}
_NOT_SAVED: dict[int | str, dict[str, Any]] = {
    503: {
        "description": "the change is in force but the robot store could not commit it, so "
        "a restart would forget it; retry"
    }
}


class TaskRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"task": "pick"}]})

    task: str = Field(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                      description="task context: pick, carry, ...")


#: What a robot's ``motion_source`` says (:data:`~slipkb.ontology.protocol.MotionSource`): not
#: who commands a motion.
MOTION_SOURCES: tuple[str, ...] = get_args(MotionSource)


class MotionRequest(BaseModel):
    """A motion announced for a robot: the fields of the ``command`` message its worker gets
    (:class:`~slipkb.ontology.protocol.MotionCommandMessage`)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"motion": "move_base", "duration": 3.2, "source": "planner"}]
        },
    )

    motion: str = Field(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                        description="the motion context the robot is about to start")
    duration: float = Field(gt=0.0, le=MAX_COMMAND_SECONDS, allow_inf_nan=False,
                            description="seconds the motion is expected to last")
    source: str = Field(default="planner", pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                        description="who commands it: planner, base_controller, ...",
                        json_schema_extra={"not": {"enum": list(MOTION_SOURCES)}})

    @field_validator("source")
    @classmethod
    def _a_commander(cls, source: str) -> str:
        # The words of a robot's motion_source, which this endpoint implies: who commands is
        # asked here, and "command" would read as if it said nothing.
        if source in MOTION_SOURCES:
            raise ValueError(
                "source names who commands the motion (planner, base_controller, ...); that "
                "the motion is a command is what this endpoint says"
            )
        return source


async def _committed(hub: Hub) -> None:
    """Wait until the change just made is in the robot store (a 503 if it cannot be)."""
    try:
        await hub.committed()
    except StoreUnavailable:
        raise  # a 503 store-unavailable: the shared store says what failed
    except (OSError, sqlite3.Error) as exc:
        raise ProblemError(
            503, "not-saved", "Not saved",
            f"the change is in force but could not be saved ({exc}); a restart would forget "
            "it: retry, and see the service's log",
        ) from exc


def _full(exc: FleetFullError) -> ProblemError:
    return ProblemError(409, "fleet-full", "Fleet full", str(exc))


@router.get(
    "",
    summary="The registered robots, a page at a time, in the order of their ids",
    description="`next` (and the `Link` header's `rel=\"next\"`) is the `after` of the next "
    "page, null on the last.",
    operation_id="listRobots",
    response_model=RobotPage,
)
async def robots(
    request: Request,
    response: Response,
    hub: HubDep,
    limit: Annotated[int, Query(ge=1, le=PAGE_MAX, description="robots per page")] = PAGE_DEFAULT,
    after: Annotated[
        str | None,
        Query(pattern=ROBOT_PATTERN, description="start after this robot id (need not exist)"),
    ] = None,
) -> dict[str, Any]:
    states, following = hub.robot_page(after, limit)
    if following is not None:
        query = urlencode({"limit": limit, "after": following})
        response.headers["Link"] = f'<{request.url.path}?{query}>; rel="next"'
    return {"robots": [state.to_json() for state in states], "next": following}


@router.put(
    "/{robot}",
    summary="Register a robot (201 when new, 200 when it was registered already)",
    status_code=201,
    operation_id="registerRobot",
    response_model=RobotState,
    responses={
        200: {"description": "registered already; nothing changed", "model": RobotState},
        **_FULL,
        **_NOT_SAVED,
    },
)
async def register(robot: RobotName, hub: HubDep, response: Response) -> dict[str, Any]:
    try:
        state, created = hub.register(robot)
    except FleetFullError as exc:
        raise _full(exc) from exc
    await _committed(hub)
    if created:
        response.headers["Location"] = f"/v1/robots/{robot}"
    else:
        response.status_code = 200
    return state.to_json()


@router.delete(
    "/{robot}",
    summary="Remove a robot and its task: its worker is closed (4010), its event streams end",
    status_code=204,
    operation_id="removeRobot",
    responses={**_UNKNOWN, **_NOT_SAVED},
)
async def remove(robot: RobotName, hub: HubDep) -> Response:
    try:
        hub.remove(robot)
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404) from exc
    await _committed(hub)
    return Response(status_code=204)


@router.put(
    "/{robot}/task",
    summary="Set the robot's task context (registers a new robot; its worker gets a push on "
    "change)",
    operation_id="setRobotTask",
    response_model=RobotState,
    responses={
        **_FULL,
        **_NOT_SAVED,
    },
)
async def set_task(robot: RobotName, body: TaskRequest, hub: HubDep) -> dict[str, Any]:
    try:
        state = hub.set_task(robot, body.task)
    except UnknownNameError as exc:
        raise unknown_name(exc, field="task" if exc.kind == "task context" else None) from exc
    except FleetFullError as exc:
        raise _full(exc) from exc
    await _committed(hub)
    return state.to_json()


_MOTION_DESCRIPTION = (
    "The motion takes effect at once when the knowledge base's `slip:MotionArbitration` gives "
    "commands precedence (the robot's `motion_source` becomes `command` and its worker gets "
    "the decision), and is forwarded to the worker, whose arbiter fuses it with the motion "
    "monitor from then on; its later reports say what holds (docs/motion.md). Without a "
    "worker the command is kept (not across a restart) and forwarded to one that connects "
    "while its duration lasts."
)


@router.put(
    "/{robot}/motion",
    summary="Announce the motion the robot is about to start (a commanded motion context)",
    description=_MOTION_DESCRIPTION,
    operation_id="announceMotion",
    response_model=RobotState,
    responses={
        **_UNKNOWN,
    },
)
async def command_motion(robot: RobotName, body: MotionRequest, hub: HubDep) -> dict[str, Any]:
    try:
        state = hub.command_motion(robot, body.motion, body.duration, body.source,
                                   origin=time.perf_counter())
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404 if exc.kind == "robot" else 422) from exc
    return state.to_json()


@router.delete(
    "/{robot}/motion",
    summary="Cancel the announced motion: the context goes back to the motion monitor's",
    description="Its worker is told; a robot without a command is answered as it is.",
    operation_id="cancelMotion",
    response_model=RobotState,
    responses={
        **_UNKNOWN,
    },
)
async def cancel_motion(robot: RobotName, hub: HubDep) -> dict[str, Any]:
    try:
        state = hub.cancel_motion(robot, origin=time.perf_counter())
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404) from exc
    return state.to_json()


@router.get(
    "/{robot}",
    summary="Contexts, sensors, current decision with explanation, what the worker acknowledged",
    operation_id="getRobot",
    response_model=RobotState,
    responses={
        **_UNKNOWN,
    },
)
async def robot(robot: RobotName, hub: HubDep) -> dict[str, Any]:
    try:
        return hub.robot(robot).to_json()
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404) from exc


@router.get(
    "/{robot}/events",
    summary="Server-sent events of one robot, also one not registered yet: state, registered, "
    "decision, motion, task, slip, action, signal, worker, sensors, removed, lost",
    description="Opens for any valid robot name: a robot not registered yet starts "
    "with its blank `state` and streams its events once it is registered "
    "(subscribing does not register it). `signal` (the active detector's output, "
    "downsampled, with its threshold) comes on this stream only, not the fleet's. "
    "When the robot is removed the stream sends "
    "`removed` and ends. The data of every event names its robot "
    '(`"robot"`) and has a time `"t"`; ids grow across the service. At most '
    "`max_event_streams` streams (this and `GET /v1/events` together) are open at once.",
    response_class=StreamingResponse,
    operation_id="streamRobotEvents",
    responses={
        200: EVENT_STREAM,
        **AT_CAPACITY,
    },
)
async def events(
    robot: RobotName, hub: HubDep, runtime: RuntimeDep, limit: LimitQuery = None,
    seconds: SecondsQuery = None,
) -> StreamingResponse:
    # The state first, then the subscription: nothing can fail once the stream owns it, and
    # nothing awaits in between, so no event falls between the two.
    state = hub.robot_or_blank(robot).to_json()
    return EventStream(hub.subscribe(robot), state, runtime.settings.heartbeat_seconds, limit,
                       seconds)
