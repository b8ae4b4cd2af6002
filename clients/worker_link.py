"""The worker's WebSocket connection to the service, and the loop that steps the worker.

The contract is :mod:`slipkb.ontology.protocol` (level-triggered): on every (re)connect the
link sends ``hello`` with the worker's full state and the service answers with the robot's
current decision in full. The link then sends what the worker produced (motion and sensor
changes, slip events, controller actions, acks) and hands every decision it receives to
:meth:`~slipkb.detectors.runtime.worker.Worker.push` and every motion command to
:meth:`~slipkb.detectors.runtime.worker.Worker.command`; the worker applies both between two
steps (and acknowledges the decisions).

Faults:

* The service is away (refused, reset, closed, restarted): the worker keeps stepping with its
  last decision; the link retries with exponential backoff (``backoff_initial`` doubling up to
  ``backoff_max``, each delay jittered by +-``jitter``) and resynchronises with a new hello.
  Given several services (replicas: ``--service A,B``), the link moves to the next one at once
  when its service is gone, and backs off only once every one of them failed in a row (a
  round): a replica killed with ``kill -9`` costs its workers a reconnect, not a backoff. The
  link stays where it landed (no moving back when the first returns), and a close that is not
  about the service being away (the codes below) is never a reason to move: another replica
  would answer the same.
  Changes that happened meanwhile are in that hello; acks of the old connection are dropped
  (the hello's ``active`` says what runs); slip events and actions are kept (the last
  ``keep_events``) and sent after the hello.
* The service closes with 4000 (a newer connection with the same token took the robot over)
  or refuses with 4409 (the robot's worker is connected with another token): the link holds
  off, then reconnects; the hold-off (``holdoff_initial`` doubling up to ``holdoff_max``,
  jittered) grows with each displacement in a row and starts again once a connection lasted
  ``holdoff_max``. Two workers fighting over a robot settle on long turns; a legitimate worker
  pushed off by a stale twin is back within the hold-off, never off for good.
* The service refuses the token (4401: none or not valid; 4403: not allowed for this robot):
  the link stops and says so (retrying would not change the token).
* The service closes with 4004 (the robot is not registered), 4009 (the fleet is full) or 4010
  (the robot was removed): the link stops and says so; the worker goes on with its last
  decision. Reconnecting could not help, and after a removal it would register the robot again.
* A message from the service that does not parse (as a decision or a command) is logged and
  ignored.

:func:`run_worker` steps the worker on the same asyncio loop as the link (so a step and a
pushed decision never race): in real time, or as fast as the machine goes ("fast"), where the
order of messages stays real: after a change that brings a decision the loop waits (bounded)
for that decision before simulated time goes on, and while the robot waits for the planner
it runs at wall-clock pace.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Annotated
from urllib.parse import quote, urlsplit, urlunsplit

from pydantic import Field, TypeAdapter, ValidationError
from slipkb.clients.errors import ClientError
from slipkb.detectors.runtime.worker import OutMessage, Worker
from slipkb.ontology.protocol import (
    CLOSE_FLEET_FULL,
    CLOSE_FORBIDDEN,
    CLOSE_REMOVED,
    CLOSE_REPLACED,
    CLOSE_TAKEN,
    CLOSE_UNAUTHORIZED,
    CLOSE_UNKNOWN_ROBOT,
    Ack,
    ControllerAction,
    DecisionMessage,
    MotionCommandMessage,
    SlipMessage,
)
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

#: What the service sends a worker, told apart by ``type``.
_SERVICE_MESSAGE: TypeAdapter[DecisionMessage | MotionCommandMessage] = TypeAdapter(
    Annotated[DecisionMessage | MotionCommandMessage, Field(discriminator="type")]
)

#: The close codes after which the link does not reconnect, with what they mean.
FINAL_CLOSES = {
    CLOSE_UNAUTHORIZED: "the service refused the token",
    CLOSE_FORBIDDEN: "the service refused the token",
    CLOSE_UNKNOWN_ROBOT: "the robot is not registered",
    CLOSE_FLEET_FULL: "the fleet is full",
    CLOSE_REMOVED: "the robot was removed from the fleet",
}


def worker_url(service_url: str, robot: str) -> str:
    """``http://host:port`` -> ``ws://host:port/v1/robots/{robot}/worker`` (https -> wss).

    Raises:
        ClientError: the URL is not http(s):// or ws(s):// with a host.
    """
    parts = urlsplit(service_url)
    scheme = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}.get(parts.scheme)
    if scheme is None or not parts.netloc:
        raise ClientError(
            f"service URL {service_url!r}: expected http://HOST:PORT (or https://, ws://, wss://)"
        )
    path = parts.path.rstrip("/") + f"/v1/robots/{quote(robot, safe='')}/worker"
    return urlunsplit((scheme, parts.netloc, path, "", ""))


def service_urls(text: str | Sequence[str]) -> list[str]:
    """``URL[,URL...]`` (or a list of them) -> the service URLs, each checked.

    Raises:
        ClientError: an item is empty, not http(s):// or ws(s):// with a host, or a repeat;
            the message names the item and its place in the list.
    """
    items = text.split(",") if isinstance(text, str) else list(text)
    urls: list[str] = []
    for i, raw in enumerate(items, start=1):
        item = raw.strip()
        where = f"service URL {i} of {len(items)}" if len(items) > 1 else "service URL"
        if not item:
            raise ClientError(f"{where} in {_shown(items)} is empty (a stray comma?); expected "
                              "http://HOST:PORT[,http://HOST:PORT...]")
        try:
            worker_url(item, "robot")
        except ClientError as exc:
            raise ClientError(f"{where} in {_shown(items)}: {exc}") from None
        if item.rstrip("/") in (u.rstrip("/") for u in urls):
            raise ClientError(f"{where} in {_shown(items)}: {item!r} is given twice")
        urls.append(item)
    return urls


def _shown(items: list[str]) -> str:
    return repr(",".join(items))


class WorkerLink:
    """Keeps one worker connected to the service (or to one of several replicas).

    Args:
        worker: the worker (set up) whose messages go out and who gets the decisions.
        service_url: the service, e.g. ``http://127.0.0.1:8000``; several (a list, or one text
            ``A,B``) are replicas, tried in turn when the current one is gone.
        backoff_initial: first reconnect delay (s).
        backoff_max: the delay's cap (s).
        jitter: relative jitter of each delay (0.2: +-20 %).
        open_timeout: seconds to wait for a connection and its handshake.
        keep_events: slip events and actions kept while disconnected (oldest dropped).
        on_status: called with a one-line text on every connect, disconnect and give-up.
        token: the worker token sent as ``Authorization: Bearer`` in the handshake (default:
            ``$SLIPKB_TOKEN``; a service without tokens ignores it).
        holdoff_initial: the wait before reconnecting after the first displacement (s).
        holdoff_max: the hold-off's cap, and how long a connection must last to reset it (s).
    """

    def __init__(
        self,
        worker: Worker,
        service_url: str | Sequence[str],
        *,
        backoff_initial: float = 0.1,
        backoff_max: float = 5.0,
        jitter: float = 0.2,
        open_timeout: float = 3.0,
        keep_events: int = 256,
        on_status: Callable[[str], None] | None = None,
        token: str | None = None,
        holdoff_initial: float = 1.0,
        holdoff_max: float = 60.0,
    ) -> None:
        self.worker = worker
        secret = token if token is not None else os.environ.get("SLIPKB_TOKEN", "")
        self._headers = {"Authorization": f"Bearer {secret}"} if secret else {}
        self.holdoff_initial = holdoff_initial
        self.holdoff_max = holdoff_max
        #: Displacements (4000, 4409) in a row, since a connection last lasted holdoff_max.
        self.displaced = 0
        #: The worker channel of each service, in the order given; ``url`` is the current one.
        self.urls = tuple(worker_url(u, worker.robot) for u in service_urls(service_url))
        self._current = 0
        #: Moves to another service (each logged).
        self.hops = 0
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.jitter = jitter
        self.open_timeout = open_timeout
        self.on_status = on_status
        self.connected = False
        self.stopped_reason: str | None = None
        self.connects = 0
        self.disconnects = 0
        self.decisions = 0
        self.commands = 0
        self.sent = 0
        self._held: deque[OutMessage] = deque(maxlen=keep_events)
        self._received: set[int] = set()
        self._wake = asyncio.Event()
        self._rng = random.Random()

    @property
    def url(self) -> str:
        """The worker channel being connected (or to be tried next)."""
        return self.urls[self._current]

    def notify(self) -> None:
        """The worker produced messages: send them now."""
        self._wake.set()

    def backoff(self, attempt: int) -> float:
        """The delay before reconnect attempt ``attempt`` (0-based), jittered and capped."""
        base = min(self.backoff_max, self.backoff_initial * (2.0**attempt))
        return base * self._rng.uniform(1.0 - self.jitter, 1.0 + self.jitter)

    def holdoff(self, displaced: int) -> float:
        """The wait after the ``displaced``-th displacement in a row (1-based), jittered."""
        base = min(self.holdoff_max, self.holdoff_initial * (2.0 ** (displaced - 1)))
        return base * self._rng.uniform(1.0 - self.jitter, 1.0 + self.jitter)

    async def run(self, stop: asyncio.Event) -> None:
        """Connect, serve, reconnect until ``stop`` is set (or the token was refused)."""
        misses = 0  # failed or lost connections in a row, over all the services
        while not stop.is_set():
            began = time.monotonic()
            try:
                async with connect(
                    self.url,
                    open_timeout=self.open_timeout,
                    ping_interval=5.0,
                    ping_timeout=5.0,
                    close_timeout=1.0,
                    proxy=None,
                    additional_headers=self._headers,
                ) as ws:
                    misses = 0
                    await self._serve(ws, stop)
            except ConnectionClosed as exc:
                self._lost(f"connection closed ({_close_text(exc)})")
                code = exc.rcvd.code if exc.rcvd is not None else None
                if code in FINAL_CLOSES:
                    self.stopped_reason = f"{FINAL_CLOSES[code]} ({_close_text(exc)})"
                    self._status(f"link: {self.stopped_reason}; not reconnecting")
                    return
                if code in (CLOSE_REPLACED, CLOSE_TAKEN):
                    # The service is there and holds the robot for another worker: the same
                    # service again after the hold-off (another replica would say the same).
                    if time.monotonic() - began >= self.holdoff_max:
                        self.displaced = 0  # it held the robot long enough: a fresh start
                    self.displaced += 1
                    delay = self.holdoff(self.displaced)
                    who = ("replaced by another connection" if code == CLOSE_REPLACED
                           else "another token's worker holds the robot")
                    self._status(f"link: {who}; reconnecting in {delay:.2f} s "
                                 f"(displacement {self.displaced} in a row)")
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(stop.wait(), delay)
                    continue
            except (OSError, TimeoutError, InvalidHandshake) as exc:
                self._lost(f"cannot connect to {self.url}: {exc}")
            except InvalidURI as exc:
                self.stopped_reason = f"bad service URL: {exc}"
                self._status(f"link: {self.stopped_reason}")
                return
            if stop.is_set():
                break
            misses += 1
            if len(self.urls) > 1:
                gone = self.url
                self._current = (self._current + 1) % len(self.urls)
                self.hops += 1
                if misses % len(self.urls):
                    # Another service of the round is still untried: at once, so a killed
                    # replica's workers are served by another within the reconnect's time.
                    self._status(f"link: {gone} is away; moving to the next service, "
                                 f"{self.url}, now")
                    continue
            delay = self.backoff((misses - 1) // len(self.urls))
            if len(self.urls) == 1:
                self._status(f"link: reconnecting in {delay:.2f} s (attempt {misses})")
            else:
                self._status(f"link: all {len(self.urls)} services are away; reconnecting in "
                             f"{delay:.2f} s to {self.url} (round {misses // len(self.urls)})")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), delay)
        self.connected = False

    async def _serve(self, ws: ClientConnection, stop: asyncio.Event) -> None:
        # Level-triggered resync: what queued up while away is superseded by the hello,
        # except the events (kept, sent after it).
        self._hold(self.worker.drain())
        self.worker.discard_pending()
        self._received.clear()
        await ws.send(self.worker.hello().model_dump_json())
        self.connected = True
        self.connects += 1
        self._status(f"link: connected to {self.url} (connection {self.connects})")
        while self._held:
            await ws.send(self._held.popleft().model_dump_json())
            self.sent += 1
        receiver = asyncio.create_task(self._receive(ws))
        stopper = asyncio.create_task(stop.wait())
        try:
            while True:
                self._wake.clear()
                await self._flush(ws)
                waker = asyncio.create_task(self._wake.wait())
                done, _ = await asyncio.wait(
                    {receiver, stopper, waker},
                    timeout=0.05,
                    return_when=asyncio.FIRST_COMPLETED,
                )
                waker.cancel()
                if receiver in done:
                    receiver.result()  # raises ConnectionClosed
                    return
                if stopper in done:
                    await self._flush(ws)  # what the worker said last, then goodbye
                    await ws.close(1000, "worker stopping")
                    return
        finally:
            if self.connected:
                self.disconnects += 1
            self.connected = False
            for task in (receiver, stopper):
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                    await task

    async def _flush(self, ws: ClientConnection) -> None:
        for message in self.worker.drain():
            if isinstance(message, Ack) and message.decision_seq not in self._received:
                continue  # a decision of an earlier connection: the hello covered it
            await ws.send(message.model_dump_json())
            self.sent += 1

    async def _receive(self, ws: ClientConnection) -> None:
        async for text in ws:
            try:
                message = _SERVICE_MESSAGE.validate_json(text)
            except ValidationError as exc:
                self._status(
                    "link: ignored a message that is not a decision or a command: "
                    f"{exc.errors()[0]}"
                )
                continue
            if isinstance(message, MotionCommandMessage):
                self.commands += 1
                self.worker.command(message)
                continue
            self.decisions += 1
            self._received.add(message.decision_seq)
            self.worker.push(message)
        # The iterator ends on a normal close; report it like an abnormal one.
        proto = ws.protocol
        raise ConnectionClosed(proto.close_rcvd, proto.close_sent, proto.close_rcvd_then_sent)

    def _hold(self, messages: list[OutMessage]) -> None:
        for message in messages:
            if isinstance(message, SlipMessage | ControllerAction):
                self._held.append(message)

    def _lost(self, text: str) -> None:
        self.connected = False
        self._hold(self.worker.drain())
        self._status(f"link: {text}; the worker keeps its last decision")

    def _status(self, text: str) -> None:
        self.worker.note(text)
        if self.on_status is not None:
            self.on_status(text)


def _close_text(exc: ConnectionClosed) -> str:
    frame = exc.rcvd or exc.sent
    if frame is None:
        return "no close frame"
    return f"code {frame.code}" + (f": {frame.reason}" if frame.reason else "")


async def run_worker(
    worker: Worker,
    link: WorkerLink | None,
    *,
    realtime: bool = True,
    duration: float | None = None,
    stop: asyncio.Event | None = None,
    sync_timeout: float = 0.5,
    max_steps: int | None = None,
    connect_first: float = 0.0,
) -> None:
    """Step ``worker`` until its source ends, ``duration`` s of its time pass, or ``stop``.

    Args:
        worker: a worker after ``setup()``.
        link: its connection (None: run without a service).
        realtime: pace the worker's time to the wall clock; False runs as fast as possible,
            waiting (at most ``sync_timeout`` s) for the decision a change should bring, and at
            wall-clock pace while the robot waits for the planner.
        duration: seconds of the worker's time to run (None: until the source ends).
        stop: set it to end the run early.
        max_steps: a hard bound on steps (a safety net for tests).
        connect_first: wait up to this many seconds for the first connection before stepping
            (the demo starts its robot connected; a real worker starts at once).
    """
    stop = stop or asyncio.Event()
    link_stop = asyncio.Event()
    link_task = asyncio.create_task(link.run(link_stop)) if link is not None else None
    waited = time.monotonic()
    while link is not None and not link.connected and time.monotonic() - waited < connect_first:
        await asyncio.sleep(0.005)
    start_wall = time.monotonic()
    start_t = worker.t
    steps = 0
    try:
        while not stop.is_set() and not worker.done:
            if duration is not None and worker.t - start_t >= duration:
                break
            if max_steps is not None and steps >= max_steps:
                break
            worker.step()
            steps += 1
            if link is not None:
                link.notify()
            if realtime:
                ahead = (worker.t - start_t) - (time.monotonic() - start_wall)
                await asyncio.sleep(max(ahead, 0.0))
                continue
            if link is not None and link.connected and worker.awaiting_decision:
                waited = time.monotonic()
                while worker.awaiting_decision and link.connected and not stop.is_set():
                    if worker.has_pending() or time.monotonic() - waited > sync_timeout:
                        break
                    await asyncio.sleep(0.001)
            if worker.source.waiting_for is not None:
                await asyncio.sleep(worker.step_dt)  # the planner lives at wall-clock pace
            else:
                await asyncio.sleep(0)
    finally:
        link_stop.set()
        if link_task is not None:
            with contextlib.suppress(asyncio.CancelledError, TimeoutError):
                await asyncio.wait_for(link_task, timeout=3.0)
