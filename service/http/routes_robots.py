"""Robots: the planner sets the task, reads the state, and follows the events (SSE)."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from slipkb.ontology.errors import UnknownNameError
from slipkb.service.fleet.fanout import Event, Subscription
from slipkb.service.http.deps import HubDep, RuntimeDep
from slipkb.service.http.problems import unknown_name

router = APIRouter(prefix="/v1/robots", tags=["robots"])

ROBOT_PATTERN = r"^[A-Za-z0-9_.\-]{1,64}$"
RobotName = Annotated[
    str,
    Path(pattern=ROBOT_PATTERN, description="robot id (letters, digits, _ . -)", examples=["cob3"]),
]


class TaskRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"task": "pick"}]})

    task: str = Field(min_length=1, max_length=128, description="task context: pick, carry, ...")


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


def _sse(event: str, data: Any, event_id: int | None = None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


@router.get(
    "/{robot}/events",
    summary="Server-sent events: state, decision, task, slip, action, worker, lost",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {
                "text/event-stream": {
                    "example": 'id: 7\nevent: slip\ndata: {"robot":"cob3","kind":"slip_down"}\n\n'
                }
            }
        },
        404: {"description": "unknown robot"},
    },
)
async def events(
    robot: RobotName,
    hub: HubDep,
    runtime: RuntimeDep,
    limit: Annotated[
        int | None, Query(ge=1, description="end the stream after this many events")
    ] = None,
) -> StreamingResponse:
    try:
        sub = hub.subscribe(robot)
    except UnknownNameError as exc:
        raise unknown_name(exc, status=404) from exc
    first = _sse("state", hub.robot(robot).to_json())
    heartbeat = runtime.settings.heartbeat_seconds
    return StreamingResponse(
        _stream(sub, first, heartbeat, limit),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _stream(
    sub: Subscription, first: str, heartbeat: float, limit: int | None
) -> AsyncIterator[str]:
    # The generator is closed on client disconnect (Starlette cancels it) and ends when the
    # hub shuts down (the subscription raises EOFError), so no stream outlives the service.
    try:
        yield "retry: 2000\n" + first
        sent, reported = 0, 0
        while limit is None or sent < limit:
            try:
                event: Event | None = await sub.get(timeout=heartbeat)
            except EOFError:
                return
            if event is None:
                yield ": heartbeat\n\n"
                continue
            if sub.dropped > reported:
                yield _sse("lost", {"robot": sub.robot, "dropped": sub.dropped - reported})
                reported = sub.dropped
            yield _sse(event.type, {"robot": event.robot, "t": event.t, **event.data}, event.seq)
            sent += 1
    finally:
        sub.close()
