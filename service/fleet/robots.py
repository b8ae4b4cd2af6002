"""The robots the hub knows: each one's record, its read-only view, and the register of them.

A :class:`RobotRecord` holds what the hub knows of one robot: the task context the planner
set, the motion context and sensors its worker reported, the current decision, the robot's
decision counter (``decision_seq``), what the worker acknowledged as active, and its worker
session. Only the hub changes records; everyone else gets a :class:`RobotState`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from slipkb.ontology.errors import ProtocolViolation, UnknownNameError
from slipkb.ontology.model import Decision
from slipkb.ontology.protocol import ActiveState
from slipkb.service.fleet.fanout import WorkerSession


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

    def to_json(self) -> dict[str, object]:
        return {
            "robot": self.name,
            "task": self.task,
            "motion": self.motion,
            "confidence": self.confidence,
            "sensors": list(self.sensors) if self.sensors is not None else None,
            "strategy": self.strategy,
            "kb_revision": self.kb_revision,
            "decision_seq": self.decision_seq,
            "decision": self.decision.to_json() if self.decision else None,
            "acknowledged": self.acknowledged.model_dump() if self.acknowledged else None,
            "worker_connected": self.worker_connected,
        }


@dataclass
class RobotRecord:
    """The hub's own, changing record of one robot (handed out only as a :class:`RobotState`)."""

    name: str
    task: str | None = None
    motion: str | None = None
    confidence: float | None = None
    #: Sorted and without repeats; None until the robot's worker said hello.
    sensors: tuple[str, ...] | None = None
    decision: Decision | None = None
    decision_seq: int = 0
    acked: ActiveState | None = None
    session: WorkerSession | None = None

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
            worker_connected=self.session is not None,
            strategy=strategy,
            kb_revision=kb_revision,
        )


class Robots:
    """Every robot record, by name; iterating gives them in the order they were added."""

    def __init__(self) -> None:
        self._by_name: dict[str, RobotRecord] = {}

    def __iter__(self) -> Iterator[RobotRecord]:
        return iter(self._by_name.values())

    def names(self) -> list[str]:
        return sorted(self._by_name)

    def find(self, name: str) -> RobotRecord | None:
        return self._by_name.get(name)

    def get(self, name: str) -> RobotRecord:
        """The record of ``name``; raises :class:`UnknownNameError` for a robot never seen."""
        record = self._by_name.get(name)
        if record is None:
            raise UnknownNameError("robot", name, self._by_name)
        return record

    def add(self, record: RobotRecord) -> RobotRecord:
        """Keep ``record`` unless a robot of its name is known; returns the one kept."""
        return self._by_name.setdefault(record.name, record)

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
        return sum(1 for r in self._by_name.values() if r.session is not None)
