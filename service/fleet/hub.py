"""The push hub: per-robot contexts, current decisions, and the fan-out to workers and watchers.

The hub is domain code (no web framework). It holds, for every robot it has heard of, the task
context the planner set, the motion context and sensors its worker reported, the current
:class:`~slipkb.ontology.model.Decision`, the robot's decision counter (``decision_seq``) and
what the worker acknowledged as active (:mod:`.robots`). Every change goes through one method
(``set_task``, ``command_motion``, ``cancel_motion``, ``on_motion``, ``on_sensors``, ``on_ack``,
``set_strategy``, ``swap_snapshot``);
when a robot's decision changes the hub builds a
:class:`~slipkb.ontology.protocol.DecisionMessage` (:mod:`.messages`) and puts it in the
outbox of that robot's worker session, and publishes an :class:`~.fanout.Event` to the robot's
subscribers and the fleet's (:mod:`.fanout`); :meth:`Hub.announce` publishes a fleet event
(one that belongs to no robot, such as ``revision``) to the fleet's subscribers only. A
subscription to a robot the hub has not seen yet is allowed and creates nothing: the robot
exists once it is registered (:meth:`Hub.register`, or implicitly by its first task, or by its
worker's hello where that may register it), up to ``max_robots``; :meth:`Hub.remove` forgets
it. Registrations, tasks and removals go to the robot store through the
:class:`~.journal.Journal`; who acknowledges one awaits :meth:`Hub.committed` first. All of
it runs on one asyncio event
loop, so no locks are needed; nothing here awaits, so a change is applied completely or (on
an error) not at all: each method decides first, through the snapshot (which also checks the
names), and changes the robot only after that.
"""

from __future__ import annotations

import itertools
import json
import logging
import re
import time
from collections.abc import Iterable, Mapping
from typing import Any

from slipkb.ontology.errors import (
    BadName,
    ChannelTaken,
    ProtocolViolation,
    UnknownNameError,
    UnknownNamesError,
)
from slipkb.ontology.events import (
    ActionEvent,
    MotionEvent,
    RegisteredEvent,
    RegisteredVia,
    RemovedEvent,
    SensorsEvent,
    SignalEvent,
    SlipEvent,
    TaskEvent,
    WorkerEvent,
)
from slipkb.ontology.model import Decider, Decision
from slipkb.ontology.protocol import (
    CLOSE_REMOVED,
    CLOSE_REPLACED,
    Ack,
    ActiveState,
    CommandInfo,
    ControllerAction,
    Hello,
    MotionChange,
    MotionCommandMessage,
    MotionSource,
    SensorsChange,
    SignalMessage,
    SlipMessage,
)
from slipkb.service.fleet.fanout import (
    CLOSE_GOING_AWAY,
    MAX_SUBSCRIBERS,
    ROBOT_EVENT_TYPES,
    STREAM_EVENT_TYPES,
    EventFeed,
    HubStats,
    Subscription,
    WorkerSession,
)
from slipkb.service.fleet.journal import Journal
from slipkb.service.fleet.motion import (
    CANCEL,
    Commanded,
    cancel_note,
    command_note,
    default_note,
)
from slipkb.service.fleet.push import Pusher
from slipkb.service.fleet.robot_store import (
    MemoryRobotStore,
    MotionCommanded,
    Registered,
    Removed,
    StoredCommand,
    StoredRobot,
    TaskSet,
    WorkerMoved,
)
from slipkb.service.fleet.robots import (
    FleetFullError,
    RobotRecord,
    Robots,
    RobotState,
    UnknownRobotError,
)

log = logging.getLogger(__name__)

#: What a fleet event's kind may be: it becomes the ``event:`` line of a server-sent event.
FLEET_EVENT_KIND = re.compile(r"[a-z][a-z0-9_]{0,31}")
#: Keys every event's data gets from the stream itself (which robot, when).
RESERVED_KEYS = frozenset({"robot", "t"})
#: Robots registered at once, by default.
MAX_ROBOTS = 10_000


class Hub:
    """Per-robot state and the push of decisions to workers and events to subscribers.

    Args:
        snapshot: the compiled knowledge base that answers decisions.
        strategy: the selection strategy (``None`` = the snapshot's default).
        event_queue_size: capacity of each subscriber's queue.
        max_subscribers: event subscriptions (robots' and fleet-wide) open at once.
        journal: where registrations, tasks and removals are kept (default: in memory).
        max_robots: robots registered at once; one more is refused (:class:`FleetFullError`).
        replica: this process's name among replicas sharing one store (None: no replicas);
            the store then learns which replica holds each robot's worker.
    """

    def __init__(
        self,
        snapshot: Decider,
        *,
        strategy: str | None = None,
        event_queue_size: int = 256,
        max_subscribers: int = MAX_SUBSCRIBERS,
        journal: Journal | None = None,
        max_robots: int = MAX_ROBOTS,
        replica: str | None = None,
    ) -> None:
        self.stats = HubStats()
        self._events = EventFeed(self.stats, event_queue_size, max_subscribers)
        self._push = Pusher(snapshot, strategy, self.stats, self._events)
        self._robots = Robots()
        self._session_ids = itertools.count(1)
        self._closed = False
        self._journal = journal or Journal(MemoryRobotStore(), thread=False)
        self.max_robots = max_robots
        self.replica = replica
        #: The snapshot whose detector and controller names were last collected, and those.
        self._parts: tuple[Decider, frozenset[str], frozenset[str]] | None = None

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

    def robot_count(self) -> int:
        return len(self._robots)

    def robot(self, name: str) -> RobotState:
        """The state of one robot; raises :class:`UnknownRobotError` for one not registered."""
        return self._robots.get(name).view(self.strategy, self.snapshot.kb_revision)

    def robot_page(self, after: str | None, limit: int) -> tuple[list[RobotState], str | None]:
        """Up to ``limit`` robots in name order after ``after`` (any name: a position, not a
        robot that must exist), and the ``after`` of the next page (None on the last)."""
        records, more = self._robots.page(after, limit)
        revision = self.snapshot.kb_revision
        states = [r.view(self.strategy, revision) for r in records]
        return states, (states[-1].name if more and states else None)

    def robot_or_blank(self, name: str) -> RobotState:
        """The state of one robot, or for a robot not seen yet the blank state it would start
        with (no task, no motion, ``decision_seq`` 0); the robot is not created."""
        record = self._robots.find(name) or RobotRecord(name)
        return record.view(self.strategy)

    def robots(self) -> list[RobotState]:
        revision = self.snapshot.kb_revision
        return [self._robots.get(n).view(self.strategy, revision) for n in self._robots.names()]

    def subscribers(self, robot: str | None = None) -> int:
        """How many event subscriptions follow ``robot`` (every subscription, fleet-wide ones
        included, when None)."""
        return self._events.count(robot)

    def fleet_subscribers(self) -> int:
        """How many event subscriptions follow the whole fleet."""
        return self._events.fleet_count()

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

    async def committed(self) -> None:
        """Return once every registration, task and removal made so far is in the store.

        Raises:
            OSError | sqlite3.Error | StoreUnavailable: the store could not keep them (they
                are in force in this process, but a restart would not remember them).
        """
        await self._journal.flush()

    def register(self, robot: str) -> tuple[RobotState, bool]:
        """Register ``robot`` (nothing changes if it is registered); returns its state and
        whether it is new. Raises :class:`FleetFullError` beyond ``max_robots``."""
        record = self._robots.find(robot)
        created = record is None
        if record is None:
            record = self._register(RobotRecord(robot), "register")
        return record.view(self.strategy, self.snapshot.kb_revision), created

    def _register(self, record: RobotRecord, via: RegisteredVia) -> RobotRecord:
        if len(self._robots) >= self.max_robots:
            raise FleetFullError(record.name, self.max_robots)
        record.registered = time.time()
        self._robots.add(record)
        self._events.publish(record.name, "registered", RegisteredEvent(via=via).payload())
        if via != "task":  # a first task writes the robot's row with its task
            self._journal.write(Registered(record.name, record.registered))
        return record

    def remove(self, robot: str) -> None:
        """Forget ``robot`` and its task: its worker is closed (4010), its event streams end
        after a ``removed`` event. Raises :class:`UnknownRobotError` for one not registered."""
        self._forget(robot)
        self._journal.write(Removed(robot))

    def _forget(self, robot: str) -> None:
        record = self._robots.remove(robot)
        if record.session is not None:
            record.session.close(CLOSE_REMOVED, f"robot {robot!r} was removed from the fleet")
            record.session = None
        self._events.publish(robot, "removed", RemovedEvent().payload())
        self._events.end(robot)

    def set_task(self, robot: str, task: str) -> RobotState:
        """Set a robot's task context (registers a new robot, up to ``max_robots``); pushes if
        the decision changes. Raises :class:`FleetFullError` when the fleet is full."""
        state = self._robots.find(robot)
        new = state is None
        if state is None:
            state = RobotRecord(robot)
        decision = self._push.decide(state.motion, task, state.sensors)
        if new:
            self._register(state, "task")
        changed = state.task != task
        state.task = task
        if changed:
            self._events.publish(robot, "task", TaskEvent(task=task).payload())
            assert state.registered is not None  # set by _register
            self._journal.write(TaskSet(robot, task, state.registered))
        self._push.apply(state, decision, origin=None)
        return state.view(self.strategy, self.snapshot.kb_revision)

    def command_motion(
        self, robot: str, motion: str, duration: float, source: str = "planner",
        *, origin: float | None = None,
    ) -> RobotState:
        """A motion announced for ``robot`` (``PUT /v1/robots/{robot}/motion``).

        With the knowledge base's arbitration giving commands precedence it is the robot's
        motion context at once: the decision is made with it and pushed, then the command is
        forwarded to the worker, whose arbiter fuses it with the monitor from then on (its
        later ``motion`` messages say what holds). With precedence ``monitor`` the command is
        recorded and forwarded, and the context stays the monitor's. Without a worker the
        command is kept and forwarded to one that attaches while its duration lasts.

        Raises:
            UnknownRobotError: ``robot`` is not registered.
            UnknownNamesError: ``motion`` is not a motion context (nothing changed).
        """
        state = self._robots.get(robot)
        self.snapshot.check_names(motion=motion)
        command = Commanded.now(motion, duration, source)
        self._command(state, command, origin)
        self._journal.write(MotionCommanded(robot, StoredCommand(
            motion, duration, source, command.issued_unix)))
        return state.view(self.strategy, self.snapshot.kb_revision)

    def _command(self, state: RobotRecord, command: Commanded, origin: float | None) -> None:
        motion = command.motion
        who, note = command_note(command, self.snapshot.kb.motion_arbitration)
        commanded = who == "command"
        decision = self._push.decide(motion if commanded else state.motion, state.task,
                                     state.sensors)
        state.commanded = command
        state.command = command.info()
        if commanded:
            state.motion, state.confidence, state.motion_source = motion, None, "command"
        state.motion_note = note if state.motion is not None else None
        self._publish_motion(state)
        if commanded:
            self._push.apply(state, decision, origin=origin)
        else:
            state.decision = self._push.renote(state)
        if state.session is not None:
            message = command.message(now=command.issued)  # just issued: all of it is left
            if message is not None:  # one from another replica may have run out on its way
                state.session.send_command(message)

    def cancel_motion(self, robot: str, *, origin: float | None = None) -> RobotState:
        """Cancel the command announced for ``robot`` (``DELETE /v1/robots/{robot}/motion``):
        the context goes back to what the monitor last reported, at once, and the worker is
        told. A robot without a command is left as it is.

        Raises:
            UnknownRobotError: ``robot`` is not registered.
        """
        state = self._robots.get(robot)
        if state.commanded is not None:
            self._cancel(state, origin)
            self._journal.write(MotionCommanded(robot, None))
        return state.view(self.strategy, self.snapshot.kb_revision)

    def _cancel(self, state: RobotRecord, origin: float | None) -> None:
        command = state.commanded
        assert command is not None
        state.commanded = None
        state.command = command.info("ended")
        motion = state.monitor_motion
        decision = self._push.decide(motion, state.task, state.sensors)
        state.motion, state.confidence = motion, state.monitor_confidence
        state.motion_source = "monitor" if motion is not None else None
        state.motion_note = cancel_note(command) if motion is not None else None
        self._publish_motion(state)
        self._push.apply(state, decision, origin=origin)
        if state.session is not None:
            state.session.send_command(CANCEL)

    def restore(self, robots: Iterable[StoredRobot]) -> list[str]:
        """Register the robots a previous run kept, with their tasks; returns the robots whose
        task the knowledge base no longer has (they come back without one, for their planner
        to set), so a changed knowledge base never stops the service from starting.

        Nothing is written back, and ``max_robots`` does not apply: what was registered stays.
        """
        skipped = []
        for stored in sorted(robots, key=lambda r: r.robot):
            record = RobotRecord(stored.robot, registered=stored.registered)
            if stored.task is not None:
                try:
                    self.snapshot.check_names(task=stored.task)
                    record.task = stored.task
                except UnknownNameError:
                    skipped.append(stored.robot)
            self._robots.add(record)
        return skipped

    def apply_stored(self, name: str, stored: StoredRobot | None) -> None:
        """What another replica committed of robot ``name`` (None: it was removed there),
        applied here as if it had been said here -- decisions pushed to this process's
        workers, events published -- but not written back: the store has it already.

        The stored row is the robot's whole shared state, read after the news of its change
        (level-triggered), so news that arrive late or twice apply the same end state.
        """
        record = self._robots.find(name)
        if stored is None:
            if record is not None:
                self._forget(name)
            return
        if record is None:
            record = self._robots.add(RobotRecord(name, registered=stored.registered))
            self._events.publish(name, "registered", RegisteredEvent(via="replica").payload())
        if stored.task is not None and stored.task != record.task:
            try:
                decision = self._push.decide(record.motion, stored.task, record.sensors)
            except UnknownNameError:
                log.warning("robot %s: task %r from another replica is not in this knowledge "
                            "base (yet); kept without it", name, stored.task)
            else:
                record.task = stored.task
                self._events.publish(name, "task", TaskEvent(task=stored.task).payload())
                self._push.apply(record, decision, origin=None)
        self._apply_stored_command(record, stored.command)
        self._apply_stored_worker(record, stored.worker)

    def _apply_stored_command(self, record: RobotRecord, stored: StoredCommand | None) -> None:
        held = record.commanded
        if stored is None:
            if held is not None:
                self._cancel(record, None)
            return
        if held is not None and (held.motion, held.source, held.issued_unix) == (
                stored.motion, stored.source, stored.issued):
            return
        try:
            self.snapshot.check_names(motion=stored.motion)
        except UnknownNameError:
            log.warning("robot %s: commanded motion %r from another replica is unknown here",
                        record.name, stored.motion)
            return
        # Its age by this replica's clocks: the Unix times of two machines agree to NTP's.
        age = max(0.0, time.time() - stored.issued)
        command = Commanded(stored.motion, stored.duration, stored.source,
                            time.monotonic() - age, stored.issued)
        if command.remaining() > 0:
            self._command(record, command, None)

    def _apply_stored_worker(self, record: RobotRecord, replica: str | None) -> None:
        if replica == record.worker_replica:
            return
        if record.session is not None and replica is not None and replica != self.replica:
            # The worker said hello to another replica: this connection is a stale one.
            record.session.close(
                CLOSE_REPLACED, f"replaced by a newer worker connection for robot "
                f"{record.name!r} on replica {replica}")
            self.detach_worker(record.session)
        if record.session is None:
            record.worker_replica = replica

    def forget_workers_of(self, replicas: frozenset[str]) -> None:
        """Robots whose worker another replica held, which is gone (killed, or cut off), show
        no worker until it says hello somewhere again."""
        for record in self._robots:
            if record.session is None and record.worker_replica in replicas:
                record.worker_replica = None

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
        self,
        robot: str,
        hello: Hello,
        *,
        origin: float | None = None,
        register: bool = False,
        holder: str | None = None,
    ) -> WorkerSession:
        """A worker said hello: it replaces any previous worker and gets the full decision.

        ``holder`` is the id of the worker's token: a robot whose worker is connected with
        another token is not taken over (:class:`ChannelTaken`), so only a holder of the same
        token can displace it.

        A robot not registered is registered when ``register`` (the caller may register it),
        else refused with :class:`UnknownRobotError`; beyond ``max_robots`` it is refused
        with :class:`FleetFullError`. The worker's ``active`` state becomes what it has
        acknowledged, and the robot's ``decision_seq`` jumps past the worker's (the service may
        have restarted), so the numbers only ever grow for the worker.
        Raises :class:`UnknownNameError` for an unknown motion context or sensor, or an
        ``active`` detector or controller the knowledge base does not have, and
        :class:`ChannelTaken` (nothing changed) when another token's worker holds the robot.
        """
        if self._closed:
            raise ProtocolViolation("the service is shutting down")
        state = self._robots.find(robot)
        new = state is None
        if state is None:
            if not register:
                raise UnknownRobotError(robot)
            state = RobotRecord(robot)
        if hello.active is not None:
            # What this robot ran under an earlier knowledge base is no stranger either.
            known = _names(state.acked) | _names(state.decision)
            self._check_parts(hello.active.detector, hello.active.controller, "active.", known)
        health = self._checked_health(hello.unhealthy)
        # The sensors as the worker listed them, so an unknown one is located in its list.
        self._check_command(hello.command)
        # A command announced to the service that the worker does not hold yet (it attached
        # after the announcement, or restarted) takes effect now and is forwarded below.
        forward = _unheld(state.commanded, hello.command)
        motion, command = hello.motion, hello.command
        confidence: float | None = hello.confidence
        source: MotionSource = hello.source
        note = hello.note or default_note(hello.source, hello.command)
        if forward is not None:
            assert state.commanded is not None  # forward is its message
            command = state.commanded.info()
            source, note = command_note(state.commanded, self.snapshot.kb.motion_arbitration)
            if source == "command":
                motion, confidence = state.commanded.motion, None
        decision = self._push.decide(motion, state.task, hello.sensors)
        old = state.session
        if old is not None and not old.closed and old.holder != holder:
            raise ChannelTaken(
                f"robot {robot!r} has a worker connected with another token; it keeps the channel"
            )
        if new:
            self._register(state, "worker")
        if old is not None:
            old.close(CLOSE_REPLACED, f"replaced by a newer worker connection for robot {robot!r}")
        session = WorkerSession(robot, next(self._session_ids), holder)
        state.session = session
        if self.replica is not None:
            state.worker_replica = self.replica
            self._journal.write(WorkerMoved(robot, self.replica, attached=True))
        before = _motion_key(state)
        if hello.source == "monitor":
            state.monitor_motion, state.monitor_confidence = hello.motion, hello.confidence
        if hello.command is not None or forward is None:
            state.commanded = _still_held(state.commanded, hello.command)
        state.motion, state.confidence = motion, confidence
        state.motion_source = source if motion is not None else None
        state.motion_note = note if motion is not None else None
        state.command = command
        state.sensors = tuple(sorted(set(hello.sensors)))
        health_changed = health != state.sensor_health
        state.sensor_health = health
        state.acked = hello.active
        if hello.active is not None:
            state.decision_seq = max(state.decision_seq, hello.active.decision_seq)
        self._events.publish(
            robot,
            "worker",
            WorkerEvent(connected=True, replaced=old is not None, session=session.id).payload(),
        )
        if health_changed:
            self._publish_sensors(state)
        if _motion_key(state) != before:
            self._publish_motion(state)
        # Level-triggered: a fresh connection always gets the full current decision.
        self._push.apply(state, decision, origin=origin, force=True)
        if forward is not None:
            session.send_command(forward)
        return session

    def detach_worker(self, session: WorkerSession) -> None:
        """A worker connection ended (the robot and its state stay)."""
        session.closed = True
        state = self._robots.find(session.robot)
        if state is not None and state.session is session:
            state.session = None
            if self.replica is not None and state.worker_replica == self.replica:
                state.worker_replica = None
                self._journal.write(WorkerMoved(state.name, self.replica, attached=False))
            self._events.publish(
                state.name, "worker", WorkerEvent(connected=False, session=session.id).payload()
            )

    def on_motion(
        self, session: WorkerSession, change: MotionChange, *, origin: float | None = None
    ) -> bool:
        """The worker's motion context changed; returns whether a decision was pushed."""
        state = self._robots.of_session(session)
        self._check_command(change.command)
        # Known already, so a known name: only who says it, and why, may be new.
        same = change.motion == state.motion
        decision = None if same else self._push.decide(change.motion, state.task, state.sensors)
        before = _motion_key(state)
        if change.source == "monitor":
            state.monitor_motion, state.monitor_confidence = change.motion, change.confidence
        state.commanded = _still_held(state.commanded, change.command)
        state.motion, state.confidence = change.motion, change.confidence
        state.motion_source = change.source
        state.motion_note = change.note or default_note(change.source, change.command)
        state.command = change.command
        if _motion_key(state) == before:
            return False
        self._publish_motion(state)
        if same:
            # What the worker runs stays; the decision's explanation gets the new note.
            state.decision = self._push.renote(state)
            return False
        return self._push.apply(state, decision, origin=origin)

    def _check_command(self, command: CommandInfo | None) -> None:
        """A worker's command names a motion context the knowledge base has (it is stored
        and shown)."""
        if command is not None:
            self.snapshot.check_names(motion=command.motion)

    def _publish_motion(self, state: RobotRecord) -> None:
        # Built from the checked fields (names of the knowledge base, bounded notes), and only
        # when someone listens: every motion change passes here, and the model costs ~7 us.
        if not self._events.listened(state.name):
            return
        self._events.publish(
            state.name,
            "motion",
            MotionEvent(
                motion=state.motion,
                confidence=state.confidence,
                source=state.motion_source,
                note=state.motion_note,
                command=state.command,
            ).payload(),
        )

    def on_sensors(
        self, session: WorkerSession, change: SensorsChange, *, origin: float | None = None
    ) -> bool:
        """The worker's available sensors (or their health) changed; returns whether a
        decision was pushed. A change is published as a ``sensors`` robot event."""
        state = self._robots.of_session(session)
        sensors = tuple(sorted(set(change.sensors)))
        health = self._checked_health(change.unhealthy)
        if sensors == state.sensors:  # known already, so known names
            if health != state.sensor_health:
                state.sensor_health = health
                self._publish_sensors(state)
            return False
        decision = self._push.decide(state.motion, state.task, change.sensors)
        state.sensors = sensors
        state.sensor_health = health
        self._publish_sensors(state)
        return self._push.apply(state, decision, origin=origin)

    def _checked_health(self, unhealthy: Mapping[str, str] | None) -> dict[str, str]:
        """The worker's ``unhealthy`` reasons, sorted by sensor, the names checked against the
        knowledge base's sensors (located as ``unhealthy.NAME``)."""
        if not unhealthy:
            return {}
        valid = tuple(sorted(s.name for s in self.snapshot.kb.sensors))
        bad = [
            BadName(f"unhealthy.{name}", "sensor", name, valid)
            for name in unhealthy
            if name not in valid
        ]
        if bad:
            raise UnknownNamesError(bad)
        return {name: unhealthy[name] for name in sorted(unhealthy)}

    def _publish_sensors(self, state: RobotRecord) -> None:
        # Built from the checked fields (names of the knowledge base, bounded reasons).
        self._events.publish(
            state.name,
            "sensors",
            SensorsEvent(
                sensors=list(state.sensors or ()), sensor_health=dict(state.sensor_health)
            ).payload(),
        )

    def on_ack(self, session: WorkerSession, ack: Ack) -> None:
        """The worker applied a decision: what it reports running (names and parameters)
        becomes the robot's acknowledged state, the next decision's activate list is
        computed against it (:mod:`.messages`). Raises :class:`ProtocolViolation` for a bad number,
        :class:`UnknownNameError` for a detector or controller the knowledge base lacks."""
        # A decision sent before a knowledge-base swap may name what the new one lacks.
        sent = {part.name for pair in session.pending.values() for part in pair if part}
        self._check_parts(ack.detector, ack.controller, known=sent)
        state = self._robots.of_session(session)
        state.acked = session.acknowledge(ack, state.acked)

    def on_slip(self, session: WorkerSession, event: SlipMessage) -> None:
        """A slip event, published as the checked message's fields (never the worker's text)
        with ``received``, the service's Unix time of its arrival (``t`` is the worker's clock);
        it becomes the robot's ``last_slip``. Raises :class:`UnknownNameError` for a detector
        the knowledge base does not have."""
        self._check_parts(event.detector, None)
        state = self._robots.of_session(session)
        data = SlipEvent(**event.model_dump(), received=time.time()).payload()
        state.last_slip = data
        self._events.publish(state.name, "slip", data)

    def on_action(self, session: WorkerSession, action: ControllerAction) -> None:
        """A controller's action, published as the checked message's fields (and ``received``).
        Raises :class:`UnknownNameError` for a controller the knowledge base does not have."""
        self._check_parts(None, action.controller)
        data = ActionEvent(**action.model_dump(), received=time.time()).payload()
        self._events.publish(self._robots.of_session(session).name, "action", data)

    def on_signal(self, session: WorkerSession, signal: SignalMessage) -> None:
        """The active detector's downsampled output, to the robot's own subscribers only (the
        fleet's stream would carry every robot's), with ``received``; nothing is kept. Raises
        :class:`UnknownNameError` for a detector the knowledge base does not have."""
        self._check_parts(signal.detector, None)
        name = self._robots.of_session(session).name
        if self._events.count(name):  # built only when the robot's own stream listens
            data = SignalEvent(**signal.model_dump(), received=time.time()).payload()
            self._events.publish(name, "signal", data, fleet=False)

    def _check_parts(
        self,
        detector: str | None,
        controller: str | None,
        prefix: str = "",
        known: Iterable[str] = (),
    ) -> None:
        """A worker's detector and controller names must be the served knowledge base's (or
        ``known``: what the service itself sent this robot): what a worker names is stored,
        shown and pushed back, so only known names get that far."""
        snapshot = self.snapshot
        if self._parts is None or self._parts[0] is not snapshot:
            kb = snapshot.kb
            self._parts = (
                snapshot,
                frozenset(d.name for d in kb.detectors),
                frozenset(c.name for c in kb.controllers),
            )
        _, detectors, controllers = self._parts
        bad = [
            BadName(prefix + kind, kind, name, tuple(sorted(valid)))
            for kind, name, valid in (
                ("detector", detector, detectors),
                ("controller", controller, controllers),
            )
            if name is not None and name not in valid and name not in known
        ]
        if bad:
            raise UnknownNamesError(bad)

    # --- subscribers ---------------------------------------------------------------------------

    def subscribe(self, robot: str) -> Subscription:
        """Follow a robot's events, also one not seen yet (its events arrive once it appears).

        Subscribing creates no robot: ``robot_names()`` does not list it until it is
        registered. A removed robot's subscriptions end.

        Raises:
            CapacityError: the bound on open subscriptions is reached.
        """
        return self._events.subscribe(robot, closed=self._closed)

    def subscribe_all(self) -> Subscription:
        """Follow the whole fleet: every robot's events and every :meth:`announce`-d one.

        Raises:
            CapacityError: the bound on open subscriptions is reached.
        """
        return self._events.subscribe(None, closed=self._closed)

    def announce(self, kind: str, data: Mapping[str, Any]) -> None:
        """Publish a fleet event, one that belongs to no robot, to the fleet's subscribers.

        Their streams show it as ``event: <kind>`` with ``data`` plus ``"robot": null`` and
        ``"t"``. Call it on the hub's event loop, like every other method. ``data`` must be
        JSON (no NaN or infinity) and is copied: a later change by the caller is not seen.

        Raises:
            ValueError: ``kind`` is not a lower-case word (``[a-z][a-z0-9_]*``, at most 32), is
                a robot event's or a stream's own type, or ``data`` has a ``robot`` or ``t`` key.
            TypeError: ``data`` is not JSON.
        """
        if not FLEET_EVENT_KIND.fullmatch(kind):
            raise ValueError(
                f"fleet event kind {kind!r} is not a lower-case word ([a-z][a-z0-9_]*, at most 32)"
            )
        taken = ROBOT_EVENT_TYPES | STREAM_EVENT_TYPES
        if kind in taken:
            raise ValueError(
                f"fleet event kind {kind!r} is taken by robots' events and the streams' own "
                f"({', '.join(sorted(taken))}); choose another"
            )
        reserved = sorted(RESERVED_KEYS & set(data))
        if reserved:
            raise ValueError(
                f"fleet event {kind!r}: data keys {reserved} are set by the stream itself "
                "(which robot, when); rename them"
            )
        try:
            # Encoded here, so a bad payload fails its caller and not every open stream; the
            # decoded copy is what subscribers get, whatever the caller changes later.
            copy = json.loads(json.dumps(dict(data), allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise TypeError(f"fleet event {kind!r}: data is not JSON-ready ({exc})") from exc
        self._events.announce(kind, copy)

    def close(self) -> None:
        """Shut down: end every subscription and tell every worker connection to close."""
        self._closed = True
        self._events.close()
        for state in self._robots:
            if state.session is not None:
                state.session.close(CLOSE_GOING_AWAY, "the service is shutting down")


def _motion_key(state: RobotRecord) -> tuple[object, ...]:
    """What a ``motion`` event says of a robot (one is published when it changes)."""
    return (state.motion, state.motion_source, state.motion_note, state.command)


def _unheld(commanded: Commanded | None, held: CommandInfo | None) -> MotionCommandMessage | None:
    """The message that forwards ``commanded`` to a worker that attaches holding ``held``:
    None when there is none, it has run out, or the worker holds it already."""
    if commanded is None or _same(commanded, held):
        return None
    return commanded.message()


def _still_held(commanded: Commanded | None, held: CommandInfo | None) -> Commanded | None:
    """The service's command once the worker reports ``held``: kept while the worker holds
    it (to forward again to a worker that restarts), dropped once the worker holds another
    or reports it ended; a run-out command is dropped."""
    if commanded is None or commanded.remaining() <= 0:
        return None
    if held is None:
        return commanded
    return commanded if _same(commanded, held) and held.state != "ended" else None


def _same(commanded: Commanded, held: CommandInfo | None) -> bool:
    return held is not None and (held.motion, held.source) == (commanded.motion, commanded.source)


def _names(source: ActiveState | Decision | None) -> set[str]:
    """The detector and controller an acknowledged state or a decision names."""
    if source is None:
        return set()
    return {name for name in (source.detector, source.controller) if name}
