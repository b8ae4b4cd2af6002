"""A closed-loop simulated world for ``sim:SCRIPT`` sources: a gripper, an object, a person.

**This world is simulated.** It is not the paper's robot; it closes the loop so that a grasp
controller's command changes what the sensors see next. Physics (SI units, one axis: the slip
axis of the grasp, positive = up along the object):

* Grip force ``F`` (total normal force) follows the command ``g`` (0..1) with a first-order
  lag: ``dF/dt = (g * max_grip_force - F) / tau_grip``. Friction can hold ``F_max = mu * F``
  (Coulomb; the object's ``mu`` and mass ``m`` are the simulator's, default the Sprite bottle).
* Load on the object along the axis (everything but friction, ``g0`` = 9.81 m/s^2):
  ``L = -m * (g0 + a_s) + P``, where ``a_s`` is the hand's acceleration along the axis (the
  base rolling over a door sill or cable: a half-sine pulse of ``bump`` m/s^2 lasting
  ``bump_duration`` s at each of the phase's ``bumps`` times) and ``P`` the person's pull (a
  ramp of ``pull_rate`` N/s up to ``pull_max`` N in a hand-over). Until the lift the table
  carries the object; the lift hands its weight to the grasp over ``lift_transfer`` s.
* Slip when ``|L| > F_max``: the object moves against the hand at
  ``v = (|L| - F_max) / damping * sign(L)`` (a viscous contact, m/s), otherwise it sticks.
  The displacement ``x`` integrates ``v``; ``|x| > max_slip`` (the patch leaves the pads) drops
  the object. So a tighter grip stops a slip and a release lets the object go.
* Releasing (grip force below ``release_force``) while the person holds the object is a
  **hand-over**; otherwise, with the table gone, the object is **dropped**. An object pulled
  out of the hand (``x > max_slip``) by the person is handed over if the hand had been
  commanded open (grip <= 0.05), else **pulled_out** (the hand fought the person).
* Wrench (sensor frame, 50 Hz): the force the object and hand put on the wrist:
  along the axis ``T - m_hand * (g0 + a_s)`` where ``T = clip(L, -F_max, F_max)`` is what the
  contact transmits; across it the base's inertia ``-(m + m_hand) * a_base``; rotated into the
  sensor frame with the force detector's ``grasp_rotation``/``direction`` so that the detector
  of the knowledge base reads the slip axis as stated there; Gaussian noise ``force_noise``.
* Tactile (30 Hz, raw 12-bit): the simulator's contact model
  (:func:`slipkb.detectors.sim.simulator.render_contact` and ``pressure_to_raw``: Hertz strip,
  the object's surface relief, DSA gain, noise and dead band) on the pads the grasp uses, with
  the grip force shared as the grasp says; the relief travels with the slip ``x`` (one cell is
  3.4 mm) and the elastomer shears with the pad's share of the transmitted load (0.15 cell/N).
  While the object slides, it also drags the contact patch along by ``drag`` of its travel
  (the fingertip's tangential compliance, at most ``max_drag`` cells), which springs back
  with time constant ``drag_tau`` once the object sticks again. (Without this the patch of a
  long strip contact barely moves and the tactile detector could not see a slip at all.)
* Joint states (50 Hz, the 17 joints of the motion monitor): velocities of the robot's motion
  plan (hand closing/opening, arm lift, base forward/backward, all still when holding) with
  smooth ramps, plus noise; positions integrate velocities.
* Commands: at the start of each of the robot's own motion phases the world yields the
  :class:`~slipkb.detectors.algorithms.arbiter.MotionCommand` its controller would send, with
  the phase's planned duration (:data:`COMMANDS`), before the phase's first physics step: the
  command comes before the joints move. A ``stall`` fault (``stall=move_base@T0[-T1]``) sends
  the command but the body does not follow (no joint motion, no bumps) while it lasts.

A script is a list of phases; a phase may wait for the planner's task (``gate``), so the
robot does what its task says and the order of events stays real when the world runs faster
than real time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.frames import Frame, JointFrame, TactileFrame, WrenchSample
from slipkb.detectors.algorithms.params import IDENTITY, SDH2_PADS
from slipkb.detectors.sim.simulator import (
    CELL_PITCH_MM,
    COMMANDED_BY,
    GRASPS,
    GRAVITY,
    JOINT_NAMES,
    OBJECTS,
    pressure_to_raw,
    render_contact,
    surface_profile,
)
from slipkb.ontology.errors import WorldError

__all__ = ["JOINT_NAMES", "Phase", "World", "WorldConfig"]


WRENCH_RATE = 50.0
JOINT_RATE = 50.0
TACTILE_RATE = 30.0
PHYSICS_DT = 0.002

Motion = Literal[
    "hold", "grasp", "release", "lift", "lower", "move_base_forward", "move_base_backward"
]
Outcome = Literal["not_grasped", "held", "dropped", "handed_over", "placed", "pulled_out"]

#: Joint velocities of each motion of the plan (rad/s, m/s): what the robot's joints do.
MOTION_VELOCITIES: dict[str, dict[str, float]] = {
    "hold": {},
    "grasp": {
        "sdh_thumb_2_joint": 0.45,
        "sdh_thumb_3_joint": 0.35,
        "sdh_finger_12_joint": 0.45,
        "sdh_finger_13_joint": 0.35,
        "sdh_finger_22_joint": 0.45,
        "sdh_finger_23_joint": 0.35,
    },
    "lift": {"arm_2_joint": 0.25, "arm_4_joint": 0.35, "arm_6_joint": -0.05},
    "lower": {"arm_2_joint": -0.25, "arm_4_joint": -0.35, "arm_6_joint": 0.05},
    "move_base_forward": {"base_x": 0.22},
    "move_base_backward": {"base_x": -0.22},
}
MOTION_VELOCITIES["release"] = {k: -v for k, v in MOTION_VELOCITIES["grasp"].items()}

#: The robot's own motions: the motion context (the knowledge base's) and the controller that
#: commands it (the simulator's :data:`COMMANDED_BY`; the arm's is the COB3's arm_controller).
COMMANDS: dict[str, tuple[str, str]] = {
    "grasp": ("grasp", COMMANDED_BY["grasp"]),
    "release": ("release", COMMANDED_BY["release"]),
    "lift": ("move_arm", "arm_controller"),
    "lower": ("move_arm", "arm_controller"),
    "move_base_forward": ("move_base", COMMANDED_BY["move_base"]),
    "move_base_backward": ("move_base", COMMANDED_BY["move_base"]),
}


_OUTCOME_TEXT = {
    "handed_over": "the person has the object: handed over",
    "dropped": "the object falls: DROPPED",
    "pulled_out": "the person pulled the object out of a hand that did not let go",
}



@dataclass(frozen=True)
class Phase:
    """One step of a world's script.

    Attributes:
        name: what the robot is doing (shown in logs).
        motion: the joint motion of the plan (a key of :data:`MOTION_VELOCITIES`).
        duration: seconds (``math.inf``: until the world is stopped).
        gate: the phase starts only once the planner's task is this (None: at once).
        grasp: the hand closes on the object in this phase (contact from 60 % of it).
        lift: the table stops carrying the object at the start of this phase.
        pull: the person holds the object and pulls up during this phase.
        bumps: times (s from the phase's start) at which the base rolls over a bump.
    """

    name: str
    motion: Motion = "hold"
    duration: float = 1.0
    gate: str | None = None
    grasp: bool = False
    lift: bool = False
    pull: bool = False
    bumps: tuple[float, ...] = ()


@dataclass(frozen=True)
class WorldConfig:
    """The world's physical constants (defaults: a 0.4 kg bottle in the SDH-2)."""

    object_name: str = "sprite_bottle"
    grasp_name: str = "three_finger"
    hand_mass: float = 1.2
    max_grip_force: float = 40.0
    tau_grip: float = 0.05
    damping: float = 10.0
    max_slip: float = 0.025
    release_force: float = 0.5
    bump: float = 9.0
    bump_duration: float = 0.12
    lift_transfer: float = 0.4
    ramp: float = 0.15
    pull_rate: float = 8.0
    pull_max: float = 20.0
    force_noise: float = 0.15
    drag: float = 0.5
    max_drag: float = 1.0
    drag_tau: float = 0.1
    joint_noise: float = 0.002
    slip_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    grasp_rotation: tuple[tuple[float, float, float], ...] = IDENTITY


# --- scripts ------------------------------------------------------------------------------------


def _pick(gate: str | None) -> list[Phase]:
    return [
        Phase("wait", "hold", 0.3),
        Phase("grasp", "grasp", 0.8, gate=gate, grasp=True),
        Phase("lift", "lift", 1.0, lift=True),
        Phase("hold", "hold", 0.6),
    ]


def _drive(gate: str | None) -> list[Phase]:
    return [
        Phase("drive forward", "move_base_forward", 1.6, gate=gate, bumps=(0.5, 1.1)),
        Phase("drive back", "move_base_backward", 1.6, bumps=(0.5, 1.1)),
        Phase("stop", "hold", 0.8),
    ]


SCRIPTS: dict[str, tuple[str, list[Phase]]] = {
    "hand_over": (
        "pick (planner task pick) -> carry while the base drives over a bumpy floor (task "
        "carry) -> hold and hand over to a person who pulls the object up (task hand_over)",
        [
            *_pick("pick"),
            *_drive("carry"),
            Phase("hand over", "hold", 4.0, gate="hand_over", pull=True),
            Phase("done", "hold", 0.6),
        ],
    ),
    "carry": (
        "grasp, lift, drive forward and back twice over a bumpy floor, hold (no planner needed)",
        [*_pick(None), *_drive(None), *_drive(None), Phase("hold", "hold", 1.0)],
    ),
    "hold": (
        "grasp, lift, then hold the object still until stopped (no planner needed)",
        [*_pick(None), Phase("hold", "hold", math.inf)],
    ),
    "drop": (
        "grasp, lift, then open the hand with nobody there: the object falls",
        [*_pick(None), Phase("open", "release", 0.8, pull=False), Phase("hold", "hold", 0.5)],
    ),
}
#: Spellings of earlier versions that users typed (``sim:handover``), kept as aliases.
SCRIPT_ALIASES = {"handover": "hand_over"}


#: What can go wrong with a simulated sensor stream from ``start`` to ``end``: ``stop`` (no
#: frames), ``dead`` (frames of zeros: an unplugged sensor's driver), ``frozen`` (the last
#: frame before ``start`` again and again: a hung driver).
FAULT_KINDS = ("stop", "dead", "frozen")
#: What can go wrong with a commanded motion: ``stall`` (the command is sent, the body does
#: not move: brakes on, a drive fault), for these motion contexts. A stalled arm or hand would
#: contradict the script's contact physics (an object lifted by an arm that stays put).
STALL_KIND = "stall"
STALLABLE = ("move_base",)


@dataclass(frozen=True)
class SensorStop:
    """A sensor stream that goes wrong (``kind``, :data:`FAULT_KINDS`) at ``start`` s and
    (optionally) comes back at ``end``."""

    sensor: str
    start: float
    end: float = math.inf
    kind: str = "stop"


@dataclass(frozen=True)
class Stall:
    """The body does not follow commands of ``motion`` from ``start`` s (to ``end``)."""

    motion: str
    start: float
    end: float = math.inf


def parse_script(spec: str) -> tuple[str, tuple[SensorStop | Stall, ...]]:
    """Read ``NAME[?KIND=WHAT@T0[-T1][,WHAT@T0[-T1]][&KIND=...]]``, KIND one of
    ``stop``, ``dead``, ``frozen`` (:data:`FAULT_KINDS`; WHAT a sensor) or ``stall`` (WHAT a
    motion of :data:`STALLABLE`).

    Raises:
        WorldError: unknown script, sensor, motion or a malformed option (says what is valid).
    """
    name, _, query = spec.partition("?")
    name = SCRIPT_ALIASES.get(name, name)
    if name not in SCRIPTS:
        raise WorldError(f"unknown script {name!r}; valid: {', '.join(sorted(SCRIPTS))}")
    stops: list[SensorStop | Stall] = []
    for option in filter(None, query.split("&")):
        key, _, value = option.partition("=")
        if key not in (*FAULT_KINDS, STALL_KIND):
            raise WorldError(
                f"script option {key!r} unknown; valid: stop=SENSOR@T0[-T1], "
                "dead=SENSOR@T0[-T1], frozen=SENSOR@T0[-T1], stall=MOTION@T0[-T1]"
            )
        for item in value.split(","):
            sensor, _, times = item.partition("@")
            if key == STALL_KIND and sensor not in STALLABLE:
                raise WorldError(
                    f"{key}={item!r}: motion {sensor!r} cannot stall; valid: "
                    f"{', '.join(STALLABLE)}"
                )
            if key != STALL_KIND and sensor not in ("wrench_sensor", "tactile_sensor"):
                raise WorldError(
                    f"{key}={item!r}: sensor {sensor!r} unknown; valid: tactile_sensor, "
                    "wrench_sensor"
                )
            start_s, _, end_s = times.partition("-")
            try:
                start = float(start_s)
                end = float(end_s) if end_s else math.inf
            except ValueError:
                raise WorldError(
                    f"{key}={item!r}: times must be seconds, e.g. wrench_sensor@2.5 or "
                    "wrench_sensor@2.5-6"
                ) from None
            if not 0 <= start < end:
                raise WorldError(f"{key}={item!r}: need 0 <= start < end")
            if key == STALL_KIND:
                stops.append(Stall(sensor, start, end))
            else:
                stops.append(SensorStop(sensor, start, end, key))
    return name, tuple(stops)


# --- the world ----------------------------------------------------------------------------------


@dataclass
class WorldState:
    """What the world is now (read by tests, the worker's log and the demo's summary)."""

    t: float = 0.0
    phase: str = ""
    grip_command: float = 0.0
    grip_force: float = 0.0
    contact: bool = False
    supported: bool = True
    support: float = 1.0  # share of the weight the table still carries
    person_holding: bool = False
    pull: float = 0.0
    load: float = 0.0
    slip_velocity: float = 0.0
    displacement: float = 0.0
    drag: float = 0.0  # cells the contact patch is dragged along the axis (+ up)
    outcome: Outcome = "not_grasped"
    max_slip_speed: float = 0.0
    slipped_time: float = 0.0
    history: list[tuple[float, str]] = field(default_factory=list)
    #: ``(start s, end s, mm)`` of every slip (+ up), for summaries and scoring detections.
    slips: list[tuple[float, float, float]] = field(default_factory=list)
    #: ``(t, displacement m, grip force N, load N)`` at the joint-state rate, for plots.
    trace: list[tuple[float, float, float, float]] = field(default_factory=list)


class World:
    """The closed loop's plant: advance it with :meth:`advance`, command it with :meth:`set_grip`.

    Args:
        script: a name of :data:`SCRIPTS`, optionally ``?stop=SENSOR@T0[-T1]``.
        config: physical constants.
        seed: the noise generator's seed (the same seed gives the same frames).
    """

    def __init__(
        self, script: str = "hand_over", *, config: WorldConfig | None = None, seed: int = 0
    ) -> None:
        self.script, faults = parse_script(script)
        self.stops = tuple(f for f in faults if isinstance(f, SensorStop))
        self.stalls = tuple(f for f in faults if isinstance(f, Stall))
        #: Frames made but not yet taken (a consumer may stop taking in the middle of a step).
        self._ready: deque[Frame] = deque()
        #: The last frame each sensor sent before a fault (what a frozen stream repeats).
        self._last_good: dict[str, WrenchSample | TactileFrame] = {}
        self.description, phases = SCRIPTS[self.script]
        self.phases: Sequence[Phase] = tuple(phases)
        self.config = config or WorldConfig()
        self._rng = np.random.default_rng(seed)
        self.state = WorldState()
        self.task: str | None = None
        self._phase_index = 0
        self._phase_start: float | None = None  # None: waiting for its gate
        self._velocity = np.zeros(len(JOINT_NAMES))
        self._position = np.zeros(len(JOINT_NAMES))
        self._base_velocity = 0.0
        self._base_accel = 0.0
        self._bump_accel = 0.0
        self._next = {"joints": 0.0, "wrench": 0.0, "tactile": 0.0}
        self._seq = {"wrench": 0, "tactile": 0}
        rot = np.asarray(self.config.grasp_rotation, dtype=np.float64)
        axis = np.asarray(self.config.slip_axis, dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        # An orthonormal grasp frame whose first vector is the slip axis; the sensor sees
        # grasp-frame vectors through R^T (eq. 1 maps sensor -> grasp with R).
        across = np.cross(axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(across) < 1e-6:
            across = np.cross(axis, [0.0, 1.0, 0.0])
        across = across / np.linalg.norm(across)
        self._axis_sensor = rot.T @ axis
        self._across_sensor = rot.T @ across
        self._pads = tuple((r, c) for _, r, c in SDH2_PADS)
        if self.config.object_name not in OBJECTS:
            raise WorldError(
                f"unknown object {self.config.object_name!r}; valid: {', '.join(sorted(OBJECTS))}"
            )
        if self.config.grasp_name not in GRASPS:
            raise WorldError(
                f"unknown grasp {self.config.grasp_name!r}; valid: {', '.join(sorted(GRASPS))}"
            )
        self.object = OBJECTS[self.config.object_name]
        self.grasp = GRASPS[self.config.grasp_name]
        self._profile = surface_profile(self._rng)
        self._slip_from = 0.0
        self._slip_start = 0.0
        #: Called with ``(t, text)`` for everything that happens in the world.
        self.on_event: Callable[[float, str], None] | None = None
        #: When the physics step now running began (a phase starting in it starts then).
        self._step_from = 0.0
        self._enter_phase(0)

    # --- commands ------------------------------------------------------------------------------

    def set_grip(self, grip: float) -> None:
        """The gripper's command, 0 (open) .. 1 (full force)."""
        self.state.grip_command = min(max(float(grip), 0.0), 1.0)

    def set_task(self, task: str | None) -> None:
        """The planner's task as the robot knows it (opens a phase gated on it)."""
        self.task = task

    # --- reading -------------------------------------------------------------------------------

    @property
    def phase(self) -> Phase | None:
        return self.phases[self._phase_index] if self._phase_index < len(self.phases) else None

    @property
    def done(self) -> bool:
        """Every phase of the script has run."""
        return self._phase_index >= len(self.phases)

    @property
    def waiting_for(self) -> str | None:
        """The task the current phase waits for, if it waits."""
        phase = self.phase
        return phase.gate if phase is not None and self._phase_start is None else None

    def sensor_stopped(self, sensor: str, t: float) -> bool:
        return self.sensor_fault(sensor, t) == "stop"

    def sensor_fault(self, sensor: str, t: float) -> str | None:
        """What is wrong with ``sensor``'s stream at ``t`` (:data:`FAULT_KINDS`), if anything."""
        return next(
            (s.kind for s in self.stops if s.sensor == sensor and s.start <= t < s.end), None
        )

    # --- simulation ----------------------------------------------------------------------------

    def stalled(self, motion: str, t: float) -> bool:
        """Whether the body does not follow a command of ``motion`` at ``t`` (``stall=``)."""
        return any(s.motion == motion and s.start <= t < s.end for s in self.stalls)

    def advance(self, until: float) -> Iterator[Frame]:
        """Integrate the physics up to ``until`` s and yield the frames due, in time order.

        A caller may stop taking frames early: what it did not take, and the physics after
        it, come with the next call."""
        while True:
            while self._ready:
                yield self._ready.popleft()
            if self.state.t + PHYSICS_DT > until + 1e-12:
                return
            self._tick(PHYSICS_DT)
            self._ready.extend(self._render())

    def _enter_phase(self, index: int) -> None:
        self._phase_index = index
        phase = self.phase
        if phase is None:
            return
        self._phase_start = None if phase.gate and phase.gate != self.task else self.state.t
        if self._phase_start is not None:
            self._start(phase)

    def _start(self, phase: Phase) -> None:
        self.state.phase = phase.name
        self._event(f"robot: {phase.name}")
        commanded = COMMANDS.get(phase.motion)
        if commanded is not None and math.isfinite(phase.duration):
            # Sent as the phase starts, before its first physics step moves a joint.
            motion, controller = commanded
            self._ready.append(MotionCommand(self._step_from, motion, phase.duration, controller))
            if self.stalled(motion, self.state.t):
                self._event(f"{controller}: commanded {motion}, but the body does not move")
        if phase.lift and self.state.contact:
            self.state.supported = False
        if phase.pull and self.state.outcome == "held":
            self.state.person_holding = True
            self._event("a person takes hold of the object and pulls it up")

    def _tick(self, dt: float) -> None:
        s, cfg = self.state, self.config
        self._step_from = s.t
        s.t += dt
        phase = self.phase
        if phase is not None and self._phase_start is None and phase.gate == self.task:
            self._phase_start = s.t
            self._start(phase)
        started = phase is not None and self._phase_start is not None
        if started and s.t - self._phase_start >= phase.duration:  # type: ignore[operator,union-attr]
            self._enter_phase(self._phase_index + 1)
            phase = self.phase
        active = phase if phase is not None and self._phase_start is not None else None
        elapsed = s.t - self._phase_start if self._phase_start is not None else 0.0
        commanded = COMMANDS.get(active.motion) if active is not None else None
        # A stalled body: the phase runs its time, its joints and the base stay put.
        moving = None if commanded and self.stalled(commanded[0], s.t) else active
        self._move_joints(moving, elapsed, dt)
        # Grasp: the fingers reach the object at 60 % of the grasp phase.
        closing = active is not None and active.grasp and elapsed >= 0.6 * active.duration
        if closing and not s.contact and s.outcome == "not_grasped":
            s.contact, s.outcome = True, "held"
        target = s.grip_command * cfg.max_grip_force if s.contact else 0.0
        s.grip_force += (target - s.grip_force) * min(1.0, dt / cfg.tau_grip)
        if active is not None and active.pull and s.person_holding:
            s.pull = min(cfg.pull_max, s.pull + cfg.pull_rate * dt)
        self._bump_accel = 0.0
        if moving is not None:
            for at in moving.bumps:
                x = (elapsed - at) / cfg.bump_duration
                if 0.0 <= x <= 1.0:
                    self._bump_accel += cfg.bump * math.sin(math.pi * x)
        if not s.supported and s.support > 0.0:
            s.support = max(0.0, s.support - dt / cfg.lift_transfer)
        self._contact_physics(dt)

    def _move_joints(self, phase: Phase | None, elapsed: float, dt: float) -> None:
        cfg = self.config
        target = np.zeros(len(JOINT_NAMES))
        if phase is not None:
            for name, value in MOTION_VELOCITIES[phase.motion].items():
                target[JOINT_NAMES.index(name)] = value
            # Ramp down before the phase ends, so velocities (and the base) are smooth.
            remaining = phase.duration - elapsed
            if remaining < cfg.ramp:
                target *= max(remaining, 0.0) / cfg.ramp
        old_base = self._velocity[JOINT_NAMES.index("base_x")]
        # First-order lag: joints reach a new velocity in about one ramp time.
        self._velocity += (target - self._velocity) * min(1.0, 2.0 * dt / cfg.ramp)
        self._position += self._velocity * dt
        self._base_velocity = float(self._velocity[JOINT_NAMES.index("base_x")])
        self._base_accel = (self._base_velocity - old_base) / dt

    def _contact_physics(self, dt: float) -> None:
        s, cfg = self.state, self.config
        if s.outcome != "held":
            s.load = 0.0
            s.slip_velocity = 0.0
            s.pull = 0.0 if s.outcome != "handed_over" else s.pull
            return
        capacity = self.object.friction * s.grip_force
        pull = s.pull if s.person_holding else 0.0
        weight = self.object.mass_kg * (GRAVITY + self._bump_accel)
        s.load = -(1.0 - s.support) * weight + pull
        if s.grip_force < cfg.release_force and s.support < 1.0:
            # The hand has let go.
            s.outcome = "handed_over" if s.person_holding else "dropped"
            s.contact = False
            self._event(_OUTCOME_TEXT[s.outcome])
            return
        excess = abs(s.load) - capacity
        was_slipping = s.slip_velocity != 0.0
        s.slip_velocity = math.copysign(excess / cfg.damping, s.load) if excess > 0 else 0.0
        if s.slip_velocity and not was_slipping:
            self._slip_from, self._slip_start = s.displacement, s.t
            way = "up" if s.slip_velocity > 0 else "down"
            self._event(
                f"the object starts to slip {way} (load {abs(s.load):.1f} N > friction "
                f"{capacity:.1f} N)"
            )
        elif was_slipping and not s.slip_velocity:
            moved = 1000.0 * (s.displacement - self._slip_from)
            s.slips.append((self._slip_start, s.t, moved))
            self._event(f"the object sticks again after {abs(moved):.1f} mm")
        s.displacement += s.slip_velocity * dt
        if s.slip_velocity:
            s.drag += cfg.drag * s.slip_velocity * dt * 1000.0 / CELL_PITCH_MM
            s.drag = min(max(s.drag, -cfg.max_drag), cfg.max_drag)
        else:
            s.drag -= s.drag * min(1.0, dt / cfg.drag_tau)
        if s.slip_velocity:
            s.slipped_time += dt
            s.max_slip_speed = max(s.max_slip_speed, abs(s.slip_velocity))
        if abs(s.displacement) > cfg.max_slip:
            # Out of the hand: into the person's if they hold it (a hand-over if the hand had
            # been told to let go, a tug-of-war lost otherwise), else onto the floor.
            up = s.displacement > 0
            s.slips.append((self._slip_start, s.t, 1000.0 * (s.displacement - self._slip_from)))
            if up and s.person_holding:
                s.outcome = "handed_over" if s.grip_command <= 0.05 else "pulled_out"
            else:
                s.outcome = "dropped"
            s.contact = False
            self._event(_OUTCOME_TEXT[s.outcome])

    def _event(self, text: str) -> None:
        self.state.history.append((self.state.t, text))
        if self.on_event is not None:
            self.on_event(self.state.t, text)

    # --- rendering -----------------------------------------------------------------------------

    def _render(self) -> Iterator[Frame]:
        t = self.state.t
        if t + 1e-9 >= self._next["joints"]:
            self._next["joints"] += 1.0 / JOINT_RATE
            s = self.state
            s.trace.append((t, s.displacement, s.grip_force, s.load))
            yield self._joint_frame(t)
        if t + 1e-9 >= self._next["wrench"]:
            self._next["wrench"] += 1.0 / WRENCH_RATE
            self._seq["wrench"] += 1
            fault = self.sensor_fault("wrench_sensor", t)
            if fault != "stop":
                yield self._faulty(fault, self._wrench_frame(t))
        if t + 1e-9 >= self._next["tactile"]:
            self._next["tactile"] += 1.0 / TACTILE_RATE
            self._seq["tactile"] += 1
            fault = self.sensor_fault("tactile_sensor", t)
            if fault != "stop":
                yield self._faulty(fault, self._tactile_frame(t))

    def _faulty(self, fault: str | None, frame: WrenchSample | TactileFrame) -> Frame:
        """The frame as a dead or frozen sensor would send it (time and seq stay real)."""
        sensor = "wrench_sensor" if isinstance(frame, WrenchSample) else "tactile_sensor"
        if fault is None:
            self._last_good[sensor] = frame
            return frame
        if fault == "frozen":
            good = self._last_good.setdefault(sensor, frame)
            if isinstance(good, WrenchSample):
                return WrenchSample(frame.t, frame.seq, np.array(good.force, copy=True))
            assert isinstance(good, TactileFrame)
            return TactileFrame(frame.t, frame.seq, tuple(p.copy() for p in good.pads))
        if isinstance(frame, WrenchSample):
            return WrenchSample(frame.t, frame.seq, np.zeros(3))
        return TactileFrame(frame.t, frame.seq, tuple(np.zeros_like(p) for p in frame.pads))

    def _joint_frame(self, t: float) -> JointFrame:
        noise = self._rng.normal(0.0, self.config.joint_noise, len(JOINT_NAMES))
        return JointFrame(t, self._position.copy(), self._velocity + noise, JOINT_NAMES)

    def _wrench_frame(self, t: float) -> WrenchSample:
        s, cfg = self.state, self.config
        capacity = self.object.friction * s.grip_force
        transmitted = float(np.clip(s.load, -capacity, capacity)) if s.outcome == "held" else 0.0
        along = transmitted - cfg.hand_mass * (GRAVITY + self._bump_accel)
        carried = cfg.hand_mass + (self.object.mass_kg if s.outcome == "held" else 0.0)
        across = -carried * self._base_accel
        force = along * self._axis_sensor + across * self._across_sensor
        force = force + self._rng.normal(0.0, cfg.force_noise, 3)
        return WrenchSample(t, self._seq["wrench"], force)

    def _tactile_frame(self, t: float) -> TactileFrame:
        s = self.state
        capacity = self.object.friction * s.grip_force
        transmitted = float(np.clip(s.load, -capacity, capacity)) if s.contact else 0.0
        # The object's surface moves with the slip (+ down in the simulator's pad frame).
        shift = np.array([-s.displacement * 1000.0 / CELL_PITCH_MM])
        pads = []
        for index, (rows, cols) in enumerate(self._pads):
            share = self.grasp.pad_shares[index]
            force = s.grip_force * share if s.contact else 0.0
            # The elastomer shears with this pad's share of the transmitted load.
            centre = np.array([[(rows - 1) / 2.0, 2.5 - 0.15 * share * transmitted - s.drag]])
            pressure = render_contact(
                (rows, cols),
                np.array([force]),
                centre,
                np.zeros(1),
                shift,
                self.object,
                self._profile,
                distal=index % 2 == 1,
            )
            pads.append(pressure_to_raw(pressure, self._rng)[0])
        return TactileFrame(t, self._seq["tactile"], tuple(pads))


def with_geometry(
    config: WorldConfig,
    *,
    slip_axis: Sequence[float] | None = None,
    grasp_rotation: Sequence[Sequence[float]] | None = None,
) -> WorldConfig:
    """The same world with the grasp geometry the knowledge base states for the force detector."""
    axis = tuple(float(v) for v in slip_axis) if slip_axis is not None else config.slip_axis
    rot = (
        tuple(tuple(float(v) for v in row) for row in grasp_rotation)
        if grasp_rotation is not None
        else config.grasp_rotation
    )
    return replace(config, slip_axis=axis, grasp_rotation=rot)  # type: ignore[arg-type]
