"""Robots: the planner sets the task, reads the state, and follows the events (SSE).

The event stream's shape is :mod:`slipkb.service.http.sse`'s; the fleet's is
:mod:`slipkb.service.http.routes_events`.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from slipkb.ontology.errors import UnknownNameError
from slipkb.ontology.protocol import MAX_NAME_LENGTH, NAME_PATTERN
from slipkb.service.http.deps import HubDep, RuntimeDep
from slipkb.service.http.problems import unknown_name
from slipkb.service.http.sse import AT_CAPACITY, EventStream, LimitQuery, SecondsQuery

router = APIRouter(prefix="/v1/robots", tags=["robots"])

# Not starting with a dot: "." and ".." would be read as path segments by every HTTP client.
ROBOT_PATTERN = r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,63}$"
RobotName = Annotated[
    str,
    Path(
        pattern=ROBOT_PATTERN,
        description="robot id (letters, digits, _ . -; not starting with a dot)",
        examples=["cob3"],
    ),
]


class TaskRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"task": "pick"}]})

    task: str = Field(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                      description="task context: pick, carry, ...")


_STATE_EXAMPLE = {
    "robot": "cob3",
    "task": "carry",
    "motion": "move_base",
    "confidence": 0.93,
    "sensors": ["tactile_sensor", "wrench_sensor"],
    "strategy": "ranked",
    "decision_seq": 4,
    "decision": {"detector": "combined_slip_detector", "controller": "tighten_on_slip_controller"},
    "acknowledged": {
        "decision_seq": 4,
        "detector": "combined_slip_detector",
        "controller": "tighten_on_slip_controller",
    },
    "worker_connected": True,
}


@router.get("", summary="Every robot the service knows")
async def robots(hub: HubDep) -> dict[str, Any]:
    return {"robots": [state.to_json() for state in hub.robots()]}


@router.put(
    "/{robot}/task",
    summary="Set the robot's task context (creates the robot; its worker gets a push on change)",
    responses={200: {"content": {"application/json": {"example": _STATE_EXAMPLE}}}},
)
async def set_task(robot: RobotName, body: TaskRequest, hub: HubDep) -> dict[str, Any]:
    try:
        state = hub.set_task(robot, body.task)
    except UnknownNameError as exc:
        raise unknown_name(exc, field="task" if exc.kind == "task context" else None) from exc
    return state.to_json()


@router.get(
    "/{robot}",
    summary="Contexts, sensors, current decision with explanation, what the worker acknowledged",
    responses={
        200: {"content": {"application/json": {"example": _STATE_EXAMPLE}}},
        404: {"description": "unknown robot (lists the known ones)"},
    },
)
async def robot(robot: RobotName, hub: HubDep) -> dict[str, Any]:
    try:
        return hub.robot(robot).to_json()
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404) from exc


@router.get(
    "/{robot}/events",
    summary="Server-sent events of one robot, also one not seen yet: state, decision, task, "
    "slip, action, worker, lost",
    description="Opens for any valid robot name: a robot the service has not seen yet starts "
    "with its blank `state` and streams its events once its task is set or its worker "
    "connects (subscribing does not create it). The data of every event names its robot "
    '(`"robot"`) and has a time `"t"`; ids grow across the service. At most '
    "`max_event_streams` streams (this and `GET /v1/events` together) are open at once.",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {
                "text/event-stream": {
                    "example": "id: 7\nevent: slip\ndata: "
                    '{"robot":"cob3","t":12.5,"type":"slip","detector":"force_slip_detector",'
                    '"kind":"slip_down","value":1.7}\n\n'
                }
            }
        },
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
