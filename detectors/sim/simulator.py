"""Seeded, labelled recordings of the paper's experiment (§2.2), generated with numpy.

Seven actions (:data:`ACTIONS`) on three objects (:data:`OBJECTS`) with two grasps
(:data:`GRASPS`), at the paper's rates: tactile 30 Hz (six SDH-2 pads, 14x6 / 13x6, raw 12-bit
counts), wrench 50 Hz (LWR4 estimate, sensor frame), joint states 50 Hz (arm 7, base 3 velocities
published as joints ``base_x``/``base_y``/``base_theta``, hand 7). Each trial is
``hold -> <action> -> hold``; the label (``std_msgs/String`` in a bag) is published when each
segment starts. The model is written down below; it is **not** tuned to reproduce the paper's
counts.

Frames and signs: the grasp frame's x axis is the object's axis pointing up (the detector's
``direction`` (1, 0, 0)), so gravity is ``-x``; the wrench is reported in the sensor frame,
``f_sensor = R^T f_grasp`` with ``R`` the detector's ``grasp_rotation`` (sensor -> grasp). On
every pad the object's axis runs along the columns (the 6-cell axis, as in the real SDH-2
recording, where contacts are strips across the pad), with "down" towards higher column index.

Physics assumed, per piece:

* **Contact patch** (:func:`render_contact`): the normal force on a pad is spread as a strip
  along the object's axis. Across the axis its width follows Hertz line contact between the
  pad's elastomer (2 MPa) and the object (``stiffness_mpa``, radius ``radius_mm``), blurred by
  the elastomer layer (1.5 mm) and by each 3.4 mm cell averaging over its area; along the axis
  a flat proximal pad sees a long strip (sigma 6 cells), a convex distal pad a short blob
  (sigma 1.6 cells). The object's surface relief (seams, ribs, print: a smooth random profile
  of relative amplitude ``texture``) modulates the pressure and travels with the object.
* **Sensor** (:func:`pressure_to_raw`): 17.8 counts per kPa (4095 at 230 kPa), Gaussian noise
  of 3 counts + 1 % of the reading on loaded cells (the real recording shows 3-6 counts), cells
  below 2 counts read 0 (unloaded cells of the real recording read exactly 0), rounded and
  clipped to 0..4095.
* **Grip**: total normal force ``N = 1.5 * max(m g / mu, 3.6 N)`` (a safety margin over
  holding the weight by friction ``mu``), shared between the pads in contact (:data:`GRASPS`).
* **grasp**: the object stands on a support (its weight is not in the hand). The hand's
  flexion joints close with a bell-shaped velocity; at 60 % of the segment the pads touch and
  the normal force rises (smoothstep) to ``N``: pressure onset, the strip widens with the load
  (Hertz) and its centre settles by 0.5-1.5 cells as the object centres; the unbalanced
  closing pushes the object: a transient reaction force of 5-30 % of ``N`` in a random
  direction.
* **release**: the object is held in the air; the grip decays exponentially (0.12 s) while
  the flexion joints open; the contact peels off towards the fingertip (0.5-1 cell); when
  friction ``mu N(t)`` no longer carries ``m g`` the object drops: its (tared) weight leaves
  the wrench as a step of ``+m g`` along the axis and the pressure vanishes.
* **move_base**: the base drives forward 20 cm and back (jerk-limited trapezoid, 0.25 m/s,
  1 m/s^2). The wrench sees ``-(m a)`` of the object plus the LWR4 estimate's error from the
  arm's own unmodelled inertia (2.5 kg effective, coupled into the grasp axes by
  :data:`BASE_COUPLING`) and rolling vibration (0.3 N rms at full speed); on the pads only a
  sub-cell shear shift (0.15 cell/N) and a 3 % load ripple: the pattern stays still.
* **rotate_ccw / rotate_cw**: a person twists the object about the grasp normal by 10-25 deg
  (ccw positive): every strip rotates about a pivot 0-1 cell from its centre, the relief turns
  with it; the wrench sees the friction torque (``mu N`` x 5 mm, about grasp z) and the
  person's imprecise forces (0.5 N rms per axis, smooth).
* **slip_down / slip_up**: a person pulls the object along the axis. Friction on the hand
  rises until break-away (static ``mu``), then the object slides with kinetic friction
  ``0.8 mu`` for 6-15 mm in 2-4 stick-slip jumps (each within 20 ms) plus creep, then rests.
  The hand feels (relative to the tared hold) ``-(mu N - m g)`` for down and ``+(mu N + m g)``
  for up. On the pads the relief translates with the object (down: towards higher columns),
  the contact patch is carried 30 % of the way (the pad's elastomer and the compliant finger
  move with the object; clipped at the pad's edge) and the elastomer shears (0.15 cell/N).
* **Wrench noise** (:func:`wrench_noise`): white 0.15 N per axis plus a slow drift (AR(1),
  0.1 N, 2 s), torque white 0.015 Nm. **Joint noise**: velocity 0.002 rad/s (arm),
  0.005 rad/s (hand), 0.003 m/s (base).
* **Timing**: tactile frames every 1/30 s with +-2 ms jitter, wrench and joints every 1/50 s;
  header sequence numbers without gaps (no dropped frames).

Trials are independent: trial ``k`` of (action, object, grasp) draws from
``numpy.random.SeedSequence([seed, action, object, grasp, k])``, so any subset of a set is
reproduced exactly and the set does not depend on the order it is generated in.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.params import ARM_JOINTS, HAND_JOINTS, SDH2_PADS
from slipkb.detectors.algorithms.streams import (
    FloatArray,
    JointStream,
    Labels,
    Recording,
    TactileStream,
    WrenchStream,
)
from slipkb.ontology.errors import SignalError

ACTIONS: tuple[str, ...] = (
    "grasp",
    "move_base",
    "release",
    "rotate_ccw",
    "rotate_cw",
    "slip_down",
    "slip_up",
)
#: Actions in which the object slips (the positives of Table 2).
SLIP_ACTIONS: tuple[str, ...] = ("slip_down", "slip_up")
#: The label of the still segments before and after an action.
HOLD = "hold"
#: Every label a simulated recording carries (``known_actions`` for the bag reader).
LABELS: tuple[str, ...] = (HOLD, *ACTIONS)

BASE_JOINTS = ("base_x", "base_y", "base_theta")
JOINT_NAMES: tuple[str, ...] = ARM_JOINTS + BASE_JOINTS + HAND_JOINTS

#: The SDH-2 pads (names and rows x cols in stream order), as the detectors' default layout.
PAD_NAMES: tuple[str, ...] = tuple(name for name, _, _ in SDH2_PADS)
PAD_SHAPES: tuple[tuple[int, int], ...] = tuple((rows, cols) for _, rows, cols in SDH2_PADS)
PAD_DISTAL: tuple[bool, ...] = (False, True, False, True, False, True)
#: DSA cell pitch of the SDH-2 pads.
CELL_PITCH_MM = 3.4
GRAVITY = 9.81
IDENTITY3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

#: How a base acceleration along base x (1 m/s^2) shows in the LWR4 wrench estimate, per kg of
#: unmodelled arm inertia, in the grasp frame (x up, y lateral, z forward): the estimate maps
#: the arm's residual joint torques through J^-T, which spreads them over all axes.
BASE_COUPLING = (0.6, 0.3, 0.7)
#: The base's forward direction in the grasp frame (the object's own inertia acts along it).
BASE_FORWARD_IN_GRASP = (0.0, 0.0, 1.0)

_PHYSICS_HZ = 200.0
_PAD_MODULUS_MPA = 2.0
_ELASTOMER_BLUR_MM = 1.5
_COUNTS_PER_KPA = 4095.0 / 230.0
_SHEAR_CELLS_PER_N = 0.15
#: Share of the object's sliding displacement by which the contact patch itself moves.
_DRAG = 0.3


@dataclass(frozen=True)
class ObjectModel:
    """A grasped object.

    Attributes:
        name: ``paper_cup``, ``pringles_can`` or ``sprite_bottle``.
        mass_kg: mass as grasped.
        radius_mm: radius of the grasped section.
        stiffness_mpa: effective elastic modulus of its wall under a finger.
        friction: static friction coefficient against the pads (kinetic = 0.8 of it).
        texture: relative amplitude of the surface relief's pressure modulation.
    """

    name: str
    mass_kg: float
    radius_mm: float
    stiffness_mpa: float
    friction: float
    texture: float

    @property
    def grip_n(self) -> float:
        """Total normal grip force: 1.5 x what friction needs to carry the weight (>= 3.6 N)."""
        return 1.5 * max(self.mass_kg * GRAVITY / self.friction, 3.6)


OBJECTS: dict[str, ObjectModel] = {
    # An empty coffee cup: light, soft thin wall, paper seam and rolled rim.
    "paper_cup": ObjectModel("paper_cup", 0.012, 40.0, 3.0, 0.5, 0.3),
    # An empty Pringles can: light, stiff cardboard tube, smooth foil print.
    "pringles_can": ObjectModel("pringles_can", 0.045, 37.5, 30.0, 0.4, 0.15),
    # A 0.5 l Sprite bottle, part full: heavy, PET wall stiffened by the liquid, ribbed.
    "sprite_bottle": ObjectModel("sprite_bottle", 0.35, 32.5, 15.0, 0.4, 0.35),
}


@dataclass(frozen=True)
class GraspModel:
    """A grasp: which pads touch the object and their share of the normal force.

    Attributes:
        name: ``three_finger`` or ``two_finger``.
        pad_shares: share of the total normal force per pad (stream order, sums to 1).
        flexion_joints: hand joints that close in this grasp.
        knuckle: the knuckle joint's position (rad) for this grasp.
        reaction_scale: how unbalanced the closing is (scales the reaction force).
    """

    name: str
    pad_shares: tuple[float, ...]
    flexion_joints: tuple[str, ...]
    knuckle: float
    reaction_scale: float


GRASPS: dict[str, GraspModel] = {
    # Thumb against fingers 1 and 2; the distal pads carry most (as in the real recording,
    # where thumb_distal and finger1_proximal read zero, contacts vary between pads).
    "three_finger": GraspModel(
        "three_finger",
        (0.15, 0.35, 0.0, 0.25, 0.0, 0.25),
        HAND_JOINTS[1:],
        0.0,
        1.0,
    ),
    # Knuckle turned 90 deg: fingers 1 and 2 opposed, the thumb stays out.
    "two_finger": GraspModel(
        "two_finger",
        (0.0, 0.0, 0.15, 0.35, 0.15, 0.35),
        HAND_JOINTS[3:],
        math.pi / 2,
        0.7,
    ),
}


@dataclass(frozen=True)
class SimulationConfig:
    """Rates, noise levels and frames of the simulation (defaults: the paper's robot).

    Attributes:
        tactile_hz: tactile frame rate.
        wrench_hz: wrench sample rate.
        joint_hz: joint-state rate.
        tactile_noise_counts: noise on loaded cells (raw counts, 1 sigma).
        tactile_noise_rel: noise proportional to the reading.
        force_noise_n: white force noise per axis (N, 1 sigma).
        force_drift_n: slow force drift per axis (N, 1 sigma of the AR(1) process).
        torque_noise_nm: white torque noise per axis (Nm).
        grasp_rotation: ``R`` of eq. 1 (sensor -> grasp), row-major.
        start_ns: absolute time of ``t = 0``.
    """

    tactile_hz: float = 30.0
    wrench_hz: float = 50.0
    joint_hz: float = 50.0
    tactile_noise_counts: float = 3.0
    tactile_noise_rel: float = 0.01
    force_noise_n: float = 0.15
    force_drift_n: float = 0.1
    torque_noise_nm: float = 0.015
    grasp_rotation: tuple[tuple[float, ...], ...] = IDENTITY3
    start_ns: int = 1_700_000_000_000_000_000

    def __post_init__(self) -> None:
        for key in ("tactile_hz", "wrench_hz", "joint_hz"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise SignalError(f"simulation config: {key} must be > 0, got {value!r}")
        rot = np.asarray(self.grasp_rotation, dtype=np.float64)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise SignalError(
                f"simulation config: grasp_rotation must be a 3x3 rotation, got "
                f"{self.grasp_rotation!r}"
            )


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the experiment: what is done, with what, and its own seed."""

    action: str
    object: str
    grasp: str
    trial: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.action}__{self.object}__{self.grasp}__{self.trial:02d}"

    def to_json(self) -> dict[str, str | int]:
        return {
            "action": self.action,
            "object": self.object,
            "grasp": self.grasp,
            "trial": self.trial,
            "seed": self.seed,
        }


def trial_specs(
    trials: int = 10,
    seed: int = 0,
    *,
    actions: Sequence[str] = ACTIONS,
    objects: Sequence[str] = tuple(OBJECTS),
    grasps: Sequence[str] = tuple(GRASPS),
) -> list[TrialSpec]:
    """The experiment's trials: every action x object x grasp, ``trials`` times each.

    Raises:
        SignalError: ``trials`` < 1, or an unknown action, object or grasp (lists valid ones).
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise SignalError(f"trials must be an integer >= 1, got {trials!r}")
    _known("action", actions, ACTIONS)
    _known("object", objects, tuple(OBJECTS))
    _known("grasp", grasps, tuple(GRASPS))
    specs = []
    for action in actions:
        for obj in objects:
            for grasp in grasps:
                for k in range(trials):
                    key = [
                        int(seed),
                        ACTIONS.index(action),
                        list(OBJECTS).index(obj),
                        list(GRASPS).index(grasp),
                        k,
                    ]
                    trial_seed = int(np.random.SeedSequence(key).generate_state(1)[0])
                    specs.append(TrialSpec(action, obj, grasp, k, trial_seed))
    return specs


def simulate_set(
    trials: int = 10, seed: int = 0, config: SimulationConfig | None = None
) -> Iterator[tuple[TrialSpec, Recording]]:
    """Simulate every trial of :func:`trial_specs` lazily, in a fixed order."""
    for spec in trial_specs(trials, seed):
        yield spec, simulate_trial(spec, config)


def _known(kind: str, names: Sequence[str], valid: Sequence[str]) -> None:
    bad = [n for n in names if n not in valid]
    if bad:
        raise SignalError(f"unknown {kind} {bad}; valid: {', '.join(valid)}")


# --- reusable physics -------------------------------------------------------------------------


def contact_half_width_mm(line_load: FloatArray, obj: ObjectModel) -> FloatArray:
    """Hertz half-width ``b = sqrt(4 w R / (pi E*))`` of a cylinder on the pad (mm).

    Args:
        line_load: normal force per length of contact, ``w`` (N/mm), any shape.
        obj: gives the radius ``R`` and the object's modulus; the pad's elastomer is 2 MPa;
            both Poisson ratios 0.5.
    """
    e_star = 1.0 / (0.75 / _PAD_MODULUS_MPA + 0.75 / obj.stiffness_mpa)
    w = np.maximum(np.asarray(line_load, dtype=np.float64), 0.0)
    return np.asarray(np.sqrt(4.0 * w * obj.radius_mm / (math.pi * e_star)))


def surface_profile(rng: np.random.Generator, n_components: int = 3) -> FloatArray:
    """A random smooth relief along the object's axis: rows ``(wavelength_cells, phase)``.

    Evaluate it with :func:`relief`; wavelengths 1.5-4 cells, unit standard deviation.
    """
    wavelength = rng.uniform(1.5, 4.0, n_components)
    phase = rng.uniform(0.0, 2.0 * math.pi, n_components)
    return np.stack([wavelength, phase], axis=1)


def relief(profile: FloatArray, u: FloatArray) -> FloatArray:
    """The relief ``profile`` at positions ``u`` along the object's axis (cells), unit std."""
    k = profile.shape[0]
    phase = 2.0 * math.pi * u[..., None] / profile[:, 0] + profile[:, 1]
    return np.asarray(np.cos(phase).sum(axis=-1) * math.sqrt(2.0 / k))


def render_contact(
    shape: tuple[int, int],
    force_n: FloatArray,
    center: FloatArray,
    angle: FloatArray,
    shift: FloatArray,
    obj: ObjectModel,
    profile: FloatArray,
    *,
    distal: bool,
) -> FloatArray:
    """Pressure (kPa) of one contact on one pad, vectorised over frames.

    Args:
        shape: the pad's ``(rows, cols)``.
        force_n: ``(n,)`` normal force on the pad (N).
        center: ``(n, 2)`` contact centre (row, col) in cell units (cell centres at integers).
        angle: ``(n,)`` angle of the object's axis from the pad's column axis (rad, ccw).
        shift: ``(n,)`` how far the object's surface has moved along its axis (cells; + down).
        obj: the object (radius, stiffness, relief amplitude).
        profile: its surface relief (:func:`surface_profile`).
        distal: convex fingertip pad (short blob) rather than a flat proximal pad (strip).

    Returns:
        ``(n, rows, cols)`` mean pressure over each cell.
    """
    rows, cols = shape
    n = force_n.shape[0]
    if center.shape != (n, 2) or angle.shape != (n,) or shift.shape != (n,):
        raise SignalError(
            f"render_contact: force_n {force_n.shape}, center {center.shape}, angle "
            f"{angle.shape}, shift {shift.shape}; expected (n,), (n, 2), (n,), (n,)"
        )
    sigma_u = 1.6 if distal else 6.0  # along the axis, cells
    length_mm = math.sqrt(2.0 * math.pi) * sigma_u * CELL_PITCH_MM
    line_load = np.maximum(force_n, 0.0) / length_mm
    half_width = contact_half_width_mm(line_load, obj)
    sigma_mm = np.sqrt((half_width / 2.0) ** 2 + _ELASTOMER_BLUR_MM**2 + CELL_PITCH_MM**2 / 12.0)
    peak_kpa = 1000.0 * line_load / (math.sqrt(2.0 * math.pi) * sigma_mm)
    sigma_v = sigma_mm / CELL_PITCH_MM
    r = np.arange(rows, dtype=np.float64)[None, :, None] - center[:, 0, None, None]
    c = np.arange(cols, dtype=np.float64)[None, None, :] - center[:, 1, None, None]
    cos_a, sin_a = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    u = c * cos_a + r * sin_a  # along the object's axis
    v = -c * sin_a + r * cos_a  # across it
    across = np.exp(-0.5 * (v / sigma_v[:, None, None]) ** 2)
    along = np.exp(-0.5 * (u / sigma_u) ** 2)
    texture = np.maximum(1.0 + obj.texture * relief(profile, u - shift[:, None, None]), 0.0)
    return np.asarray(peak_kpa[:, None, None] * across * along * texture)


def pressure_to_raw(
    pressure_kpa: FloatArray,
    rng: np.random.Generator,
    *,
    noise_counts: float = 3.0,
    noise_rel: float = 0.01,
) -> FloatArray:
    """DSA readings of a pressure field: gain, noise on loaded cells, dead band, 12 bits.

    Args:
        pressure_kpa: any shape, mean pressure per cell.
        rng: the noise source.
        noise_counts: constant noise (counts, 1 sigma) on loaded cells.
        noise_rel: noise proportional to the reading.

    Returns:
        Same shape; integer counts (as floats) in 0..4095; cells below 2 counts read 0.
    """
    ideal = np.asarray(pressure_kpa, dtype=np.float64) * _COUNTS_PER_KPA
    loaded = ideal >= 0.5
    sigma = noise_counts + noise_rel * ideal
    noisy = ideal + np.where(loaded, rng.standard_normal(ideal.shape) * sigma, 0.0)
    raw = np.clip(np.rint(noisy), 0.0, 4095.0)
    raw[raw < 2.0] = 0.0
    return raw


def to_sensor_frame(
    vectors_grasp: FloatArray, grasp_rotation: Sequence[Sequence[float]]
) -> FloatArray:
    """``R^T v`` for ``(n, 3)`` grasp-frame vectors, ``R`` mapping sensor -> grasp (eq. 1)."""
    rot = np.asarray(grasp_rotation, dtype=np.float64)
    return np.asarray(vectors_grasp @ rot)


def base_motion(
    t: FloatArray,
    start: float,
    distance: float = 0.2,
    v_max: float = 0.25,
    a_max: float = 1.0,
    pause: float = 0.3,
) -> tuple[FloatArray, FloatArray, float]:
    """Forward ``distance`` and back: velocity and acceleration along base x, and the duration.

    A trapezoidal velocity profile per leg, its acceleration smoothed over 0.1 s (jerk limit).

    Args:
        t: ``(n,)`` times (s); ``start``: when the base starts moving.

    Returns:
        ``(velocity (n,), acceleration (n,), duration)``.
    """
    t_acc = v_max / a_max
    t_cruise = (distance - v_max * t_acc) / v_max
    leg = 2 * t_acc + t_cruise
    duration = 2 * leg + pause
    dt = 1.0 / _PHYSICS_HZ
    grid = np.arange(0.0, duration + 0.2, dt)
    acc = np.zeros_like(grid)
    for leg_start, sign in ((0.0, 1.0), (leg + pause, -1.0)):
        acc[(grid >= leg_start) & (grid < leg_start + t_acc)] += sign * a_max
        dec = leg_start + t_acc + t_cruise
        acc[(grid >= dec) & (grid < dec + t_acc)] -= sign * a_max
    width = round(0.1 * _PHYSICS_HZ)
    acc = np.convolve(acc, np.ones(width) / width, mode="full")[: grid.size]
    vel = np.cumsum(acc) * dt
    vel -= np.linspace(0.0, vel[-1], vel.size)  # cancel the integration's round-off drift
    tq = np.asarray(t, dtype=np.float64) - start
    v = np.interp(tq, grid, vel, left=0.0, right=0.0)
    a = np.interp(tq, grid, acc, left=0.0, right=0.0)
    return v, a, float(grid[-1])


def smooth_noise(
    rng: np.random.Generator, n: int, dims: int, tau_s: float, hz: float
) -> FloatArray:
    """``(n, dims)`` zero-mean noise of unit standard deviation, low-passed (AR(1), ``tau_s``)."""
    alpha = math.exp(-1.0 / (tau_s * hz))
    white = rng.standard_normal((n, dims)) * math.sqrt(1.0 - alpha**2)
    state = rng.standard_normal(dims)  # start in the stationary distribution
    out, _ = lfilter([1.0], [1.0, -alpha], white, axis=0, zi=(alpha * state)[None, :])
    return np.asarray(out)


def wrench_noise(
    rng: np.random.Generator, n: int, hz: float, config: SimulationConfig
) -> tuple[FloatArray, FloatArray]:
    """Force and torque noise of the LWR4 estimate: ``((n, 3) N, (n, 3) Nm)``.

    White force noise plus an AR(1) drift (2 s), white torque noise (levels in ``config``).
    """
    force = rng.standard_normal((n, 3)) * config.force_noise_n
    force += smooth_noise(rng, n, 3, 2.0, hz) * config.force_drift_n
    torque = rng.standard_normal((n, 3)) * config.torque_noise_nm
    return force, torque


def stick_slip(
    x: FloatArray,
    duration: float,
    travel: float,
    start: float,
    end: float,
    rng: np.random.Generator,
) -> FloatArray:
    """Displacement of an object sliding against friction: 2-4 sudden jumps plus creep.

    Frictional sliding under a slowly rising load sticks, jumps when static friction gives
    way, and sticks again; 70 % of ``travel`` happens in the jumps (each within 20 ms), 30 %
    as smooth creep between the phases ``start`` and ``end`` of the segment.

    Args:
        x: ``(n,)`` phase of the action segment (0 at its start, 1 at its end).
        duration: the segment's length (s), to give the jumps their 20 ms.
        travel: total displacement (any unit: cells, rad).
        start: phase at which sliding starts; ``end``: phase at which it stops.
        rng: draws the number, times and sizes of the jumps.

    Returns:
        ``(n,)`` displacement, 0 before ``start`` and ``travel`` after ``end``.
    """
    jumps = int(rng.integers(2, 5))
    at = np.sort(rng.uniform(start, end, jumps))
    sizes = rng.dirichlet(np.ones(jumps)) * 0.7 * travel
    out = 0.3 * travel * _smoothstep((x - start) / (end - start))
    for when, size in zip(at, sizes, strict=True):
        out = out + size * _smoothstep((x - when) * duration / 0.02)
    return np.asarray(out)


def _smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x * x * (3.0 - 2.0 * x))


def _bump(x: FloatArray) -> FloatArray:
    """``sin(pi x)^2`` on [0, 1], zero elsewhere (area 0.5)."""
    inside = (x >= 0.0) & (x <= 1.0)
    return np.where(inside, np.sin(math.pi * np.clip(x, 0.0, 1.0)) ** 2, 0.0)


# --- one trial ----------------------------------------------------------------------------------


@dataclass
class _World:
    """Noise-free state of one trial on the physics grid (``t``: (n,))."""

    t: FloatArray
    pad_force: FloatArray  # (n, 6) N
    center: FloatArray  # (n, 6, 2) cells
    angle: FloatArray  # (n, 6) rad
    shift: FloatArray  # (n,) cells, the object's surface along its axis
    force: FloatArray  # (n, 3) grasp frame, N (relative to nothing: weight included)
    torque: FloatArray  # (n, 3) grasp frame, Nm
    velocity: FloatArray  # (n, 17) joint velocities in JOINT_NAMES order
    labels: list[tuple[float, str]]
    duration: float


#: The robot's own actions and the controller that commands each (its motion context is the
#: action's name). The others are a person's doing: nothing announces them.
COMMANDED_BY = {
    "grasp": "sdh_controller",
    "release": "sdh_controller",
    "move_base": "base_controller",
}


def _durations(action: str, rng: np.random.Generator) -> float:
    if action in ("grasp", "release"):
        return float(rng.uniform(0.8, 1.1))
    if action in ("rotate_ccw", "rotate_cw"):
        return float(rng.uniform(1.2, 1.8))
    if action in SLIP_ACTIONS:
        return float(rng.uniform(1.2, 1.8))
    return 0.0  # move_base: from the motion profile


def _world(spec: TrialSpec, rng: np.random.Generator) -> _World:
    obj = OBJECTS[spec.object]
    grasp = GRASPS[spec.grasp]
    shares = np.asarray(grasp.pad_shares, dtype=np.float64)
    pre = float(rng.uniform(0.8, 1.2))
    post = 1.0
    dt = 1.0 / _PHYSICS_HZ
    if spec.action == "move_base":
        _, _, act = base_motion(np.zeros(1), 0.0)
    else:
        act = _durations(spec.action, rng)
    t0, t1 = pre, pre + act
    duration = t1 + post
    t = np.arange(0.0, duration + dt / 2, dt)
    n = t.size
    x = (t - t0) / act  # segment phase: 0 at the action's start, 1 at its end

    grip = obj.grip_n
    weight = obj.mass_kg * GRAVITY
    mu_s, mu_k = obj.friction, 0.8 * obj.friction

    # Contact geometry at rest: each pad's contact centre (row, col) and the axis's tilt.
    rows = np.array([s[0] for s in PAD_SHAPES], dtype=np.float64)
    center0 = np.stack([rng.uniform(0.3, 0.7, 6) * (rows - 1), rng.uniform(2.0, 3.0, 6)], axis=1)
    tilt0 = rng.normal(0.0, math.radians(4.0), 6)
    center = np.broadcast_to(center0, (n, 6, 2)).copy()
    angle = np.broadcast_to(tilt0, (n, 6)).copy()
    shift = np.zeros(n)
    load = np.ones(n)  # fraction of the full grip
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    velocity = np.zeros((n, len(JOINT_NAMES)))
    holding = np.ones(n, dtype=bool)  # the object hangs in the hand (its weight on the wrist)
    hand_cols = [JOINT_NAMES.index(j) for j in grasp.flexion_joints]

    labels = [(0.0, HOLD), (t0, spec.action), (t1, HOLD)]

    if spec.action == "grasp":
        touch = 0.6
        # Fingers close: a bell-shaped velocity until touch, then a slow squeeze.
        peak = rng.uniform(0.5, 0.7)
        v = peak * _bump(x / touch) + 0.1 * peak * _bump((x - touch) / (1 - touch))
        velocity[:, hand_cols] = v[:, None]
        load = _smoothstep((x - touch) / (1.0 - touch))
        settle = rng.uniform(0.5, 1.5, 6) * rng.choice([-1.0, 1.0], 6)
        center[:, :, 1] += settle[None, :] * (1.0 - load)[:, None]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        reaction = rng.uniform(0.05, 0.3) * grasp.reaction_scale * grip
        force += (reaction * _bump((x - touch) / (1.0 - touch)))[:, None] * direction
        holding[:] = False  # the object stands on the support
    elif spec.action == "release":
        tau = 0.12
        opening = x >= 0.0
        load = np.where(opening, np.exp(-np.clip(x * act, 0.0, None) / tau), 1.0)
        drop_idx = np.flatnonzero(opening & (mu_s * grip * load < weight))
        # The object falls once friction cannot carry it; light objects fall as the pads lift.
        gone = np.zeros(n, dtype=bool)
        first = drop_idx[0] if drop_idx.size else np.flatnonzero(x >= 0.9)[0]
        gone[first:] = True
        holding = ~gone
        load = np.where(gone | (load < 0.02), 0.0, load)
        # The contact peels off towards the fingertip as the finger rotates away.
        peel = rng.uniform(0.5, 1.0)
        decay = np.where(opening, np.exp(-np.clip(x * act, 0.0, None) / tau), 1.0)
        center[:, :, 1] -= peel * (1.0 - decay)[:, None]
        peak = rng.uniform(0.5, 0.7)
        velocity[:, hand_cols] = -(peak * _bump(x))[:, None]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        reaction = rng.uniform(0.02, 0.1) * grasp.reaction_scale * grip
        force += (reaction * _bump(x / 0.3))[:, None] * direction
    elif spec.action == "move_base":
        v, a, _ = base_motion(t, t0)
        velocity[:, JOINT_NAMES.index("base_x")] = v
        m_err = 2.5
        inertial = -a[:, None] * (
            obj.mass_kg * np.asarray(BASE_FORWARD_IN_GRASP) + m_err * np.asarray(BASE_COUPLING)
        )
        vibration = smooth_noise(rng, n, 3, 0.03, _PHYSICS_HZ) * 0.3 * (np.abs(v) / 0.25)[:, None]
        force += inertial + vibration
        # The object's own inertia shears the pads a little; the load ripples with vibration.
        object_shear = -a * obj.mass_kg
        center[:, :, 1] += (_SHEAR_CELLS_PER_N * object_shear)[:, None]
        load = 1.0 + 0.03 * smooth_noise(rng, n, 1, 0.05, _PHYSICS_HZ)[:, 0] * (np.abs(v) / 0.25)
    elif spec.action in ("rotate_ccw", "rotate_cw"):
        sign = 1.0 if spec.action == "rotate_ccw" else -1.0
        # Turning the object in the grasp overcomes static friction too: stick-slip.
        theta = sign * stick_slip(x, act, math.radians(rng.uniform(10.0, 25.0)), 0.1, 0.9, rng)
        # Opposing pads see the twist mirrored (each looks at the object from its side).
        facing = np.array([1.0, 1.0, -1.0, -1.0, -1.0, -1.0])
        if spec.grasp == "two_finger":
            facing = np.array([1.0, 1.0, 1.0, 1.0, -1.0, -1.0])
        pivot = center0 + rng.uniform(-1.0, 1.0, (6, 2))
        ang = theta[:, None] * facing[None, :]
        rel = center0 - pivot
        cos_a, sin_a = np.cos(ang), np.sin(ang)
        center[:, :, 0] = pivot[:, 0] + cos_a * rel[:, 0] + sin_a * rel[:, 1]
        center[:, :, 1] = pivot[:, 1] - sin_a * rel[:, 0] + cos_a * rel[:, 1]
        angle = angle + ang
        envelope = _bump((x - 0.05) / 0.9)
        torque[:, 2] = sign * mu_s * grip * 0.005 * envelope
        force += smooth_noise(rng, n, 3, 0.15, _PHYSICS_HZ) * 0.5 * envelope[:, None]
    elif spec.action in SLIP_ACTIONS:
        sign = -1.0 if spec.action == "slip_down" else 1.0
        load_end, slide_end = 0.25, 0.8
        breakaway = mu_s * grip + sign * weight  # |hand force change| at break-away
        sliding = mu_k * grip + sign * weight
        # Hand force relative to the tared hold: rise to break-away, slide, unload.
        mag = np.where(
            x < load_end,
            breakaway * _smoothstep(x / load_end),
            np.where(
                x < slide_end,
                sliding + (breakaway - sliding) * np.exp(-(x - load_end) * act / 0.05),
                sliding * (1.0 - _smoothstep((x - slide_end) / (1.0 - slide_end))),
            ),
        )
        mag = np.where(x < 0.0, 0.0, mag)
        off_axis = rng.normal(0.0, 0.15, 2)
        force[:, 0] += sign * mag
        force[:, 1] += off_axis[0] * mag
        force[:, 2] += off_axis[1] * mag
        travel = rng.uniform(6.0, 15.0) / CELL_PITCH_MM
        s = stick_slip(x, act, travel, load_end, slide_end, rng)
        shift = -sign * s  # down = towards higher columns
        # The contact itself is carried part of the way (pad elastomer and finger compliance).
        drag = _DRAG * shift + (-sign * _SHEAR_CELLS_PER_N * mag)
        cols = np.array([c for _, c in PAD_SHAPES], dtype=np.float64)
        center[:, :, 1] = np.clip(center[:, :, 1] + drag[:, None], 0.0, cols - 1.0)
        load = 1.0 - 0.1 * _bump((x - load_end) / (slide_end - load_end))

    force[:, 0] -= np.where(holding, weight, 0.0)
    pad_force = grip * shares[None, :] * np.asarray(load)[:, None]
    # Pads not in this grasp carry nothing.
    return _World(t, pad_force, center, angle, shift, force, torque, velocity, labels, duration)


def _interp_rows(tq: FloatArray, tg: FloatArray, values: NDArray[np.float64]) -> FloatArray:
    """Linear interpolation of ``values`` (first axis on ``tg``) at ``tq``."""
    pos = np.clip((tq - tg[0]) * _PHYSICS_HZ, 0.0, tg.size - 1.000001)
    i = pos.astype(np.int64)
    w = pos - i
    shape = (-1,) + (1,) * (values.ndim - 1)
    return np.asarray(values[i] * (1.0 - w).reshape(shape) + values[i + 1] * w.reshape(shape))


def _whole_ns(t: FloatArray) -> FloatArray:
    """Times on whole nanoseconds, so a bag (integer ns stamps) gives back the same floats."""
    return np.asarray(np.rint(t * 1e9) / 1e9)


def simulate_trial(spec: TrialSpec, config: SimulationConfig | None = None) -> Recording:
    """One labelled recording of ``spec`` (see the module docstring for the physics).

    Raises:
        SignalError: the spec names an unknown action, object or grasp.
    """
    cfg = config or SimulationConfig()
    _known("action", [spec.action], ACTIONS)
    _known("object", [spec.object], tuple(OBJECTS))
    _known("grasp", [spec.grasp], tuple(GRASPS))
    rng = np.random.default_rng(spec.seed)
    world = _world(spec, rng)
    obj = OBJECTS[spec.object]
    grasp = GRASPS[spec.grasp]
    profile = surface_profile(rng)

    # Tactile: 30 Hz with jitter (the first frame at t = 0 so every stream starts together).
    n_tac = int(world.duration * cfg.tactile_hz) + 1
    t_tac = np.arange(n_tac) / cfg.tactile_hz
    t_tac[1:] += rng.uniform(-0.002, 0.002, n_tac - 1)
    t_tac = _whole_ns(t_tac[t_tac <= world.duration])
    pad_force = _interp_rows(t_tac, world.t, world.pad_force)
    center = _interp_rows(t_tac, world.t, world.center)
    angle = _interp_rows(t_tac, world.t, world.angle)
    shift = _interp_rows(t_tac, world.t, world.shift)
    pads = []
    for p, shape in enumerate(PAD_SHAPES):
        if grasp.pad_shares[p] == 0.0:
            pads.append(np.zeros((t_tac.size, *shape)))
            continue
        kpa = render_contact(
            shape,
            pad_force[:, p],
            center[:, p],
            angle[:, p],
            shift,
            obj,
            profile,
            distal=PAD_DISTAL[p],
        )
        pads.append(
            pressure_to_raw(
                kpa, rng, noise_counts=cfg.tactile_noise_counts, noise_rel=cfg.tactile_noise_rel
            )
        )
    tactile = TactileStream(
        t=t_tac, seq=np.arange(t_tac.size, dtype=np.int64), pads=tuple(pads), pad_names=PAD_NAMES
    )

    # Wrench: 50 Hz, grasp frame -> sensor frame, plus the estimate's noise.
    t_w = _whole_ns(np.arange(int(world.duration * cfg.wrench_hz) + 1) / cfg.wrench_hz)
    f_noise, tau_noise = wrench_noise(rng, t_w.size, cfg.wrench_hz, cfg)
    force = to_sensor_frame(_interp_rows(t_w, world.t, world.force), cfg.grasp_rotation) + f_noise
    torque = to_sensor_frame(_interp_rows(t_w, world.t, world.torque), cfg.grasp_rotation)
    wrench = WrenchStream(
        t=t_w,
        seq=np.arange(t_w.size, dtype=np.int64),
        force=force,
        torque=torque + tau_noise,
        frame_id="lwr4_sensor",
    )

    # Joints: 50 Hz velocities with noise; positions integrate them from the grasp's pose.
    t_j = _whole_ns(np.arange(int(world.duration * cfg.joint_hz) + 1) / cfg.joint_hz)
    velocity = _interp_rows(t_j, world.t, world.velocity)
    noise = np.concatenate([np.full(7, 0.002), np.full(3, 0.003), np.full(7, 0.005)])
    velocity = velocity + rng.standard_normal(velocity.shape) * noise
    start_pose = np.zeros(len(JOINT_NAMES))
    start_pose[:7] = (0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0)
    start_pose[JOINT_NAMES.index("sdh_knuckle_joint")] = grasp.knuckle
    closed = 0.0 if spec.action == "grasp" else 0.35
    for name in grasp.flexion_joints:
        start_pose[JOINT_NAMES.index(name)] = closed
    position = start_pose + np.cumsum(velocity, axis=0) / cfg.joint_hz
    joints = JointStream(t=t_j, names=JOINT_NAMES, position=position, velocity=velocity)

    labels = Labels(
        t=_whole_ns(np.array([lt for lt, _ in world.labels])),
        names=tuple(n for _, n in world.labels),
    )
    meta = {**{k: str(v) for k, v in spec.to_json().items()}, "source": "slipkb simulator"}
    return Recording(
        commands=_commands(spec.action, labels),
        start_ns=cfg.start_ns,
        tactile=tactile,
        wrench=wrench,
        joints=joints,
        labels=labels,
        source=f"simulated:{spec.name}",
        meta=meta,
    )


def _commands(action: str, labels: Labels) -> tuple[MotionCommand, ...]:
    """What the robot's controller announced: the action's motion, when it starts, for as long
    as the plan says (the labelled segment). Not drawn from the trial's random numbers, so the
    sensor streams are those of the same seed without commands."""
    source = COMMANDED_BY.get(action)
    if source is None:
        return ()
    names = list(labels.names)
    i = names.index(action)
    start = float(labels.t[i])
    end = float(labels.t[i + 1]) if i + 1 < len(names) else start
    return (MotionCommand(t=start, motion=action, duration=max(end - start, 1e-3), source=source),)


def action_segment(recording: Recording) -> tuple[float, float]:
    """``(start, end)`` in seconds of the first labelled segment that is not ``hold``.

    Raises:
        SignalError: the recording has no labels or only ``hold`` segments.
    """
    labels = recording.labels
    if labels is None or len(labels.names) == 0:
        raise SignalError(f"{recording.source or 'recording'}: no labels; need a labelled action")
    for i, name in enumerate(labels.names):
        if name != HOLD:
            end = float(labels.t[i + 1]) if i + 1 < len(labels.names) else math.inf
            return float(labels.t[i]), end
    raise SignalError(
        f"{recording.source or 'recording'}: only {HOLD!r} labels; need one of {', '.join(ACTIONS)}"
    )
