"""The push channel between the service and a robot's detector worker (WebSocket, JSON text).

One robot, one worker connection at ``/v1/robots/{robot}/worker``. The channel is
level-triggered: on every (re)connect the worker says ``hello`` with its full state, and the
service answers with the robot's current ``decision`` in full, so a lost message or a restart on
either side converges.

Worker -> service::

    hello    {"type": "hello", "motion": "hold", "confidence": 0.9,
              "sensors": ["wrench_sensor", "tactile_sensor"],
              "active": {"decision_seq": 3, "detector": "...", "controller": "..."} | null}
    motion   {"type": "motion", "motion": "move_base", "confidence": 0.7, "t": 12.5}
    sensors  {"type": "sensors", "sensors": ["tactile_sensor"], "t": 12.6}
    slip     {"type": "slip", "detector": "...", "kind": "slip_down", "value": -2.1, "t": 13.0}
    action   {"type": "action", "controller": "...", "action": "tighten", "grip": 0.7, "t": 13.0}
    ack      {"type": "ack", "decision_seq": 4, "detector": "...", "controller": "..."}

Service -> worker::

    decision {"type": "decision", "decision_seq": 4, "motion": ..., "task": ..., "sensors": [...],
              "detector": {"name": ..., "parameters": {...}} | null,
              "controller": {"name": ..., "parameters": {...}} | null,
              "activate": ["combined_slip_detector"], "deactivate": ["tactile_slip_detector"],
              "strategy": "ranked", "kb_hash": "3f2a9c0d1e2b", "kb_revision": 7,
              "reason": "one line"}

``decision_seq`` counts this robot's decisions and only ever grows; ``kb_hash`` is the content
hash of the knowledge base the decision came from and ``kb_revision`` its number in the
knowledge base's history (null for a knowledge base served without one). ``activate``
never names what the worker has acknowledged as active (§3.3 of the paper: a detector is
activated only if it is not already active). A worker that acknowledges a decision the
service never sent, or sends a message that does not parse, is closed with code 1008 (policy
violation) and a reason.

How the service (:mod:`slipkb.service.fleet`) fills this in:

* The first message must be ``hello``. The service sends a decision only once it knows both
  contexts: before the planner set a task (or while ``motion`` is null) there is none; it
  comes as soon as both are known. Every decision message has a new ``decision_seq``; after a
  service restart the counter continues above the ``active.decision_seq`` of the worker's hello.
* A decision is pushed when what the worker acts on changes: motion, task, sensors, detector,
  controller or their parameters. A strategy swap that keeps all of these pushes nothing.
* ``activate``/``deactivate`` name detectors and controllers, computed against what the worker
  runs once it applied every decision sent: its acknowledged state while nothing newer is
  unacknowledged. Unknown names (motion, sensors) close with 1008 and a reason listing the
  valid ones; so do an ack older than the last acknowledged one, and a second hello.
* Other close codes: 1001 = the service is shutting down, 1013 = not ready yet, and (4000 + the
  HTTP status of the same refusal, where there is one)

  ====  ==========================================================================================
  4000  replaced by a newer connection for the same robot with the same token: reconnect after a
        hold-off that grows with each displacement in a row (``clients/worker_link.py``), so two
        workers fighting over a robot settle and a displaced legitimate one is never off for good
  4004  the robot is not registered and this connection may not register it (the reason names no
        other robot): do not reconnect automatically
  4008  no ``hello`` within the service's ``hello_timeout_seconds`` (5 s by default): reconnect
  4009  the fleet is full (``max_robots``): do not reconnect automatically
  4010  the robot was removed (``DELETE /v1/robots/{robot}``): do not reconnect (that would
        register it again)
  4401  no token, or not a valid one (``Authorization: Bearer`` of the handshake), before hello
  4403  the token may not serve this robot (no ``worker`` role, or bound to other robots), or
        the handshake's ``Origin`` is not an allowed one, before hello
  4409  the robot's worker is connected with another token: refused at hello, the current
        worker keeps the channel (it is retried like 4000)
  ====  ==========================================================================================
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter
from slipkb.ontology.model import SlipKind

#: Close codes of the channel (the table above).
CLOSE_REPLACED = 4000
CLOSE_UNKNOWN_ROBOT = 4004
CLOSE_HELLO_TIMEOUT = 4008
CLOSE_FLEET_FULL = 4009
CLOSE_REMOVED = 4010
CLOSE_UNAUTHORIZED = 4401
CLOSE_FORBIDDEN = 4403
CLOSE_TAKEN = 4409


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ActiveState(_Message):
    decision_seq: int = Field(ge=0)
    detector: str | None
    controller: str | None


class Hello(_Message):
    type: Literal["hello"] = "hello"
    motion: str | None = None
    confidence: float = Field(default=1.0, ge=0.0, le=1.0)
    sensors: list[str]
    active: ActiveState | None = None


class MotionChange(_Message):
    type: Literal["motion"] = "motion"
    motion: str
    confidence: float = Field(ge=0.0, le=1.0)
    t: float | None = None


class SensorsChange(_Message):
    type: Literal["sensors"] = "sensors"
    sensors: list[str]
    t: float | None = None


class SlipMessage(_Message):
    type: Literal["slip"] = "slip"
    detector: str
    kind: SlipKind
    value: float
    t: float


class ControllerAction(_Message):
    type: Literal["action"] = "action"
    controller: str
    action: str
    grip: float | None = None
    t: float


class Ack(_Message):
    type: Literal["ack"] = "ack"
    decision_seq: int = Field(ge=0)
    detector: str | None
    controller: str | None


WorkerMessage = Annotated[
    Hello | MotionChange | SensorsChange | SlipMessage | ControllerAction | Ack,
    Field(discriminator="type"),
]
worker_message = TypeAdapter(WorkerMessage)


class Selected(_Message):
    name: str
    parameters: dict[str, Any]


class DecisionMessage(_Message):
    type: Literal["decision"] = "decision"
    decision_seq: int = Field(ge=1)
    motion: str
    task: str
    sensors: list[str]
    detector: Selected | None
    controller: Selected | None
    activate: list[str]
    deactivate: list[str]
    strategy: str
    kb_hash: str
    kb_revision: int | None = None
    reason: str


def parse_worker_message(text: str | bytes) -> WorkerMessage:
    """Parse one message from a worker; raises ``pydantic.ValidationError`` on garbage."""
    return worker_message.validate_json(text)
