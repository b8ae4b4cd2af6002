"""The push hub: per-robot contexts, current decisions, and the fan-out to workers and watchers.

The hub is domain code (no web framework). It holds, for every robot it has heard of, the task
context the planner set, the motion context and sensors its worker reported, the current
:class:`~slipkb.ontology.model.Decision`, the robot's decision counter (``decision_seq``) and
what the worker acknowledged as active. Every change goes through one method (``set_task``,
``on_motion``, ``on_sensors``, ``on_ack``, ``set_strategy``, ``swap_snapshot``); when a robot's
decision changes the hub builds a :class:`~slipkb.ontology.protocol.DecisionMessage` and puts it
in the outbox of that robot's worker session, and publishes an :class:`Event` to the robot's
subscribers. All of it runs on one asyncio event loop, so no locks are needed; nothing here
awaits, so a change is applied completely or (on an error) not at all.

Queues are bounded: a slow event subscriber loses its oldest events (counted in
``Subscription.dropped``) and never blocks the hub; a worker whose outbox overflows is told to
close, and converges on reconnect because the channel is level-triggered.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from slipkb.ontology.errors import ProtocolViolation, UnknownNameError
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.ontology.protocol import (
    Ack,
    ActiveState,
    ControllerAction,
    DecisionMessage,
    Hello,
    MotionChange,
    Selected,
    SensorsChange,
    SlipMessage,
)

log = logging.getLogger(__name__)

#: How many sent-but-unacknowledged decisions a session remembers (older acks are refused).
MAX_PENDING = 4096
#: Outbox size of one worker session; overflowing means the worker stopped reading.
OUTBOX_SIZE = 1024


class Snapshot(Protocol):
    """What the hub needs of a compiled knowledge base (``service.engine.snapshot.Snapshot``)."""

    @property
    def kb(self) -> KnowledgeBase: ...
    @property
    def kb_hash(self) -> str: ...
    @property
    def strategies(self) -> Iterable[str]: ...
    @property
    def default_strategy(self) -> str: ...

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision: ...



# --- values handed out -------------------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """One thing that happened to a robot, for planners and dashboards.

    ``type`` is ``decision``, ``slip``, ``action``, ``task`` or ``worker``; ``data`` is JSON-ready.
    ``seq`` grows across the whole hub, so a subscriber can tell the order of events.
    """

    seq: int
    robot: str
    type: str
    data: Mapping[str, Any]
    t: float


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

    def to_json(self) -> dict[str, object]:
        return {
            "robot": self.name,
            "task": self.task,
            "motion": self.motion,
            "confidence": self.confidence,
            "sensors": list(self.sensors) if self.sensors is not None else None,
            "strategy": self.strategy,
            "decision_seq": self.decision_seq,
            "decision": self.decision.to_json() if self.decision else None,
            "acknowledged": self.acknowledged.model_dump() if self.acknowledged else None,
            "worker_connected": self.worker_connected,
        }


@dataclass(frozen=True)
class Outgoing:
    """One item of a worker's outbox: a decision (encoded once) or an order to close."""

    kind: Literal["decision", "close"]
    message: DecisionMessage | None = None
    text: str = ""
    #: ``time.perf_counter()`` when the worker message that caused it arrived (push latency).
    origin: float | None = None
    close_code: int = 1000
    close_reason: str = ""


#: Close code a replaced worker connection gets (application range of RFC 6455).
CLOSE_REPLACED = 4000
#: Close code when the service shuts down.
CLOSE_GOING_AWAY = 1001


class WorkerSession:
    """The hub's side of one worker connection: an outbox the connection's sender drains."""

    def __init__(self, robot: str, session_id: int) -> None:
        self.robot = robot
        self.id = session_id
        self.outbox: asyncio.Queue[Outgoing] = asyncio.Queue(OUTBOX_SIZE + 1)
        self.closed = False
        #: decision_seq -> (detector, controller) of every decision sent and not acknowledged yet.
        self.pending: dict[int, tuple[str | None, str | None]] = {}

    def put(self, item: Outgoing) -> None:
        if self.closed:
            return
        if item.kind == "close":
            self.closed = True
        elif self.outbox.qsize() >= OUTBOX_SIZE:
            # The worker stopped reading. Close it; it resynchronises on reconnect.
            item = Outgoing("close", close_code=1008, close_reason="worker is not reading")
            self.closed = True
        self.outbox.put_nowait(item)


class Subscription:
    """A bounded queue of one robot's events; the oldest event goes when it is full."""

    def __init__(self, hub: Hub, robot: str, maxsize: int) -> None:
        self._hub = hub
        self.robot = robot
        self.queue: asyncio.Queue[Event | None] = asyncio.Queue(maxsize=max(1, maxsize))
        #: Events this subscriber lost because it did not keep up.
        self.dropped = 0
        self.closed = False

    def offer(self, event: Event | None) -> None:
        """Add an event without ever blocking (drops the oldest when full)."""
        if self.closed:
            return
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
            self._hub.stats.events_dropped += 1
        self.queue.put_nowait(event)

    async def get(self, timeout: float | None = None) -> Event | None:
        """The next event; ``None`` when ``timeout`` passed. Raises ``EOFError`` once closed."""
        if self.closed and self.queue.empty():
            raise EOFError("subscription closed")
        try:
            event = await asyncio.wait_for(self.queue.get(), timeout)
        except TimeoutError:
            return None
        if event is None:
            self.closed = True
            raise EOFError("subscription closed")
        return event

    def close(self) -> None:
        """Stop the subscription (idempotent); a waiting ``get`` raises ``EOFError``."""
        self._hub._unsubscribe(self)
        if not self.closed:
            if self.queue.full():
                self.queue.get_nowait()
            self.queue.put_nowait(None)
            self.closed = True


@dataclass
class HubStats:
    """Plain counters (exported by the HTTP layer as Prometheus metrics)."""

    decisions: int = 0  # decisions computed for robots
    pushes: int = 0  # decision messages put in a worker's outbox
    events: int = 0
    events_dropped: int = 0


# --- the hub -----------------------------------------------------------------------------------


@dataclass
class _Robot:
    name: str
    task: str | None = None
    motion: str | None = None
    confidence: float | None = None
    sensors: tuple[str, ...] | None = None
    decision: Decision | None = None
    decision_seq: int = 0
    acked: ActiveState | None = None
    session: WorkerSession | None = None
    subscribers: list[Subscription] = field(default_factory=list)


def _selection_key(decision: Decision | None, params: _ParamKeys) -> tuple[Any, ...] | None:
    """What a worker acts on: contexts, sensors, detector and controller with their parameters."""
    if decision is None:
        return None
    return (
        decision.motion,
        decision.task,
        decision.sensors,
        decision.detector,
        decision.controller,
        params.detector(decision.detector),
        params.controller(decision.controller),
    )


class _ParamKeys:
    """Comparable forms of each detector's and controller's parameters, made once per KB."""

    def __init__(self, kb: KnowledgeBase) -> None:
        self._detectors = {d.name: repr(sorted(d.parameters.items())) for d in kb.detectors}
        self._controllers = {c.name: repr(sorted(c.parameters.items())) for c in kb.controllers}
        self.selected = {
            **{("detector", d.name): _selected(kb, "detector", d.name) for d in kb.detectors},
            **{("controller", c.name): _selected(kb, "controller", c.name) for c in kb.controllers},
        }

    def detector(self, name: str | None) -> str | None:
        return None if name is None else self._detectors.get(name, "")

    def controller(self, name: str | None) -> str | None:
        return None if name is None else self._controllers.get(name, "")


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
        snapshot: Snapshot,
        *,
        strategy: str | None = None,
        event_queue_size: int = 256,
        on_tasks: Callable[[Mapping[str, str]], None] | None = None,
    ) -> None:
        self._snapshot = snapshot
        self._names = _Names(snapshot.kb)
        self._params = _ParamKeys(snapshot.kb)
        self._strategy = strategy or snapshot.default_strategy
        self._check_strategy(snapshot, self._strategy)
        self._robots: dict[str, _Robot] = {}
        self._event_queue_size = event_queue_size
        self._seq = itertools.count(1)
        self._session_ids = itertools.count(1)
        self.stats = HubStats()
        self._closed = False
        #: Called with every robot's task after a task changed (to keep them on disk).
        self.on_tasks = on_tasks

    # --- reading -------------------------------------------------------------------------------

    @property
    def snapshot(self) -> Snapshot:
        return self._snapshot

    @property
    def strategy(self) -> str:
        return self._strategy

    @property
    def closed(self) -> bool:
        return self._closed

    def robot_names(self) -> list[str]:
        return sorted(self._robots)

    def robot(self, name: str) -> RobotState:
        """The state of one robot; raises :class:`UnknownNameError` for a robot never seen."""
        return self._state(self._get(name))

    def robots(self) -> list[RobotState]:
        return [self._state(self._robots[n]) for n in sorted(self._robots)]

    def subscribers(self, robot: str | None = None) -> int:
        """How many event subscriptions follow ``robot`` (all robots when None)."""
        if robot is None:
            return sum(len(r.subscribers) for r in self._robots.values())
        state = self._robots.get(robot)
        return len(state.subscribers) if state is not None else 0

    def connected_workers(self) -> int:
        return sum(1 for r in self._robots.values() if r.session is not None)

    # --- the planner's side --------------------------------------------------------------------

    def set_task(self, robot: str, task: str) -> RobotState:
        """Set a robot's task context (creates the robot); pushes if the decision changes."""
        self._names.check("task context", task)
        state = self._robots.get(robot) or _Robot(robot)
        decision = self._decide(self._snapshot, state.motion, task, state.sensors, self._strategy)
        self._robots.setdefault(robot, state)
        changed = state.task != task
        state.task = task
        if changed:
            self._publish(state, "task", {"task": task})
        self._apply(state, decision, origin=None)
        if changed and self.on_tasks is not None:
            try:
                self.on_tasks(self.tasks())
            except OSError:
                # The robot runs with its new task regardless; only a restart would forget it.
                log.exception("could not save the robots' tasks")
        return self._state(state)

    def tasks(self) -> dict[str, str]:
        """Every robot's task context (robots without one left out)."""
        return {name: r.task for name, r in sorted(self._robots.items()) if r.task is not None}

    def restore_tasks(self, tasks: Mapping[str, str]) -> list[str]:
        """Recreate robots with the tasks a previous run saved; returns the robots skipped.

        A robot whose task the knowledge base no longer has is skipped (its planner sets a
        new one), so a changed knowledge base never stops the service from starting.
        """
        skipped = []
        for robot, task in sorted(tasks.items()):
            try:
                self._names.check("task context", task)
            except UnknownNameError:
                skipped.append(robot)
                continue
            self._robots.setdefault(robot, _Robot(robot)).task = task
        return skipped

    def set_strategy(self, strategy: str) -> list[str]:
        """Swap the selection strategy for every robot; returns the robots whose decision changed.

        Raises :class:`UnknownNameError` (nothing changed) when the strategy does not exist.
        """
        return self._recompute(self._snapshot, strategy)

    def swap_snapshot(self, snapshot: Snapshot) -> list[str]:
        """Replace the knowledge base as a whole; returns the robots whose decision changed.

        Every robot's decision is recomputed against the new snapshot first; if any fails (a
        context the robot is in no longer exists, the strategy is gone), nothing changes.
        """
        return self._recompute(snapshot, self._strategy)

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision:
        """A what-if decision with the hub's current strategy unless ``strategy`` is given."""
        return self._snapshot.decide(motion, task, sensors, strategy or self._strategy)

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
        motion = hello.motion
        if motion is not None:
            self._names.check("motion context", motion)
        sensors = self._names.sensors(hello.sensors)
        state = self._robots.get(robot) or _Robot(robot)
        decision = self._decide(self._snapshot, motion, state.task, sensors, self._strategy)
        self._robots.setdefault(robot, state)
        old = state.session
        if old is not None:
            old.put(
                Outgoing(
                    "close",
                    close_code=CLOSE_REPLACED,
                    close_reason=f"replaced by a newer worker connection for robot {robot!r}",
                )
            )
        session = WorkerSession(robot, next(self._session_ids))
        state.session = session
        state.motion, state.confidence, state.sensors = motion, hello.confidence, sensors
        state.acked = hello.active
        if hello.active is not None:
            state.decision_seq = max(state.decision_seq, hello.active.decision_seq)
        self._publish(
            state, "worker", {"connected": True, "replaced": old is not None, "session": session.id}
        )
        # Level-triggered: a fresh connection always gets the full current decision.
        self._apply(state, decision, origin=origin, force=True)
        return session

    def detach_worker(self, session: WorkerSession) -> None:
        """A worker connection ended (the robot and its state stay)."""
        session.closed = True
        state = self._robots.get(session.robot)
        if state is not None and state.session is session:
            state.session = None
            self._publish(state, "worker", {"connected": False, "session": session.id})

    def on_motion(
        self, session: WorkerSession, change: MotionChange, *, origin: float | None = None
    ) -> bool:
        """The worker's motion context changed; returns whether a decision was pushed."""
        state = self._session_state(session)
        self._names.check("motion context", change.motion)
        if change.motion == state.motion:
            state.confidence = change.confidence
            return False
        decision = self._decide(
            self._snapshot, change.motion, state.task, state.sensors, self._strategy
        )
        state.motion, state.confidence = change.motion, change.confidence
        return self._apply(state, decision, origin=origin)

    def on_sensors(
        self, session: WorkerSession, change: SensorsChange, *, origin: float | None = None
    ) -> bool:
        """The worker's available sensors changed; returns whether a decision was pushed."""
        state = self._session_state(session)
        sensors = self._names.sensors(change.sensors)
        if sensors == state.sensors:
            return False
        decision = self._decide(self._snapshot, state.motion, state.task, sensors, self._strategy)
        state.sensors = sensors
        return self._apply(state, decision, origin=origin)

    def on_ack(self, session: WorkerSession, ack: Ack) -> None:
        """The worker applied a decision. Raises :class:`ProtocolViolation` for a bad number."""
        state = self._session_state(session)
        acked = state.acked.decision_seq if state.acked is not None else None
        if ack.decision_seq not in session.pending:
            if acked is not None and ack.decision_seq == acked:
                state.acked = ActiveState(
                    decision_seq=ack.decision_seq, detector=ack.detector, controller=ack.controller
                )
                return
            if acked is not None and ack.decision_seq < acked:
                raise ProtocolViolation(
                    f"ack of decision {ack.decision_seq} is out of order: decision {acked} "
                    "was already acknowledged"
                )
            sent = sorted(session.pending)
            raise ProtocolViolation(
                f"ack of decision {ack.decision_seq}, which was never sent on this connection "
                f"(unacknowledged: {sent[-5:] or 'none'})"
            )
        for seq in [s for s in session.pending if s <= ack.decision_seq]:
            del session.pending[seq]
        state.acked = ActiveState(
            decision_seq=ack.decision_seq, detector=ack.detector, controller=ack.controller
        )

    def on_slip(self, session: WorkerSession, event: SlipMessage) -> None:
        self._publish(self._session_state(session), "slip", event.model_dump())

    def on_action(self, session: WorkerSession, action: ControllerAction) -> None:
        self._publish(self._session_state(session), "action", action.model_dump())

    # --- subscribers ---------------------------------------------------------------------------

    def subscribe(self, robot: str) -> Subscription:
        """Follow a robot's events; raises :class:`UnknownNameError` for an unknown robot."""
        state = self._get(robot)
        sub = Subscription(self, robot, self._event_queue_size)
        if self._closed:
            sub.close()
        state.subscribers.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        state = self._robots.get(sub.robot)
        if state is not None and sub in state.subscribers:
            state.subscribers.remove(sub)

    def close(self) -> None:
        """Shut down: end every subscription and tell every worker connection to close."""
        self._closed = True
        for state in self._robots.values():
            for sub in list(state.subscribers):
                sub.close()
            if state.session is not None:
                state.session.put(
                    Outgoing(
                        "close",
                        close_code=CLOSE_GOING_AWAY,
                        close_reason="the service is shutting down",
                    )
                )

    # --- internals -----------------------------------------------------------------------------

    def _get(self, robot: str) -> _Robot:
        state = self._robots.get(robot)
        if state is None:
            raise UnknownNameError("robot", robot, self._robots)
        return state

    def _session_state(self, session: WorkerSession) -> _Robot:
        state = self._robots.get(session.robot)
        if state is None or state.session is not session:
            raise ProtocolViolation("this worker connection was replaced by a newer one")
        return state

    @staticmethod
    def _check_strategy(snapshot: Snapshot, strategy: str) -> None:
        kb = snapshot.kb
        if not kb.motion_contexts or not kb.task_contexts:
            return
        # The snapshot knows the strategy specs ("fixed:force_slip_detector"); let it judge.
        snapshot.decide(kb.motion_contexts[0].name, kb.task_contexts[0].name, None, strategy)

    @staticmethod
    def _decide(
        snapshot: Snapshot,
        motion: str | None,
        task: str | None,
        sensors: tuple[str, ...] | None,
        strategy: str,
    ) -> Decision | None:
        if motion is None or task is None:
            return None  # nothing to decide before both contexts are known
        return snapshot.decide(motion, task, sensors, strategy)

    def _recompute(self, snapshot: Snapshot, strategy: str) -> list[str]:
        self._check_strategy(snapshot, strategy)
        names, params = _Names(snapshot.kb), _ParamKeys(snapshot.kb)
        new: dict[str, Decision | None] = {}
        for name, state in self._robots.items():
            if state.task is not None:
                names.check("task context", state.task)
            if state.motion is not None:
                names.check("motion context", state.motion)
            new[name] = self._decide(snapshot, state.motion, state.task, state.sensors, strategy)
        # Every decision is known: now switch as a whole.
        old_params = self._params
        self._snapshot, self._names, self._strategy = snapshot, names, strategy
        self._params = params
        changed = []
        for name, decision in new.items():
            state = self._robots[name]
            if _selection_key(decision, params) != _selection_key(state.decision, old_params):
                self._apply(state, decision, origin=None, force=True)
                changed.append(name)
            else:
                # Same thing to run: record the new strategy and explanation, push nothing.
                state.decision = decision
        return sorted(changed)

    def _apply(
        self, state: _Robot, decision: Decision | None, *, origin: float | None, force: bool = False
    ) -> bool:
        """Make ``decision`` the robot's current one; push it if it changed (or ``force``)."""
        params = self._params
        if not force and _selection_key(decision, params) == _selection_key(state.decision, params):
            state.decision = decision
            return False
        state.decision = decision
        if decision is None:
            return False
        self.stats.decisions += 1
        state.decision_seq += 1
        message = self._message(state, decision)
        session = state.session
        if session is not None and not session.closed:
            session.pending[message.decision_seq] = (decision.detector, decision.controller)
            if len(session.pending) > MAX_PENDING:
                del session.pending[min(session.pending)]
            session.put(Outgoing("decision", message, message.model_dump_json(), origin))
            self.stats.pushes += 1
        if state.subscribers:  # built only when someone listens: this is the push hot path
            self._publish(
                state, "decision", {**message.model_dump(), "decision": decision.to_json()}
            )
        return True

    def _message(self, state: _Robot, decision: Decision) -> DecisionMessage:
        wanted = [n for n in (decision.detector, decision.controller) if n]
        active = self._expected_active(state)
        return DecisionMessage(
            decision_seq=state.decision_seq,
            motion=decision.motion,
            task=decision.task,
            sensors=sorted(decision.sensors),
            detector=self._params.selected.get(("detector", decision.detector or "")),
            controller=self._params.selected.get(("controller", decision.controller or "")),
            activate=[n for n in wanted if n not in active],
            deactivate=sorted(active - set(wanted)),
            strategy=decision.strategy,
            kb_hash=decision.kb_hash,
            reason=decision.explanation.summary,
        )

    @staticmethod
    def _expected_active(state: _Robot) -> set[str]:
        """What the worker runs once it applied everything sent to it (§3.3 of the paper).

        With nothing unacknowledged that is exactly what it acknowledged, so the service never
        activates what the worker acknowledged as active.
        """
        session = state.session
        acked_seq = state.acked.decision_seq if state.acked is not None else -1
        if session is not None and session.pending:
            last = max(session.pending)
            if last > acked_seq:
                return {n for n in session.pending[last] if n}
        if state.acked is None:
            return set()
        return {n for n in (state.acked.detector, state.acked.controller) if n}

    def _publish(self, state: _Robot, kind: str, data: Mapping[str, Any]) -> None:
        self.stats.events += 1
        if not state.subscribers:
            return
        event = Event(next(self._seq), state.name, kind, data, time.time())
        for sub in state.subscribers:
            sub.offer(event)

    def _state(self, state: _Robot) -> RobotState:
        return RobotState(
            name=state.name,
            task=state.task,
            motion=state.motion,
            confidence=state.confidence,
            sensors=state.sensors,
            decision=state.decision,
            decision_seq=state.decision_seq,
            acknowledged=state.acked,
            worker_connected=state.session is not None,
            strategy=self._strategy,
        )


def _selected(kb: KnowledgeBase, kind: str, name: str | None) -> Selected | None:
    if name is None:
        return None
    item = kb.detector(name) if kind == "detector" else kb.controller(name)
    return Selected(name=name, parameters=dict(item.parameters))


class _Names:
    """The valid names of one knowledge base, for checks that say what is valid."""

    def __init__(self, kb: KnowledgeBase) -> None:
        self.valid = {
            "motion context": frozenset(m.name for m in kb.motion_contexts),
            "task context": frozenset(t.name for t in kb.task_contexts),
            "sensor": frozenset(s.name for s in kb.sensors),
        }

    def check(self, kind: str, name: str) -> None:
        if name not in self.valid[kind]:
            raise UnknownNameError(kind, name, self.valid[kind])

    def sensors(self, names: Iterable[str]) -> tuple[str, ...]:
        for name in names:
            self.check("sensor", name)
        return tuple(sorted(set(names)))
