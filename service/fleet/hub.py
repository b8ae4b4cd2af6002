"""The push hub: per-robot contexts, current decisions, and the fan-out to workers and watchers.

The hub is domain code (no web framework). It holds, for every robot it has heard of, the task
context the planner set, the motion context and sensors its worker reported, the current
:class:`~slipkb.ontology.model.Decision`, the robot's decision counter (``decision_seq``) and
what the worker acknowledged as active (:mod:`.robots`). Every change goes through one method
(``set_task``, ``on_motion``, ``on_sensors``, ``on_ack``, ``set_strategy``, ``swap_snapshot``);
when a robot's decision changes the hub builds a
:class:`~slipkb.ontology.protocol.DecisionMessage` (:mod:`.messages`) and puts it in the
outbox of that robot's worker session, and publishes an :class:`~.fanout.Event` to the robot's
subscribers (:mod:`.fanout`). All of it runs on one asyncio event loop, so no locks are
needed; nothing here awaits, so a change is applied completely or (on an error) not at all:
each method decides first, through the snapshot (which also checks the names), and changes
the robot only after that.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable, Iterable, Mapping

from slipkb.ontology.errors import ProtocolViolation, UnknownNameError
from slipkb.ontology.model import Decider, Decision
from slipkb.ontology.protocol import (
    Ack,
    ControllerAction,
    Hello,
    MotionChange,
    SensorsChange,
    SlipMessage,
)
from slipkb.service.fleet.fanout import (
    CLOSE_GOING_AWAY,
    CLOSE_REPLACED,
    EventFeed,
    HubStats,
    Subscription,
    WorkerSession,
)
from slipkb.service.fleet.push import Pusher
from slipkb.service.fleet.robots import RobotRecord, Robots, RobotState

log = logging.getLogger(__name__)


class Hub:
    """Per-robot state and the push of decisions to workers and events to subscribers.

    Args:
        snapshot: the compiled knowledge base that answers decisions.
        strategy: the selection strategy (``None`` = the snapshot's default).
        event_queue_size: capacity of each subscriber's queue.
        on_tasks: called with every robot's task whenever one changes (persistence).
    """

    def __init__(
        self,
        snapshot: Decider,
        *,
        strategy: str | None = None,
        event_queue_size: int = 256,
        on_tasks: Callable[[Mapping[str, str]], None] | None = None,
    ) -> None:
        self.stats = HubStats()
        self._events = EventFeed(self.stats, event_queue_size)
        self._push = Pusher(snapshot, strategy, self.stats, self._events)
        self._robots = Robots()
        self._session_ids = itertools.count(1)
        self._closed = False
        #: Called with every robot's task after a task changed (to keep them on disk).
        self.on_tasks = on_tasks

    # --- reading -------------------------------------------------------------------------------

    @property
    def snapshot(self) -> Decider:
        return self._push.snapshot

    @property
    def strategy(self) -> str:
        return self._push.strategy

    @property
    def closed(self) -> bool:
        return self._closed

    def robot_names(self) -> list[str]:
        return self._robots.names()

    def robot(self, name: str) -> RobotState:
        """The state of one robot; raises :class:`UnknownNameError` for a robot never seen."""
        return self._robots.get(name).view(self.strategy, self.snapshot.kb_revision)

    def robots(self) -> list[RobotState]:
        revision = self.snapshot.kb_revision
        return [self._robots.get(n).view(self.strategy, revision) for n in self._robots.names()]

    def subscribers(self, robot: str | None = None) -> int:
        """How many event subscriptions follow ``robot`` (all robots when None)."""
        return self._events.count(robot)

    def connected_workers(self) -> int:
        return self._robots.connected_workers()

    def tasks(self) -> dict[str, str]:
        """Every robot's task context (robots without one left out)."""
        return self._robots.tasks()

    def questions(self) -> list[tuple[str, str, tuple[str, ...] | None]]:
        """The (motion, task, sensors) each robot with both contexts is in now: what a new
        knowledge base or strategy must answer before it goes live (``Decider.prepare``)."""
        return [
            (r.motion, r.task, r.sensors)
            for r in self._robots
            if r.motion is not None and r.task is not None
        ]

    # --- the planner's side --------------------------------------------------------------------

    def set_task(self, robot: str, task: str) -> RobotState:
        """Set a robot's task context (creates the robot); pushes if the decision changes."""
        state = self._robots.find(robot) or RobotRecord(robot)
        decision = self._push.decide(state.motion, task, state.sensors)
        self._robots.add(state)
        changed = state.task != task
        state.task = task
        if changed:
            self._events.publish(robot, "task", {"task": task})
        self._push.apply(state, decision, origin=None)
        if changed and self.on_tasks is not None:
            try:
                self.on_tasks(self.tasks())
            except OSError:
                # The robot runs with its new task regardless; only a restart would forget it.
                log.exception("could not save the robots' tasks")
        return state.view(self.strategy, self.snapshot.kb_revision)

    def restore_tasks(self, tasks: Mapping[str, str]) -> list[str]:
        """Recreate robots with the tasks a previous run saved; returns the robots skipped.

        A robot whose task the knowledge base no longer has is skipped (its planner sets a
        new one), so a changed knowledge base never stops the service from starting.
        """
        skipped = []
        for robot, task in sorted(tasks.items()):
            try:
                self.snapshot.check_names(task=task)
            except UnknownNameError:
                skipped.append(robot)
                continue
            self._robots.add(RobotRecord(robot)).task = task
        return skipped

    def set_strategy(self, strategy: str) -> list[str]:
        """Swap the selection strategy for every robot; returns the robots whose decision changed.

        Raises :class:`UnknownNameError` (nothing changed) when the strategy does not exist.
        """
        return self._push.switch(self._robots, self.snapshot, strategy)

    def swap_snapshot(self, snapshot: Decider) -> list[str]:
        """Replace the knowledge base as a whole; returns the robots whose decision changed.

        Every robot's decision is recomputed against the new snapshot first; if any fails (a
        context the robot is in no longer exists, the strategy is gone), nothing changes.
        """
        return self._push.switch(self._robots, snapshot, self.strategy)

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision:
        """A what-if decision with the hub's current strategy unless ``strategy`` is given."""
        return self.snapshot.decide(motion, task, sensors, strategy or self.strategy)

    # --- the worker's side ---------------------------------------------------------------------

    def attach_worker(
        self, robot: str, hello: Hello, *, origin: float | None = None
    ) -> WorkerSession:
        """A worker said hello: it replaces any previous worker and gets the full decision.

        The robot is created if it is new. The worker's ``active`` state becomes what it has
        acknowledged, and the robot's ``decision_seq`` jumps past the worker's (the service may
        have restarted), so the numbers only ever grow for the worker.
        Raises :class:`UnknownNameError` for an unknown motion context or sensor.
        """
        if self._closed:
            raise ProtocolViolation("the service is shutting down")
        state = self._robots.find(robot) or RobotRecord(robot)
        # The sensors as the worker listed them, so an unknown one is located in its list.
        decision = self._push.decide(hello.motion, state.task, hello.sensors)
        self._robots.add(state)
        old = state.session
        if old is not None:
            old.close(CLOSE_REPLACED, f"replaced by a newer worker connection for robot {robot!r}")
        session = WorkerSession(robot, next(self._session_ids))
        state.session = session
        state.motion, state.confidence = hello.motion, hello.confidence
        state.sensors = tuple(sorted(set(hello.sensors)))
        state.acked = hello.active
        if hello.active is not None:
            state.decision_seq = max(state.decision_seq, hello.active.decision_seq)
        self._events.publish(
            robot, "worker", {"connected": True, "replaced": old is not None, "session": session.id}
        )
        # Level-triggered: a fresh connection always gets the full current decision.
        self._push.apply(state, decision, origin=origin, force=True)
        return session

    def detach_worker(self, session: WorkerSession) -> None:
        """A worker connection ended (the robot and its state stay)."""
        session.closed = True
        state = self._robots.find(session.robot)
        if state is not None and state.session is session:
            state.session = None
            self._events.publish(state.name, "worker", {"connected": False, "session": session.id})

    def on_motion(
        self, session: WorkerSession, change: MotionChange, *, origin: float | None = None
    ) -> bool:
        """The worker's motion context changed; returns whether a decision was pushed."""
        state = self._robots.of_session(session)
        if change.motion == state.motion:  # known already, so a known name
            state.confidence = change.confidence
            return False
        decision = self._push.decide(change.motion, state.task, state.sensors)
        state.motion, state.confidence = change.motion, change.confidence
        return self._push.apply(state, decision, origin=origin)

    def on_sensors(
        self, session: WorkerSession, change: SensorsChange, *, origin: float | None = None
    ) -> bool:
        """The worker's available sensors changed; returns whether a decision was pushed."""
        state = self._robots.of_session(session)
        sensors = tuple(sorted(set(change.sensors)))
        if sensors == state.sensors:  # known already, so known names
            return False
        decision = self._push.decide(state.motion, state.task, change.sensors)
        state.sensors = sensors
        return self._push.apply(state, decision, origin=origin)

    def on_ack(self, session: WorkerSession, ack: Ack) -> None:
        """The worker applied a decision. Raises :class:`ProtocolViolation` for a bad number."""
        state = self._robots.of_session(session)
        state.acked = session.acknowledge(ack, state.acked)

    def on_slip(self, session: WorkerSession, event: SlipMessage) -> None:
        self._events.publish(self._robots.of_session(session).name, "slip", event.model_dump())

    def on_action(self, session: WorkerSession, action: ControllerAction) -> None:
        self._events.publish(self._robots.of_session(session).name, "action", action.model_dump())

    # --- subscribers ---------------------------------------------------------------------------

    def subscribe(self, robot: str) -> Subscription:
        """Follow a robot's events; raises :class:`UnknownNameError` for an unknown robot."""
        self._robots.get(robot)
        return self._events.subscribe(robot, closed=self._closed)

    def close(self) -> None:
        """Shut down: end every subscription and tell every worker connection to close."""
        self._closed = True
        self._events.close()
        for state in self._robots:
            if state.session is not None:
                state.session.close(CLOSE_GOING_AWAY, "the service is shutting down")
