"""The robots the hub knows: each one's record, its read-only view, and the register of them.

A :class:`RobotRecord` holds what the hub knows of one robot: the task context the planner
set, the motion context and sensors its worker reported, the current decision, the robot's
decision counter (``decision_seq``), what the worker acknowledged as active, and its worker
session. Only the hub changes records; everyone else gets a :class:`RobotState`.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from slipkb.ontology.errors import ProtocolViolation, SlipkbError, UnknownNameError
from slipkb.ontology.model import Decision
from slipkb.ontology.protocol import ActiveState, CommandInfo, MotionSource
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.motion import Commanded


class UnknownRobotError(UnknownNameError):
    """A robot that is not registered. Its message names no other robot, nor how many there
    are: an unknown id must not be a way to list the fleet."""

    def __init__(self, name: str) -> None:
        super().__init__("robot", name, ())
        self.args = (
            f"robot {name!r} is not registered; register it with PUT /v1/robots/{{robot}}",
        )


class FleetFullError(SlipkbError):
    """Registering one more robot would exceed the configured maximum; nothing was changed."""

    def __init__(self, name: str, maximum: int) -> None:
        super().__init__(
            f"cannot register robot {name!r}: {maximum} robots are registered, the most this "
            f"service keeps (max_robots = {maximum}); remove one (DELETE /v1/robots/{{robot}}) "
            "or start the service with a larger --max-robots"
        )
        self.name, self.maximum = name, maximum


@dataclass(frozen=True)
class RobotState:
    """A read-only picture of one robot (what ``GET /v1/robots/{robot}`` shows)."""

    name: str
    task: str | None
    motion: str | None
    confidence: float | None
    sensors: tuple[str, ...] | None
    decision: Decision | None
    decision_seq: int
    acknowledged: ActiveState | None
    worker_connected: bool
    strategy: str
    kb_revision: int | None = None
    #: Unix time of the robot's registration (None: a blank state, not registered).
    registered: float | None = None
    #: Who set the motion context: ``monitor`` (the worker's motion monitor) or ``command``
    #: (a command announced to the service or taken by the worker); None before any.
    motion_source: MotionSource | None = None
    #: Why, in one line (the arbitration's note; also in front of the decision's summary).
    motion_note: str | None = None
    #: The last command as its holder reports it (the worker's arbiter; the service's own
    #: until the worker reports it, ``t`` then the service's Unix time); None: none.
    command: CommandInfo | None = None
    #: The last slip event as published (detector, kind, value, t, received), or None.
    last_slip: Mapping[str, Any] | None = None
    #: Why each sensor its worker left out is not healthy (sensor -> reason); empty: none.
    sensor_health: Mapping[str, str] = field(default_factory=dict)
    #: The replica whose worker channel holds the robot's worker (None: no worker, or one
    #: service without replicas).
    worker_replica: str | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "robot": self.name,
            "registered": self.registered,
            "task": self.task,
            "motion": self.motion,
            "confidence": self.confidence,
            "motion_source": self.motion_source,
            "motion_note": self.motion_note,
            "command": self.command.model_dump() if self.command is not None else None,
            "sensors": list(self.sensors) if self.sensors is not None else None,
            "sensor_health": dict(self.sensor_health),
            "strategy": self.strategy,
            "kb_revision": self.kb_revision,
            "decision_seq": self.decision_seq,
            "decision": self.decision.to_json() if self.decision else None,
            "acknowledged": self.acknowledged.model_dump() if self.acknowledged else None,
            "worker_connected": self.worker_connected,
            "worker_replica": self.worker_replica,
            "last_slip": dict(self.last_slip) if self.last_slip is not None else None,
        }


@dataclass
class RobotRecord:
    """The hub's own, changing record of one robot (handed out only as a :class:`RobotState`)."""

    name: str
    #: Unix time of its registration.
    registered: float | None = None
    task: str | None = None
    motion: str | None = None
    confidence: float | None = None
    #: Sorted and without repeats; None until the robot's worker said hello.
    sensors: tuple[str, ...] | None = None
    decision: Decision | None = None
    decision_seq: int = 0
    acked: ActiveState | None = None
    session: WorkerSession | None = None
    motion_source: MotionSource | None = None
    motion_note: str | None = None
    command: CommandInfo | None = None
    #: The command announced to the service, kept to forward to a worker that attaches while
    #: its duration lasts (None: none, or cancelled).
    commanded: Commanded | None = None
    #: The motion context the worker's monitor last reported (what a cancel returns to).
    monitor_motion: str | None = None
    monitor_confidence: float | None = None
    last_slip: Mapping[str, Any] | None = None
    #: Sensor -> reason, as the worker last reported (sorted by sensor); empty: all healthy.
    sensor_health: dict[str, str] = field(default_factory=dict)
    #: Which replica holds the robot's worker, as the shared store says (None: none).
    worker_replica: str | None = None

    def view(self, strategy: str, kb_revision: int | None = None) -> RobotState:
        """This robot as it is now, decided with ``strategy``."""
        return RobotState(
            name=self.name,
            task=self.task,
            motion=self.motion,
            confidence=self.confidence,
            sensors=self.sensors,
            decision=self.decision,
            decision_seq=self.decision_seq,
            acknowledged=self.acked,
            worker_connected=self.session is not None or self.worker_replica is not None,
            strategy=strategy,
            kb_revision=kb_revision,
            registered=self.registered,
            motion_source=self.motion_source,
            motion_note=self.motion_note,
            command=self.command,
            last_slip=self.last_slip,
            sensor_health=dict(self.sensor_health),
            worker_replica=self.worker_replica,
        )


class Robots:
    """Every robot record, by name; iterating gives them in the order they were added.

    The names are also kept sorted, so a page of the list costs a binary search and the page,
    not a sort of the whole fleet.
    """

    def __init__(self) -> None:
        self._by_name: dict[str, RobotRecord] = {}
        self._sorted: list[str] = []

    def __iter__(self) -> Iterator[RobotRecord]:
        return iter(self._by_name.values())

    def __len__(self) -> int:
        return len(self._by_name)

    def names(self) -> list[str]:
        return list(self._sorted)

    def page(self, after: str | None, limit: int) -> tuple[list[RobotRecord], bool]:
        """Up to ``limit`` robots whose names sort after ``after`` (from the first when None),
        in name order, and whether more follow."""
        start = 0 if after is None else bisect.bisect_right(self._sorted, after)
        names = self._sorted[start : start + limit]
        return [self._by_name[n] for n in names], start + limit < len(self._sorted)

    def find(self, name: str) -> RobotRecord | None:
        return self._by_name.get(name)

    def get(self, name: str) -> RobotRecord:
        """The record of ``name``; raises :class:`UnknownRobotError` for a robot not registered."""
        record = self._by_name.get(name)
        if record is None:
            raise UnknownRobotError(name)
        return record

    def add(self, record: RobotRecord) -> RobotRecord:
        """Keep ``record`` unless a robot of its name is known; returns the one kept."""
        kept = self._by_name.setdefault(record.name, record)
        if kept is record:
            bisect.insort(self._sorted, record.name)
        return kept

    def remove(self, name: str) -> RobotRecord:
        """Forget ``name``; raises :class:`UnknownRobotError` for a robot not registered."""
        record = self._by_name.pop(name, None)
        if record is None:
            raise UnknownRobotError(name)
        del self._sorted[bisect.bisect_left(self._sorted, name)]
        return record

    def of_session(self, session: WorkerSession) -> RobotRecord:
        """The robot ``session`` speaks for; raises :class:`ProtocolViolation` once replaced."""
        record = self._by_name.get(session.robot)
        if record is None or record.session is not session:
            raise ProtocolViolation("this worker connection was replaced by a newer one")
        return record

    def tasks(self) -> dict[str, str]:
        """Every robot's task context (robots without one left out), by name."""
        return {n: r.task for n, r in sorted(self._by_name.items()) if r.task is not None}

    def connected_workers(self) -> int:
        """Workers connected to this process (not those another replica holds)."""
        return sum(1 for r in self._by_name.values() if r.session is not None)
