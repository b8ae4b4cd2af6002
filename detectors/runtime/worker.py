"""The detector worker's runtime: motion monitor, active detector, active controller, gripper.

No network code lives here (:mod:`slipkb.clients.worker_link` connects a worker to the
service). The worker has an explicit lifecycle::

    worker = Worker("cob3", open_source("sim:hand_over", kb=kb), kb)
    worker.setup()                       # motion monitor, sensors, initial grip
    hello = worker.hello()               # full state, sent on every (re)connect
    worker.push(decision)                # from the service; applied at the next step
    worker.command(motion_command)       # a motion announced to the service, likewise
    while not worker.done:
        worker.step()                    # short, never blocks
        for message in worker.drain():   # motion/sensors changes, slip events, actions, acks
            ...
    worker.shutdown()

What one :meth:`Worker.step` does, in order:

1. apply the decisions and motion commands pushed since the last step (one queue, in the
   order they came), the decisions as the service decided them
   (§3.3 of the paper is the service's to decide, :mod:`slipkb.ontology.protocol`): activate
   exactly what the decision's ``activate`` names (a controller keeps the current grip), stop
   what its ``deactivate`` names, keep the rest running with its state, tell the robot its
   task, acknowledge what runs now (names and parameters);
2. advance the source by ``step_dt`` seconds of its time and take its frames in time order:
   every joint-state sample goes to the motion monitor, whose context goes to the motion
   arbiter (:mod:`slipkb.detectors.algorithms.arbiter`, the knowledge base's
   ``motion_arbitration``) with the commands (the service's, and the source's own command
   frames: a base velocity command, a trajectory goal); only a *change* of the fused context
   (or of who set it, or of the command's state) is sent, saying its source and why. A
   command that changes the context ends the step's frames there, so the decision it brings
   is in force before the frames after it (a fast run waits for it between steps); wrench and
   tactile frames go to the active detector, whose output feeds the active controller, whose
   grip command goes to the gripper (closed loop for ``sim:``);
3. a detector sensor with no frame for ``stale_after`` seconds, or whose frames are not
   healthy (all zero, frozen, NaN, far below its declared rate:
   :mod:`slipkb.detectors.algorithms.health`), is reported unavailable with the reason
   (``SensorsChange.unhealthy``), so the service's rules choose a detector that does not need
   it; it is reported available again when healthy frames return. A frame with a NaN is not
   fed to the detector (it would poison its history).

Slip events go out at their rising edge (the detector's own hold-off applies); a controller
action goes out when it differs from the previous step's (keep -> tighten -> relax, release).
If the service is away nothing changes here: the last decision stays in force.
"""

from __future__ import annotations

import re
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, TypeAlias

from slipkb.detectors.algorithms.arbiter import Arbitration, MotionArbiter, MotionCommand
from slipkb.detectors.algorithms.controllers import GraspController, GripCommand, make_controller
from slipkb.detectors.algorithms.frames import (
    Frame,
    JointFrame,
    SlipDetector,
    SlipOutput,
    TactileFrame,
    WrenchSample,
)
from slipkb.detectors.algorithms.graph import compose
from slipkb.detectors.algorithms.health import SensorHealth, limits_for
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.runtime.signal import SignalSampler
from slipkb.ontology.errors import SignalError, SlipkbError, WorkerError
from slipkb.ontology.model import KnowledgeBase, ParameterValue
from slipkb.ontology.protocol import (
    MAX_COMMAND_SECONDS,
    MAX_REASON_LENGTH,
    Ack,
    ActiveState,
    CommandInfo,
    ControllerAction,
    DecisionMessage,
    Hello,
    MotionChange,
    MotionCommandMessage,
    SensorsChange,
    SignalMessage,
    SlipMessage,
)

OutMessage: TypeAlias = (
    MotionChange | SensorsChange | SlipMessage | ControllerAction | SignalMessage | Ack
)
DETECTOR_SENSORS = ("tactile_sensor", "wrench_sensor")
#: Seconds a relax or keep must last before it is reported as a controller action.
ACTION_SETTLE = 0.3
SENSOR_OF_FRAME: dict[type, str] = {WrenchSample: "wrench_sensor", TactileFrame: "tactile_sensor"}
_CONTROL = re.compile(r"[\x00-\x1f\x7f]+")


def one_line(text: str, limit: int = MAX_REASON_LENGTH) -> str:
    """``text`` as the protocol's one-line reason: control characters as spaces, cut to
    ``limit`` characters (with ``...``)."""
    flat = _CONTROL.sub(" ", text)
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."



# --- sources ------------------------------------------------------------------------------------


class Source(Protocol):
    """Where a worker's frames come from; :mod:`slipkb.detectors.sources` has the built-in ones.

    A closed-loop source (the simulated world) reacts to the grip the controller commands and
    to the planner's task; a replayed recording ignores both.
    """

    spec: str
    sensors: tuple[str, ...]
    closed_loop: bool

    def frames(self, until: float) -> Iterator[Frame]:
        """The frames with times up to ``until`` (s), in time order.

        The worker may stop taking them early (after a command that changes the motion
        context); the frames it did not take come first at the next call."""

    @property
    def done(self) -> bool: ...

    def set_grip(self, grip: float) -> None: ...

    def set_task(self, task: str | None) -> None: ...

    @property
    def waiting_for(self) -> str | None:
        """The planner task the robot waits for before going on, if any."""


# --- the worker ---------------------------------------------------------------------------------

#: The worker's motion-monitor dwell (s): ``slipkb monitor`` scores the monitor with it, so its
#: figures are those of the monitor a worker runs.
MIN_DWELL = 0.1


@dataclass(frozen=True)
class TimelineEntry:
    """One line of the worker's own log (what a person watching the robot wants to see)."""

    t: float
    kind: Literal["motion", "sensors", "decision", "slip", "action", "info"]
    text: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Sample:
    """One detector output as the worker saw it (for plots): normalised by the threshold."""

    t: float
    detector: str
    value: float
    threshold: float
    state: str
    grip: float


class Worker:
    """A robot's detector worker (see the module docstring for the lifecycle).

    Args:
        robot: the robot's name (the service's ``/v1/robots/{robot}``).
        source: where frames come from (:func:`open_source`).
        kb: the knowledge base: conceptual space, detectors, controllers, sensors.
        stale_after: seconds without a frame after which a sensor is reported unavailable.
        step_dt: seconds of source time one :meth:`step` covers.
        min_dwell: the motion monitor's flicker suppression (s).
        initial_grip: the grip the grasp starts with before any controller is active.
        on_entry: called with every :class:`TimelineEntry` as it happens.
        keep: how many timeline entries and detector samples are kept (the newest).
    """

    def __init__(
        self,
        robot: str,
        source: Source,
        kb: KnowledgeBase,
        *,
        stale_after: float = 0.5,
        step_dt: float = 0.01,
        min_dwell: float = MIN_DWELL,
        initial_grip: float = 0.3,
        on_entry: Callable[[TimelineEntry], None] | None = None,
        keep: int = 100_000,
    ) -> None:
        if not (stale_after > 0 and step_dt > 0):
            raise WorkerError(f"stale_after and step_dt must be > 0, got {stale_after}, {step_dt}")
        self.robot = robot
        self.source = source
        self.kb = kb
        self.stale_after = stale_after
        self.step_dt = step_dt
        self.min_dwell = min_dwell
        self.grip = initial_grip
        self.on_entry = on_entry
        self.state: Literal["new", "ready", "shut"] = "new"
        self.t = 0.0
        self._steps = 0
        self.motion: str | None = None
        self.confidence = 1.0
        self.decision_seq = 0
        self.task: str | None = None
        self.detector: SlipDetector | None = None
        self.detector_name: str | None = None
        self.detector_parameters: dict[str, Any] | None = None
        self.controller: GraspController | None = None
        self.controller_name: str | None = None
        self.controller_parameters: dict[str, Any] | None = None
        self.activations: dict[str, int] = {}
        self.last_reason = ""
        # Bounded, so a worker that runs for days does not grow without end.
        self.timeline: deque[TimelineEntry] = deque(maxlen=keep)
        self.samples: deque[Sample] = deque(maxlen=keep)
        self._monitor: MotionMonitor | None = None
        self._monitor_confidence = 1.0
        self.arbiter = MotionArbiter(kb.motion_arbitration)
        #: What the last motion message said: (motion, source, command, state).
        self._reported: tuple[Any, ...] = (None, "monitor", None, "none")
        self._inbox: deque[DecisionMessage | MotionCommandMessage] = deque()
        self._outbox: deque[OutMessage] = deque()
        self._lock = threading.Lock()
        self._last_seen: dict[str, float] = {}
        self._available: tuple[str, ...] = ()
        self._health: dict[str, SensorHealth] = {}
        #: Sensor -> why it is not available now (stopped, or not healthy).
        self._unhealthy: dict[str, str] = {}
        self._sick_states: dict[str, str] = {}
        self._last_action = "keep"
        self._pending_action: str | None = None
        self._pending_since = 0.0
        self._threshold: float | None = None
        self._signal_threshold = 1.0
        self._signal = SignalSampler()
        self._discrete = False
        #: Set when a change that should bring a decision was sent; cleared by the decision.
        self.awaiting_decision = False

    # --- lifecycle -----------------------------------------------------------------------------

    def setup(self) -> None:
        """Build the motion monitor from the knowledge base and start the grasp."""
        if self.state != "new":
            raise WorkerError(f"setup() on a worker that is {self.state}")
        if self.kb.conceptual_space is None:
            raise WorkerError("the knowledge base has no conceptual space: no motion monitor")
        self._monitor = MotionMonitor(motion_space(self.kb.conceptual_space), self.min_dwell)
        known = {s.name for s in self.kb.sensors}
        self._available = tuple(sorted(s for s in self.source.sensors if s in known))
        for sensor in self._available:
            self._last_seen[sensor] = 0.0
            self._health[sensor] = SensorHealth(
                sensor, limits_for(sensor, self.kb, silence=self.stale_after)
            )
        self.source.set_grip(self.grip)
        self.state = "ready"
        self._log("info", f"worker for robot {self.robot} ready on {self.source.spec}")

    def hello(self) -> Hello:
        """The full state, for every (re)connect (the channel is level-triggered)."""
        active = None
        if self.decision_seq > 0:
            active = ActiveState(**self._ack(self.decision_seq).model_dump(exclude={"type"}))
        fused = self.arbiter.current
        return Hello(
            motion=self.motion,
            confidence=self.confidence,
            source=fused.source,
            note=one_line(fused.note),
            command=_command_info(fused),
            sensors=list(self._available),
            unhealthy=dict(self._unhealthy) or None,
            active=active,
        )

    def activate(self, name: str, parameters: dict[str, ParameterValue] | None = None) -> None:
        """Run detector ``name`` from now on (fresh history: flow, tare, events).

        The detector is composed from the knowledge base's perception graph with ``parameters``
        (a pushed decision's, checked against the graph's schema) or the knowledge base's.
        """
        known = {d.name for d in self.kb.detectors}
        if name not in known:
            raise WorkerError(
                f"decision names detector {name!r}, which is not in this worker's knowledge "
                f"base; known: {', '.join(sorted(known))}"
            )
        values = _freeze(parameters) if parameters is not None else None
        built = compose(self.kb.detector(name), self.kb, values)  # may raise: nothing changed
        built.reset()
        self.detector = built
        self.detector_name = name
        # What it runs with (typed, defaults filled in): what the ack reports.
        self.detector_parameters = dict(built.parameters)
        self.activations[name] = self.activations.get(name, 0) + 1
        self._discrete = built.discrete
        # The controller reads a continuous signal on its detector's threshold (an event
        # output has none); the plots show the value on the threshold it is compared with.
        self._threshold = built.threshold
        self._signal_threshold = built.value_threshold
        if self.controller is not None and self.controller_name is not None:
            # The controller reads the new detector's signal on the new detector's scale.
            self._make_controller(self.controller_name, self.controller_parameters)

    def deactivate(self, name: str | None = None) -> None:
        """Stop the active detector (``name``, if given, must be it)."""
        if name is not None and name != self.detector_name:
            return
        self.detector = None
        self.detector_name = None
        self.detector_parameters = None

    def shutdown(self) -> None:
        """Stop everything; the gripper keeps its last command."""
        self.deactivate()
        self.controller = None
        self.controller_name = None
        self.state = "shut"
        self._log("info", "worker shut down")

    # --- the service's side --------------------------------------------------------------------

    def push(self, decision: DecisionMessage) -> None:
        """Queue a decision from the service (thread-safe); applied at the next step."""
        with self._lock:
            self._inbox.append(decision)

    def command(self, message: MotionCommandMessage) -> None:
        """Queue a motion announced to the service (thread-safe); applied at the next step,
        stamped with the worker's stream time then (``motion`` None: cancel the command)."""
        with self._lock:
            self._inbox.append(message)

    def has_pending(self) -> bool:
        """Whether a pushed decision waits for the next step."""
        with self._lock:
            return any(isinstance(m, DecisionMessage) for m in self._inbox)

    def discard_pending(self) -> None:
        """Forget decisions not applied yet (a reconnect brings the current one in full).
        Commands stay: the service forwards each once."""
        with self._lock:
            kept = [m for m in self._inbox if isinstance(m, MotionCommandMessage)]
            self._inbox.clear()
            self._inbox.extend(kept)

    def note(self, text: str) -> None:
        """Add a line to the timeline (the connection's news, for example)."""
        self._log("info", text)

    def drain(self) -> list[OutMessage]:
        """Take the messages for the service produced so far (thread-safe)."""
        with self._lock:
            out = list(self._outbox)
            self._outbox.clear()
        return out

    # --- stepping ------------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.state == "shut" or self.source.done

    def step(self) -> None:
        """Apply queued decisions, then advance the source by ``step_dt`` and react to it."""
        if self.state != "ready":
            raise WorkerError(f"step() on a worker that is {self.state}; call setup() first")
        with self._lock:
            pending = list(self._inbox)
            self._inbox.clear()
        for message in pending:
            if isinstance(message, MotionCommandMessage):
                self._on_service_command(message)
            else:
                self._apply(message)
        # Times from a step count, not a running sum, so they do not drift.
        self._steps += 1
        before, until = self.t, self._steps * self.step_dt
        self.t = until
        for frame in self.source.frames(until):
            if isinstance(frame, MotionCommand):
                if self._on_command(frame, "its source"):
                    # The decision this change brings is in force before the frames after it:
                    # the step (and the worker's time) ends at the command.
                    self.t = min(max(frame.t, before), until)
                    break
            elif isinstance(frame, JointFrame):
                self._on_joints(frame)
            else:
                self._on_sensor_frame(frame)
        self._report(self.arbiter.tick(self.t), self.t)
        self._check_stale()

    def _apply(self, msg: DecisionMessage) -> None:
        if msg.decision_seq < self.decision_seq:
            return  # an old decision overtaken by a newer one: nothing to do, nothing to ack
        self.awaiting_decision = False
        target = msg.detector.name if msg.detector else None
        ctl = msg.controller.name if msg.controller else None
        # The service decided what to (de)activate (§3.3): obey the lists, decide nothing here.
        activated = msg.detector is not None and target in msg.activate
        try:
            if msg.detector is not None and activated:
                self.activate(msg.detector.name, dict(msg.detector.parameters))
            if msg.controller is not None and ctl in msg.activate:
                self._make_controller(msg.controller.name, dict(msg.controller.parameters))
        except SlipkbError as exc:
            # A decision this worker cannot run (another knowledge base, bad parameters): keep
            # what runs, say why, and acknowledge what really is active.
            self.decision_seq = msg.decision_seq
            self._log(
                "info",
                f"cannot apply decision #{msg.decision_seq}: {exc}; still running "
                f"{self.detector_name or 'no detector'} -> "
                f"{self.controller_name or 'no controller'}",
            )
            self._send(self._ack(msg.decision_seq))
            return
        # What was just activated under a name that deactivate also lists stays.
        running = (self.detector_name or "", self.controller_name or "")
        if running[0] in msg.deactivate and not activated:
            self.deactivate()
        if running[1] in msg.deactivate and ctl not in msg.activate:
            self.controller = None
            self.controller_name = None
            self.controller_parameters = None
        if (target, ctl) != (self.detector_name, self.controller_name):
            # The service believes the worker runs what it does not: the ack tells it.
            self._log(
                "info",
                f"decision #{msg.decision_seq} names {target or 'no detector'} -> "
                f"{ctl or 'no controller'} without asking to activate what differs; running "
                f"{self.detector_name or 'no detector'} -> "
                f"{self.controller_name or 'no controller'} (the ack says so)",
            )
        self.decision_seq = msg.decision_seq
        self.task = msg.task
        self.last_reason = msg.reason
        self.source.set_task(msg.task)
        self._log(
            "decision",
            f"decision #{msg.decision_seq} [{msg.motion}/{msg.task}]: {target or 'no detector'} -> "
            f"{ctl or 'no controller'}"
            + ("" if activated or target is None else " (kept active)")
            + f" - {msg.reason}",
            {
                "decision_seq": msg.decision_seq,
                "detector": target,
                "controller": ctl,
                "activated": activated,
                "reason": msg.reason,
                "task": msg.task,
                "motion": msg.motion,
            },
        )
        self._send(self._ack(msg.decision_seq))

    def _ack(self, decision_seq: int) -> Ack:
        """What runs now, names and parameters, so the service's view of it is exact."""
        return Ack(
            decision_seq=decision_seq,
            detector=self.detector_name,
            controller=self.controller_name,
            detector_parameters=_thaw(self.detector_parameters) if self.detector_name else None,
            controller_parameters=(
                _thaw(self.controller_parameters) if self.controller_name else None
            ),
        )

    def _make_controller(self, name: str, parameters: dict[str, Any] | None) -> None:
        kb_ctl = next((c for c in self.kb.controllers if c.name == name), None)
        if kb_ctl is None:
            known = ", ".join(sorted(c.name for c in self.kb.controllers))
            raise WorkerError(
                f"decision names controller {name!r}, which is not in this worker's knowledge "
                f"base; known: {known}"
            )
        params = _freeze(parameters) if parameters is not None else None
        self.controller = make_controller(kb_ctl, parameters=params, threshold=self._threshold)
        self.controller.reset(self.grip)
        self.controller_name = name
        self.controller_parameters = dict(self.controller.parameters)

    def _on_joints(self, frame: JointFrame) -> None:
        if self._monitor is None:
            return
        try:
            estimate = self._monitor.update(frame.t, frame.velocity, frame.names)
        except SignalError as exc:
            raise WorkerError(
                f"{self.source.spec}: joint state at t={frame.t:.3f} s: {exc}. The motion "
                "monitor classifies the joints of the knowledge base's conceptual space; a "
                "recording of another robot needs a knowledge base (--kb) with its joints"
            ) from exc
        self._monitor_confidence = float(min(max(estimate.confidence, 0.0), 1.0))
        self._report(self.arbiter.observe(frame.t, estimate.concept), frame.t)

    # --- motion commands -----------------------------------------------------------------------

    def _on_service_command(self, message: MotionCommandMessage) -> None:
        """A command the service forwarded, on the worker's clock: now."""
        if message.motion is None:
            self._log("info", f"command cancelled by {message.source}")
            self._report(self.arbiter.cancel(self.t, f"cancelled by {message.source}"), self.t)
            return
        assert message.duration is not None  # the message's own check: both or neither
        self._on_command(
            MotionCommand(self.t, message.motion, message.duration, message.source),
            "the service",
        )

    def _on_command(self, command: MotionCommand, via: str) -> bool:
        """Give ``command`` to the arbiter; whether the fused motion changed."""
        known = {m.name for m in self.kb.motion_contexts}
        if command.motion not in known:
            self._log(
                "info",
                f"ignored a command of motion {command.motion!r} from {command.source} (via "
                f"{via}): not a motion context of this worker's knowledge base; known: "
                f"{', '.join(sorted(known))}",
            )
            return False
        fused = self.arbiter.command(command)
        if fused.command is command:  # a new command, not one repeated to extend it
            self._log(
                "info",
                f"command {command.motion} from {command.source} for {command.duration:g} s "
                f"(via {via}, t={command.t:.3f} s)",
                {"motion": command.motion, "source": command.source,
                 "duration": command.duration},
                t=command.t,
            )
        return self._report(fused, command.t)

    def _report(self, fused: Arbitration, t: float) -> bool:
        """Send the fused context if it, its source or the command's state changed; whether
        the motion changed (a decision should follow)."""
        cmd = fused.command
        key = (fused.motion, fused.source, (cmd.t, cmd.motion, cmd.source) if cmd else None,
               fused.state)
        if key == self._reported or fused.motion is None:
            return False
        old_motion, _, old_cmd, old_state = self._reported
        self._reported = key
        if fused.state == "contradicted" and (old_state != "contradicted" or old_cmd != key[2]):
            assert cmd is not None
            self._log(
                "info",
                f"command {cmd.motion} from {cmd.source} contradicted: {one_line(fused.note)}",
                {"motion": cmd.motion, "source": cmd.source, "state": fused.state},
                t=t,
            )
        if fused.state == "confirmed" and old_state == "pending" and cmd is not None:
            self._log(
                "info",
                f"command {cmd.motion} from {cmd.source} confirmed by the monitor",
                {"motion": cmd.motion, "source": cmd.source, "state": fused.state},
                t=t,
            )
        changed = fused.motion != old_motion
        self.motion = fused.motion
        self.confidence = 1.0 if fused.source == "command" else self._monitor_confidence
        note = one_line(fused.note)
        if changed:
            self._log(
                "motion",
                f"motion context -> {self.motion} (from the {fused.source}, confidence "
                f"{self.confidence:.2f}; {note})",
                {"motion": self.motion, "confidence": self.confidence,
                 "source": fused.source, "note": note, "state": fused.state},
                t=t,
            )
        self._send(
            MotionChange(
                motion=self.motion,
                confidence=self.confidence,
                t=max(t, 0.0),
                source=fused.source,
                note=note,
                command=_command_info(fused),
            )
        )
        if changed:
            self.awaiting_decision = True
        return changed

    def _on_sensor_frame(self, frame: WrenchSample | TactileFrame) -> None:
        sensor = SENSOR_OF_FRAME[type(frame)]
        self._last_seen[sensor] = frame.t
        watch = self._health.get(sensor)
        values = frame.force if isinstance(frame, WrenchSample) else frame.pads
        if watch is not None and watch.feed(frame.t, values).state == "nan":
            return
        if self.detector is None:
            return
        out = self.detector.feed(frame)
        if out is None:
            return
        self._on_output(out)

    def _on_output(self, out: SlipOutput) -> None:
        name = self.detector_name or ""
        if out.event is not None:
            self._log("slip", f"slip {out.event.kind} ({name}, value {out.event.value:.3g})")
            self._send(
                SlipMessage(detector=name, kind=out.event.kind, value=out.event.value, t=out.t,
                            across_gap=out.event.across_gap,
                            gap_seconds=out.event.gap_seconds, gap_frames=out.event.gap_frames)
            )
        if self.controller is not None and out.available:
            # A discrete detector gives its state; a continuous one its value.
            event = out.state if out.state != "none" else None
            slip: float | str | None = event if self._discrete else out.value
            command = self.controller.step(out.t, slip)
            self._grip(out.t, command)
        self.samples.append(
            Sample(out.t, name, out.value, self._signal_threshold, out.state, self.grip)
        )
        if out.available:
            signal = self._signal.add(out.t, name, out.value, self._signal_threshold)
            if signal is not None:
                self._send(signal)

    def _grip(self, t: float, command: GripCommand) -> None:
        self.grip = command.grip
        self.source.set_grip(command.grip)
        action = command.action
        if action == self._last_action:
            self._pending_action = None
            return
        # Tighten and release are news at once; a relax or keep only once it lasted a while,
        # so a grip that tightens frame by frame does not flood the timeline.
        if action not in ("tighten", "release"):
            if action != self._pending_action:
                self._pending_action, self._pending_since = action, t
                return
            if t - self._pending_since < ACTION_SETTLE:
                return
        self._pending_action = None
        self._last_action = action
        self._log(
            "action",
            f"{self.controller_name}: {action} (grip {command.grip:.2f})",
            {"action": action, "grip": command.grip, "controller": self.controller_name},
        )
        self._send(
            ControllerAction(
                controller=self.controller_name or "", action=action, grip=command.grip, t=t
            )
        )

    def _check_stale(self) -> None:
        reasons: dict[str, str] = {}
        states: dict[str, str] = {}
        for sensor, seen in self._last_seen.items():
            if self.t - seen > self.stale_after:
                states[sensor] = "stopped"
                reasons[sensor] = f"{sensor}: no frame for {self.stale_after:g} s"
                continue
            watch = self._health.get(sensor)
            # A stream with no frame yet is the stale rule's (it starts as available).
            if watch is not None and watch.health.state not in ("healthy", "no_data"):
                states[sensor] = watch.health.state
                reasons[sensor] = watch.health.reason[:MAX_REASON_LENGTH]
        available = tuple(sorted(s for s in self._last_seen if s not in states))
        if available == self._available and states == self._sick_states:
            return
        lost = sorted(set(self._available) - set(available))
        back = sorted(set(available) - set(self._available))
        changed = sorted(
            s for s in states if s not in lost and self._sick_states.get(s) != states[s]
        )
        self._available = available
        self._sick_states = states
        self._unhealthy = reasons
        text = "; ".join(
            [
                f"{s} stopped (no frame for {self.stale_after:g} s)"
                if states[s] == "stopped"
                else f"{s} not healthy: {reasons[s]}"
                for s in [*lost, *changed]
            ]
            + [f"{s} back" for s in back]
        )
        self._log(
            "sensors",
            f"sensors: {text}; available: {', '.join(available) or 'none'}",
            {"sensors": list(available), "unhealthy": dict(reasons)},
        )
        self._send(SensorsChange(sensors=list(available), t=self.t, unhealthy=reasons or None))
        if lost or back:
            self.awaiting_decision = True

    @property
    def sensors(self) -> tuple[str, ...]:
        """The detector sensors currently delivering healthy frames."""
        return self._available

    @property
    def unhealthy(self) -> dict[str, str]:
        """Why each detector sensor left out of :attr:`sensors` is (sensor -> reason)."""
        return dict(self._unhealthy)

    # --- helpers -------------------------------------------------------------------------------

    def _send(self, message: OutMessage) -> None:
        with self._lock:
            self._outbox.append(message)

    def _log(
        self, kind: Any, text: str, data: dict[str, Any] | None = None, t: float | None = None
    ) -> None:
        entry = TimelineEntry(self.t if t is None else t, kind, text, data or {})
        self.timeline.append(entry)
        if self.on_entry is not None:
            self.on_entry(entry)


def _command_info(fused: Arbitration) -> CommandInfo | None:
    """The arbiter's command as the protocol carries it (times and duration in its ranges)."""
    cmd = fused.command
    if cmd is None or fused.state == "none":
        return None
    return CommandInfo(
        motion=cmd.motion,
        duration=min(max(cmd.duration, 1e-6), MAX_COMMAND_SECONDS),
        source=cmd.source,
        t=max(cmd.t, 0.0),
        state=fused.state,
    )


def _freeze(parameters: dict[str, Any]) -> dict[str, ParameterValue]:
    """JSON lists (as pushed over the wire) back to the tuples the knowledge base uses."""

    def conv(value: Any) -> Any:
        if isinstance(value, list):
            return tuple(conv(v) for v in value)
        return value

    return {key: conv(value) for key, value in parameters.items()}


def _thaw(parameters: dict[str, Any] | None) -> dict[str, Any] | None:
    """The parameters as JSON values (tuples as lists), the form the wire carries them in."""
    if parameters is None:
        return None

    def conv(value: Any) -> Any:
        if isinstance(value, tuple | list):
            return [conv(v) for v in value]
        return value

    return {key: conv(value) for key, value in parameters.items()}


def run_offline(
    worker: Worker, decisions: Iterable[DecisionMessage] = (), max_steps: int = 100_000
) -> None:
    """Step a worker to the end of its source without a service (for scripts and tests)."""
    for decision in decisions:
        worker.push(decision)
    steps = 0
    while not worker.done and steps < max_steps:
        worker.step()
        worker.drain()
        steps += 1
    if steps >= max_steps and not worker.done:
        raise WorkerError(f"source {worker.source.spec} did not end within {max_steps} steps")
