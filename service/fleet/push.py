"""Deciding for robots and pushing what changed, under the hub's one snapshot and strategy.

Every robot is decided by the same snapshot and strategy. :meth:`Pusher.decide` asks the
snapshot, which also checks the names; :meth:`Pusher.apply` makes a decision a robot's current
one and pushes it only when what the worker acts on changed (:meth:`.DecisionMessages.key`).
A new snapshot or strategy is taken as a whole (:meth:`Pusher.switch`): every robot is decided
again first, and only when all of them succeed does anything change.
"""

from __future__ import annotations

from collections.abc import Iterable

from slipkb.ontology.events import DecisionEvent
from slipkb.ontology.model import Decider, Decision
from slipkb.service.fleet.fanout import EventFeed, HubStats
from slipkb.service.fleet.messages import DecisionMessages
from slipkb.service.fleet.motion import noted
from slipkb.service.fleet.robots import RobotRecord

#: Noted decisions kept for reuse (then the dict starts again).
NOTED_KEPT = 4096


class Pusher:
    """The snapshot and strategy in force, and the push of each robot's changed decision.

    Args:
        snapshot: the compiled knowledge base that answers decisions.
        strategy: the selection strategy (``None`` = the snapshot's default).
        stats: counts decisions and pushes.
        events: where ``decision`` events are published.

    Raises:
        UnknownNameError: ``strategy`` does not exist.
    """

    def __init__(
        self, snapshot: Decider, strategy: str | None, stats: HubStats, events: EventFeed
    ) -> None:
        self._strategy = strategy or snapshot.default_strategy
        _check_strategy(snapshot, self._strategy)
        self._snapshot = snapshot
        self._messages = DecisionMessages(snapshot.kb, snapshot.kb_revision)
        #: (id of a decision, note) -> (that decision, its noted copy): every push of a robot
        #: in the same context and note shares one copy instead of making its own.
        self._noted: dict[tuple[int, str | None], tuple[Decision, Decision | None]] = {}
        self._stats = stats
        self._events = events

    @property
    def snapshot(self) -> Decider:
        return self._snapshot

    @property
    def strategy(self) -> str:
        return self._strategy

    def decide(
        self, motion: str | None, task: str | None, sensors: Iterable[str] | None
    ) -> Decision | None:
        """The decision once both contexts are known; the names given are checked either way.

        Raises:
            UnknownNamesError: every unknown name, located (``motion``, ``task``, ``sensors.N``).
        """
        return _decide(self._snapshot, motion, task, sensors, self._strategy)

    def apply(
        self,
        robot: RobotRecord,
        decision: Decision | None,
        *,
        origin: float | None,
        force: bool = False,
    ) -> bool:
        """Make ``decision`` the robot's current one; push it if it changed (or ``force``).

        The decision's summary (and so the push's ``reason``) gets the robot's motion note
        in front (:func:`~.motion.noted`): set ``robot.motion_note`` before."""
        decision = self._noted_copy(decision, robot.motion_note)
        messages = self._messages
        if not force and messages.key(decision) == messages.key(robot.decision):
            robot.decision = decision
            return False
        robot.decision = decision
        if decision is None:
            return False
        self._stats.decisions += 1
        robot.decision_seq += 1
        encoded = messages.encoded(robot, decision)
        if robot.session is not None and robot.session.send(encoded, origin):
            self._stats.pushes += 1
        if self._events.listened(robot.name):  # built only when someone listens: the hot path
            event = {**encoded.message.model_dump(), "decision": decision.to_json()}
            data = DecisionEvent.model_validate(event).payload()
            self._events.publish(robot.name, "decision", data)
        return True

    def _noted_copy(self, decision: Decision | None, note: str | None) -> Decision | None:
        if decision is None or not note:
            return decision
        key = (id(decision), note)
        cached = self._noted.get(key)
        # The decision is kept in the entry, so its id cannot be reused while it is cached.
        if cached is not None and cached[0] is decision:
            return cached[1]
        if len(self._noted) >= NOTED_KEPT:
            self._noted.clear()
        copy = noted(decision, note)
        self._noted[key] = (decision, copy)
        return copy

    def renote(self, robot: RobotRecord) -> Decision | None:
        """The robot's decision again, with its current motion note (what it runs is the
        same, so nothing is pushed: only the explanation changes)."""
        return noted(self.decide(robot.motion, robot.task, robot.sensors), robot.motion_note)

    def switch(self, robots: Iterable[RobotRecord], snapshot: Decider, strategy: str) -> list[str]:
        """Take ``snapshot`` and ``strategy`` for every robot; returns the robots pushed to.

        Raises:
            UnknownNameError: the strategy does not exist, or a robot's name is not in
                ``snapshot`` (then nothing changed).
        """
        _check_strategy(snapshot, strategy)
        messages = DecisionMessages(snapshot.kb, snapshot.kb_revision)
        robots = list(robots)
        new = [_decide(snapshot, r.motion, r.task, r.sensors, strategy) for r in robots]
        # Every decision is known: now switch as a whole.
        old = self._messages
        self._snapshot, self._strategy, self._messages = snapshot, strategy, messages
        changed = []
        for robot, decision in zip(robots, new, strict=True):
            if messages.key(decision) != old.key(robot.decision):
                self.apply(robot, decision, origin=None, force=True)
                changed.append(robot.name)
            else:
                # Same thing to run: record the new strategy and explanation, push nothing.
                robot.decision = noted(decision, robot.motion_note)
        return sorted(changed)


def _decide(
    snapshot: Decider,
    motion: str | None,
    task: str | None,
    sensors: Iterable[str] | None,
    strategy: str,
) -> Decision | None:
    if motion is None or task is None:
        snapshot.check_names(motion, task, sensors)
        return None  # nothing to decide before both contexts are known
    return snapshot.decide(motion, task, sensors, strategy)


def _check_strategy(snapshot: Decider, strategy: str) -> None:
    kb = snapshot.kb
    if not kb.motion_contexts or not kb.task_contexts:
        return
    # The snapshot knows the strategy specs ("fixed:force_slip_detector"); let it judge.
    snapshot.decide(kb.motion_contexts[0].name, kb.task_contexts[0].name, None, strategy)
