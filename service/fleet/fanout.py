"""The fan-out: each worker session's outbox, and the event subscriptions of robots and fleet.

The hub puts things in these queues and never waits on them. Queues are bounded: a slow event
subscriber loses its oldest events (counted in ``Subscription.dropped``) and never blocks the
hub; a worker whose outbox overflows is told to close, and converges on reconnect because the
channel is level-triggered.

A subscription follows one robot (by name, whether or not the hub has seen that robot yet) or
the whole fleet (``robot=None``): every robot's events and the fleet events that belong to no
robot (:meth:`EventFeed.announce`, e.g. ``revision``). How many subscriptions may be open at
once is bounded too (:class:`~slipkb.ontology.errors.CapacityError` beyond it), so streams
opened for robots that never appear cannot pile up.
"""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from slipkb.ontology.errors import CapacityError, ProtocolViolation
from slipkb.ontology.protocol import (
    Ack,
    ActiveState,
    DecisionMessage,
    MotionCommandMessage,
    Selected,
)

#: How many sent-but-unacknowledged decisions a session remembers (older acks are refused).
MAX_PENDING = 4096
#: Outbox size of one worker session; overflowing means the worker stopped reading.
OUTBOX_SIZE = 1024
#: Close code when the service shuts down.
CLOSE_GOING_AWAY = 1001
#: Event subscriptions (a robot's or the fleet's) open at once, by default.
MAX_SUBSCRIBERS = 1024
#: The types of a robot's events; a fleet event (robot None) must not take one of these names,
#: nor ``state`` or ``lost``, which the event streams send themselves.
ROBOT_EVENT_TYPES = frozenset(
    {
        "decision",
        "motion",
        "slip",
        "action",
        "signal",
        "task",
        "worker",
        "registered",
        "removed",
        "sensors",
    }
)
STREAM_EVENT_TYPES = frozenset({"state", "lost"})


@dataclass
class HubStats:
    """Plain counters (exported by the HTTP layer as Prometheus metrics)."""

    decisions: int = 0  # decisions computed for robots
    pushes: int = 0  # decision messages put in a worker's outbox
    events: int = 0
    events_dropped: int = 0


# --- to a robot's worker -----------------------------------------------------------------------


@dataclass(frozen=True)
class EncodedDecision:
    """A decision message as pushed: its JSON text (encoded once), and what the session keeps
    of it until acknowledged (:meth:`.DecisionMessages.encoded` builds it)."""

    decision_seq: int
    detector: Selected | None
    controller: Selected | None
    text: str

    @property
    def message(self) -> DecisionMessage:
        """The message the text is (parsed on demand: a push never needs the model)."""
        return DecisionMessage.model_validate_json(self.text)


@dataclass(frozen=True)
class Outgoing:
    """One item of a worker's outbox: a decision or a command (encoded once), or an order to
    close."""

    kind: Literal["decision", "command", "close"]
    text: str = ""
    #: ``time.perf_counter()`` when the worker message that caused it arrived (push latency).
    origin: float | None = None
    close_code: int = 1000
    close_reason: str = ""

    @property
    def message(self) -> DecisionMessage | None:
        """The decision sent, parsed from its text (None for a command or a close): for
        readers other than the sender, which sends the text as it is."""
        return DecisionMessage.model_validate_json(self.text) if self.kind == "decision" else None


class WorkerSession:
    """The hub's side of one worker connection: an outbox the connection's sender drains."""

    def __init__(self, robot: str, session_id: int, holder: str | None = None) -> None:
        self.robot = robot
        self.id = session_id
        #: The id of the token the worker connected with (None: no tokens configured).
        self.holder = holder
        self.outbox: asyncio.Queue[Outgoing] = asyncio.Queue(OUTBOX_SIZE + 1)
        self.closed = False
        #: decision_seq -> (detector, controller), each with its parameters, of every decision
        #: sent and not acknowledged yet.
        self.pending: dict[int, tuple[Selected | None, Selected | None]] = {}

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

    def close(self, code: int, reason: str) -> None:
        """Order the connection closed once what is queued before it was sent."""
        self.put(Outgoing("close", close_code=code, close_reason=reason))

    def send(self, decision: EncodedDecision, origin: float | None) -> bool:
        """Queue a decision and remember it until acknowledged; False when the session closed."""
        if self.closed:
            return False
        self.pending[decision.decision_seq] = (decision.detector, decision.controller)
        if len(self.pending) > MAX_PENDING:
            del self.pending[min(self.pending)]
        self.put(Outgoing("decision", decision.text, origin))
        return True

    def send_command(self, message: MotionCommandMessage) -> bool:
        """Queue a command (or its cancel) for the worker's arbiter; False when closed."""
        if self.closed:
            return False
        self.put(Outgoing("command", text=message.model_dump_json()))
        return True

    def acknowledge(self, ack: Ack, acked: ActiveState | None) -> ActiveState:
        """What the worker runs after ``ack``, given what it ``acked`` before.

        Raises:
            ProtocolViolation: an ack older than the last acknowledged one, or of a decision
                never sent on this connection.
        """
        last = acked.decision_seq if acked is not None else None
        active = ActiveState(
            decision_seq=ack.decision_seq,
            detector=ack.detector,
            controller=ack.controller,
            detector_parameters=ack.detector_parameters,
            controller_parameters=ack.controller_parameters,
        )
        if ack.decision_seq not in self.pending:
            if last is not None and ack.decision_seq == last:
                return active
            if last is not None and ack.decision_seq < last:
                raise ProtocolViolation(
                    f"ack of decision {ack.decision_seq} is out of order: decision {last} "
                    "was already acknowledged"
                )
            sent = sorted(self.pending)
            raise ProtocolViolation(
                f"ack of decision {ack.decision_seq}, which was never sent on this connection "
                f"(unacknowledged: {sent[-5:] or 'none'})"
            )
        for seq in [s for s in self.pending if s <= ack.decision_seq]:
            del self.pending[seq]
        return active


# --- to planners and dashboards ----------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """One thing that happened to a robot or to the fleet, for planners and dashboards.

    ``type`` is ``registered``, ``decision``, ``motion``, ``slip``, ``action``, ``task``,
    ``worker``, ``sensors`` or ``removed`` for a robot's event;
    ``robot`` is None for a fleet event (``revision``, ...). ``data`` is JSON-ready. ``seq``
    grows across the whole hub, so a subscriber can tell the order of events.
    """

    seq: int
    robot: str | None
    type: str
    data: Mapping[str, Any]
    t: float


class Subscription:
    """A bounded queue of one robot's events, or of the fleet's; the oldest goes when it is full.

    Args:
        robot: the robot followed; None follows the whole fleet.
        maxsize: capacity of the queue.
        stats: counts the events dropped here too.
        on_close: called once :meth:`close` is called (the feed forgets it).
    """

    def __init__(
        self,
        robot: str | None,
        maxsize: int,
        stats: HubStats,
        on_close: Callable[[Subscription], None],
    ) -> None:
        self.robot = robot
        self.queue: asyncio.Queue[Event | None] = asyncio.Queue(maxsize=max(1, maxsize))
        #: Events this subscriber lost because it did not keep up.
        self.dropped = 0
        self.closed = False
        self._stats = stats
        self._on_close = on_close

    def offer(self, event: Event | None) -> None:
        """Add an event without ever blocking (drops the oldest when full)."""
        if self.closed:
            return
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
            self._stats.events_dropped += 1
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
        self._on_close(self)
        if not self.closed:
            if self.queue.full():
                self.queue.get_nowait()
            self.queue.put_nowait(None)
            self.closed = True


class EventFeed:
    """Every event subscription, robots' and fleet-wide, and the publishing of events to them.

    Args:
        stats: where published and dropped events are counted.
        queue_size: capacity of each subscriber's queue.
        max_subscribers: subscriptions open at once (robots' and fleet-wide together).
    """

    def __init__(
        self, stats: HubStats, queue_size: int, max_subscribers: int = MAX_SUBSCRIBERS
    ) -> None:
        self._stats = stats
        self._queue_size = queue_size
        self._max_subscribers = max(1, max_subscribers)
        #: Robot name -> its subscriptions; a name leaves once its last subscription closes.
        self._subscribers: dict[str, list[Subscription]] = {}
        self._fleet: list[Subscription] = []
        self._open = 0
        self._seq = itertools.count(1)

    def subscribe(self, robot: str | None, *, closed: bool = False) -> Subscription:
        """A new subscription to ``robot``'s events, or the fleet's when ``robot`` is None
        (ended at once when ``closed``).

        Raises:
            CapacityError: ``max_subscribers`` subscriptions are open already.
        """
        if closed:
            # The service is shutting down: the reader sees the end at once; nothing is kept.
            sub = Subscription(robot, self._queue_size, self._stats, lambda _: None)
            sub.close()
            return sub
        if self._open >= self._max_subscribers:
            raise CapacityError(
                f"{self._open} event streams are open, the most this service keeps "
                f"(max_event_streams = {self._max_subscribers}); close one or retry later"
            )
        sub = Subscription(robot, self._queue_size, self._stats, self._forget)
        if robot is None:
            self._fleet.append(sub)
        else:
            self._subscribers.setdefault(robot, []).append(sub)
        self._open += 1
        return sub

    def count(self, robot: str | None = None) -> int:
        """How many subscriptions follow ``robot`` (every subscription, fleet-wide ones
        included, when None)."""
        if robot is None:
            return self._open
        return len(self._subscribers.get(robot, ()))

    def fleet_count(self) -> int:
        """How many subscriptions follow the whole fleet."""
        return len(self._fleet)

    def listened(self, robot: str) -> bool:
        """Whether anyone follows ``robot`` (so an event need not even be built)."""
        return bool(self._fleet) or bool(self._subscribers.get(robot))

    def publish(
        self, robot: str, kind: str, data: Mapping[str, Any], *, fleet: bool = True
    ) -> None:
        """A robot's event, to the robot's subscribers and (unless not ``fleet``) the fleet's."""
        self._stats.events += 1
        subs = self._subscribers.get(robot)
        fleet_subs = self._fleet if fleet else ()
        if not subs and not fleet_subs:
            return
        event = Event(next(self._seq), robot, kind, data, time.time())
        for sub in subs or ():
            sub.offer(event)
        for sub in fleet_subs:
            sub.offer(event)

    def announce(self, kind: str, data: Mapping[str, Any]) -> None:
        """A fleet event (no robot's), to the fleet's subscribers only."""
        self._stats.events += 1
        if not self._fleet:
            return
        event = Event(next(self._seq), None, kind, data, time.time())
        for sub in self._fleet:
            sub.offer(event)

    def end(self, robot: str) -> None:
        """End the subscriptions that follow ``robot`` (a removed robot); the fleet's go on."""
        for sub in list(self._subscribers.get(robot, ())):
            sub.close()

    def close(self) -> None:
        """End every subscription (their readers see ``EOFError``)."""
        for subs in [*self._subscribers.values(), self._fleet]:
            for sub in list(subs):
                sub.close()

    def _forget(self, sub: Subscription) -> None:
        subs = self._fleet if sub.robot is None else self._subscribers.get(sub.robot)
        if subs is None or sub not in subs:
            return
        subs.remove(sub)
        self._open -= 1
        if not subs and sub.robot is not None:
            # A robot nobody follows any more leaves no trace here (it may never have existed).
            del self._subscribers[sub.robot]
