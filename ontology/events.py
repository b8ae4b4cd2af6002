"""The data of the server-sent events (``GET /v1/robots/{robot}/events``, ``GET /v1/events``).

One model per event kind: the hub builds every event it publishes through its model
(:meth:`EventData.payload`), and the AsyncAPI document (``GET /asyncapi.json``) takes the
events' schemas from the same models, so the code and the contract cannot drift apart.

A model holds the event's own fields. The stream adds, to every event but ``state`` and
``lost``, ``"robot"`` (its robot; null for a fleet event such as ``revision``) and ``"t"``
(the Unix time the hub published it) in front (:data:`ENVELOPE`, :mod:`slipkb.service.http.sse`).
Nested records that other interfaces describe (a decision's explanation, a robot's view, a
revision's impact) are JSON objects here; their own schemas are the HTTP API's.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue, StringConstraints
from slipkb.ontology.protocol import (
    MAX_SEQ,
    ROBOT_PATTERN,
    CommandInfo,
    ControllerAction,
    DecisionMessage,
    MotionSource,
    Name,
    SignalMessage,
    SlipMessage,
)

#: A JSON object whose schema another interface gives (the HTTP API's robot and decision views).
JsonObject = dict[str, JsonValue]
#: A robot's id, as in the paths.
RobotName = Annotated[str, StringConstraints(pattern=ROBOT_PATTERN)]
#: Unix time, seconds.
UnixTime = Annotated[float, Field(ge=0.0)]


class EventData(BaseModel):
    """An event's own fields; ``event`` is its kind, the stream's ``event:`` line."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False,
        json_schema_serialization_defaults_required=True,
    )
    event: ClassVar[str]
    #: Whether the stream adds ``robot`` and ``t`` in front (all but ``state`` and ``lost``).
    enveloped: ClassVar[bool] = True
    #: Which streams carry it: a robot's (``robot``), the fleet's (``fleet``).
    streams: ClassVar[tuple[str, ...]] = ("robot", "fleet")

    def payload(self) -> dict[str, Any]:
        """The event's data, JSON-ready (fields left unset are left out, as on the wire)."""
        return self.model_dump(exclude_unset=True)


#: How a robot came to be registered.
RegisteredVia = Literal["register", "task", "worker", "replica"]


class RegisteredEvent(EventData):
    """The robot was registered (by ``PUT /v1/robots/{robot}``, its first task, its worker's
    hello, or through another replica sharing the store)."""

    event = "registered"
    via: RegisteredVia


class RemovedEvent(EventData):
    """The robot was removed (``DELETE /v1/robots/{robot}``); its own streams end after it."""

    event = "removed"


class TaskEvent(EventData):
    """The planner set the robot's task context."""

    event = "task"
    task: Name


class WorkerEvent(EventData):
    """The robot's worker connected (``replaced``: it displaced an older connection) or left."""

    # ``replaced`` is sent only when connected: not required.
    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False,
        json_schema_serialization_defaults_required=False,
    )
    event = "worker"
    connected: bool
    #: Only when ``connected``.
    replaced: bool | None = None
    session: Annotated[int, Field(ge=1)]


class MotionEvent(EventData):
    """The robot's motion context, who set it (``source``), why (``note``), the command."""

    event = "motion"
    motion: Name | None
    confidence: Annotated[float, Field(ge=0.0, le=1.0)] | None
    source: MotionSource | None
    note: str | None
    command: CommandInfo | None


class SensorsEvent(EventData):
    """The sensors delivering healthy data, and why each other one is left out."""

    event = "sensors"
    sensors: list[Name]
    sensor_health: dict[Name, str]


class DecisionEvent(DecisionMessage, EventData):
    """A decision pushed (the worker's ``decision`` message) with its explanation."""

    event = "decision"
    decision: JsonObject


class SlipEvent(SlipMessage, EventData):
    """A slip the worker's detector saw (its message's fields; ``t`` is the worker's clock,
    ``received`` the service's Unix time of its arrival)."""

    event = "slip"
    received: UnixTime


class ActionEvent(ControllerAction, EventData):
    """A grasp controller's action (its message's fields and ``received``)."""

    event = "action"
    received: UnixTime


class SignalEvent(SignalMessage, EventData):
    """The active detector's downsampled output, on the robot's own stream only."""

    event = "signal"
    streams = ("robot",)
    received: UnixTime


class RevisionEvent(EventData):
    """A new revision of the knowledge base went live (a fleet event: ``robot`` null)."""

    event = "revision"
    streams = ("fleet",)
    applied: bool
    dry_run: bool
    kb_revision: Annotated[int, Field(ge=1, le=MAX_SEQ)] | None
    kb_hash: str
    previous: JsonObject
    revision: JsonObject
    impact: JsonObject
    pushed: list[RobotName]


class RobotStateEvent(EventData):
    """A robot stream's first event: the robot as ``GET /v1/robots/{robot}`` shows it
    (blank for one not registered yet)."""

    model_config = ConfigDict(
        extra="allow", frozen=True, allow_inf_nan=False,
        json_schema_serialization_defaults_required=True,
    )
    event = "state"
    enveloped = False
    streams = ("robot",)
    robot: RobotName
    task: Name | None
    motion: Name | None
    sensors: list[Name] | None
    decision_seq: Annotated[int, Field(ge=0, le=MAX_SEQ)]
    decision: JsonObject | None
    worker_connected: bool


class FleetStateEvent(EventData):
    """The fleet stream's first event: every robot as ``GET /v1/robots`` lists it."""

    event = "state"
    enveloped = False
    streams = ("fleet",)
    robot: None
    robots: list[JsonObject]


class LostEvent(EventData):
    """The reader fell behind: ``dropped`` events were left out before the next one (no id)."""

    event = "lost"
    enveloped = False
    robot: RobotName | None
    dropped: Annotated[int, Field(ge=1)]


#: Every event kind the streams carry (each model says which streams): the AsyncAPI
#: document's messages, and what the contract check validates each event against.
EVENTS: tuple[type[EventData], ...] = (
    RobotStateEvent,
    FleetStateEvent,
    LostEvent,
    RegisteredEvent,
    RemovedEvent,
    TaskEvent,
    WorkerEvent,
    MotionEvent,
    SensorsEvent,
    DecisionEvent,
    SlipEvent,
    ActionEvent,
    SignalEvent,
    RevisionEvent,
)

#: What the stream puts in front of an enveloped event's fields (JSON Schema of each).
ENVELOPE: dict[str, dict[str, Any]] = {
    "robot": {
        "anyOf": [{"type": "string", "pattern": ROBOT_PATTERN}, {"type": "null"}],
        "description": "the event's robot; null for a fleet event (revision)",
    },
    "t": {
        "type": "number",
        "minimum": 0,
        "description": "Unix time the hub published it (slip, action, signal: the worker's t)",
    },
}


def event_model(kind: str, stream: str) -> type[EventData] | None:
    """The model of events of ``kind`` on a ``stream`` (``robot`` or ``fleet``), if any."""
    for model in EVENTS:
        if model.event == kind and stream in model.streams:
            return model
    return None
