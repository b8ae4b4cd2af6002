"""Detector and motion-monitor parameters: the one small interface the ontology feeds.

The knowledge base states parameters as ``Detector.parameters`` (``slip:value`` literals) and
the pad layout on the tactile sensor; this module turns them into frozen, validated values
the numpy code reads. Nothing here knows about Turtle: ``from_detector`` takes the
:class:`~slipkb.ontology.model.Detector` snapshot, ``defaults()`` gives the paper's values when
no knowledge base is at hand.

Parameter keys (see the brief and the ontology):

* force: ``threshold`` (N, paper 1.5), ``direction`` (3-vector, paper (1, 0, 0)),
  ``grasp_rotation`` (3x3 row-major, sensor -> grasp frame), ``tare_samples`` (int);
* tactile: ``threshold`` (calibrated on the SDH-2), ``full_scale`` (4095.0);
* combined: ``force_threshold``, ``tactile_threshold``, ``direction``, ``grasp_rotation``,
  ``tare_samples``, ``full_scale``;
* optional on every detector: ``stale_after`` (s, a stream older than this is unavailable)
  and ``hold_off`` (s, the refractory time between two slip events);
* optional on tactile and combined: ``max_gap_seconds`` (s, a tactile stream that stops for
  longer is stale and its flow history restarts; shorter gaps are compared across).

Every check raises :class:`ParameterError` naming the detector and the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from slipkb.detectors.algorithms.streams import FloatArray
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import ConceptualSpace, Detector, KnowledgeBase, ParameterValue

#: The default tactile threshold on ``slip_tactile`` of readings normalised by ``full_scale``.
#: Calibrated on the real SDH-2 no-slip recording: its largest value there is 9.83e-5 (frame
#: 285 of ``no_slippage.bag``); 1e-3 leaves a margin of 10.2x (see docs/recordings.md).
DEFAULT_TACTILE_THRESHOLD = 1.0e-3
#: The paper's tactile threshold (§2.2). Its scale (how the readings were normalised) is not
#: given, so it is kept for reference only.
PAPER_TACTILE_THRESHOLD = 5.0e-3
DEFAULT_FORCE_THRESHOLD = 1.5
DEFAULT_FULL_SCALE = 4095.0
#: 25 wrench samples = 0.5 s at 50 Hz (the ontology's value): averages the LWR4 estimate's noise.
DEFAULT_TARE_SAMPLES = 25
#: A stream whose newest sample is older than this is treated as stopped (about 7 tactile
#: frames at 30 Hz, 12 wrench samples at 50 Hz).
DEFAULT_STALE_AFTER = 0.25
#: A stream that stops for longer than this is stale: the tactile flow history restarts
#: instead of comparing the frames either side. 2 s covers the SDH-2's dropout bursts (tens of
#: frames; 50 frames at 30 Hz are 1.7 s) and is far shorter than a grasp changes in.
DEFAULT_MAX_GAP_SECONDS = 2.0
#: One slip is one event: a new event needs this long since the last one.
DEFAULT_HOLD_OFF = 0.25

IDENTITY: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
)

#: The SDH-2 of the paper: rows x cols per pad, in the order of the real bag.
SDH2_PADS: tuple[tuple[str, int, int], ...] = (
    ("thumb_proximal", 14, 6),
    ("thumb_distal", 13, 6),
    ("finger1_proximal", 14, 6),
    ("finger1_distal", 13, 6),
    ("finger2_proximal", 14, 6),
    ("finger2_distal", 13, 6),
)


_T = TypeVar("_T")



@dataclass(frozen=True)
class PadLayout:
    """One tactile pad: a ``rows x cols`` pressure matrix."""

    name: str
    rows: int
    cols: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)


@dataclass(frozen=True)
class ForceParameters:
    """Force slip detector (eq. 1-2).

    Attributes:
        threshold: |slip_force| at or above this (N) is a slip.
        direction: the slip axis in the grasp frame, stored as a unit vector; a positive
            signal (force along it) is ``slip_up``.
        grasp_rotation: ``R`` of eq. 1, maps sensor-frame coordinates to the grasp frame.
        tare_samples: the object's weight is the mean of this many wrench samples after
            activation (0: no tare, the paper's literal eq. 1-2).
        stale_after: seconds after which the wrench stream counts as stopped.
        hold_off: seconds between two slip events.
    """

    threshold: float = DEFAULT_FORCE_THRESHOLD
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    grasp_rotation: tuple[tuple[float, float, float], ...] = IDENTITY
    tare_samples: int = DEFAULT_TARE_SAMPLES
    stale_after: float = DEFAULT_STALE_AFTER
    hold_off: float = DEFAULT_HOLD_OFF

    def __post_init__(self) -> None:
        where = "force parameters"
        _positive(where, "threshold", self.threshold)
        _positive(where, "stale_after", self.stale_after)
        _non_negative(where, "hold_off", self.hold_off)
        object.__setattr__(self, "direction", _unit_vector(where, "direction", self.direction))
        object.__setattr__(
            self, "grasp_rotation", _rotation(where, "grasp_rotation", self.grasp_rotation)
        )
        if isinstance(self.tare_samples, bool) or not isinstance(self.tare_samples, int):
            raise ParameterError(
                f"{where}: tare_samples must be an integer >= 0, got {self.tare_samples!r}"
            )
        if self.tare_samples < 0:
            raise ParameterError(f"{where}: tare_samples must be >= 0, got {self.tare_samples}")

    @property
    def axis(self) -> FloatArray:
        """``R^T d``: the slip axis in the sensor frame, so that ``d . (R f) = (R^T d) . f``."""
        rot = np.asarray(self.grasp_rotation, dtype=np.float64)
        return np.asarray(rot.T @ np.asarray(self.direction, dtype=np.float64))

    @classmethod
    def from_detector(cls, detector: Detector, kb: KnowledgeBase | None = None) -> ForceParameters:
        """Read ``threshold``, ``direction``, ``grasp_rotation``, ``tare_samples`` (required)."""
        p = detector.parameters
        where = f"detector {detector.name}"
        return _build(
            where,
            lambda: cls(
                threshold=_number(where, p, "threshold"),
                direction=_vector3(where, p, "direction"),
                grasp_rotation=_matrix3(where, p, "grasp_rotation"),
                tare_samples=_integer(where, p, "tare_samples"),
                stale_after=_number(where, p, "stale_after", DEFAULT_STALE_AFTER),
                hold_off=_number(where, p, "hold_off", DEFAULT_HOLD_OFF),
            ),
        )


@dataclass(frozen=True)
class TactileParameters:
    """Tactile slip detector (eq. 3-7).

    Attributes:
        threshold: ``slip_tactile`` at or above this is a slip (readings normalised).
        full_scale: raw readings are divided by it (SDH-2 DSA: 12 bit, 4095).
        pads: the pads in stream order.
        stale_after: a time step longer than this is a pause: a gap, like dropped frames,
            compared across (the tactile stream counts as unavailable meanwhile).
        hold_off: seconds between two slip events.
        max_gap_seconds: a time step longer than this is a stopped sensor: the flow history
            restarts (stale) instead of comparing the frames either side.
    """

    threshold: float = DEFAULT_TACTILE_THRESHOLD
    full_scale: float = DEFAULT_FULL_SCALE
    pads: tuple[PadLayout, ...] = field(
        default_factory=lambda: tuple(PadLayout(n, r, c) for n, r, c in SDH2_PADS)
    )
    stale_after: float = DEFAULT_STALE_AFTER
    hold_off: float = DEFAULT_HOLD_OFF
    max_gap_seconds: float = DEFAULT_MAX_GAP_SECONDS

    def __post_init__(self) -> None:
        where = "tactile parameters"
        _positive(where, "threshold", self.threshold)
        _positive(where, "full_scale", self.full_scale)
        _positive(where, "stale_after", self.stale_after)
        _non_negative(where, "hold_off", self.hold_off)
        _positive(where, "max_gap_seconds", self.max_gap_seconds)
        if not self.pads:
            raise ParameterError(f"{where}: pads is empty; a tactile sensor needs >= 1 pad")
        for pad in self.pads:
            if pad.rows < 1 or pad.cols < 1:
                raise ParameterError(
                    f"{where}: pad {pad.name} has {pad.rows}x{pad.cols} cells; need >= 1x1"
                )

    @property
    def pad_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.pads)

    @classmethod
    def from_detector(
        cls, detector: Detector, kb: KnowledgeBase, *, prefix: str = ""
    ) -> TactileParameters:
        """Read ``threshold`` and ``full_scale``; the pads come from the tactile sensor.

        Args:
            detector: a detector whose sensors include one of data type ``pressure_matrix``.
            kb: the knowledge base holding that sensor and its pads.
            prefix: ``"tactile_"`` when reading a combined detector's ``tactile_threshold``.
        """
        p = detector.parameters
        where = f"detector {detector.name}"
        return _build(
            where,
            lambda: cls(
                threshold=_number(where, p, f"{prefix}threshold"),
                full_scale=_number(where, p, "full_scale"),
                pads=pads_of(detector, kb),
                stale_after=_number(where, p, "stale_after", DEFAULT_STALE_AFTER),
                hold_off=_number(where, p, "hold_off", DEFAULT_HOLD_OFF),
                max_gap_seconds=_number(where, p, "max_gap_seconds", DEFAULT_MAX_GAP_SECONDS),
            ),
        )


@dataclass(frozen=True)
class CombinedParameters:
    """Combined slip detector (§2.1): both detectors' parameters."""

    force: ForceParameters = field(default_factory=ForceParameters)
    tactile: TactileParameters = field(default_factory=TactileParameters)

    @property
    def hold_off(self) -> float:
        return max(self.force.hold_off, self.tactile.hold_off)

    @classmethod
    def from_detector(cls, detector: Detector, kb: KnowledgeBase) -> CombinedParameters:
        """Read ``force_threshold``, ``tactile_threshold``, ``direction``, ``grasp_rotation``,
        ``tare_samples`` and ``full_scale``."""
        p = detector.parameters
        where = f"detector {detector.name}"
        force = _build(
            where,
            lambda: ForceParameters(
                threshold=_number(where, p, "force_threshold"),
                direction=_vector3(where, p, "direction"),
                grasp_rotation=_matrix3(where, p, "grasp_rotation"),
                tare_samples=_integer(where, p, "tare_samples"),
                stale_after=_number(where, p, "stale_after", DEFAULT_STALE_AFTER),
                hold_off=_number(where, p, "hold_off", DEFAULT_HOLD_OFF),
            ),
        )
        return cls(
            force=force, tactile=TactileParameters.from_detector(detector, kb, prefix="tactile_")
        )


def defaults() -> CombinedParameters:
    """The paper's values when no knowledge base is given (force 1.5 N along (1, 0, 0),
    identity grasp rotation, the calibrated tactile threshold, the SDH-2 pads)."""
    return CombinedParameters()


def pads_of(detector: Detector, kb: KnowledgeBase) -> tuple[PadLayout, ...]:
    """The pads of the detector's ``pressure_matrix`` sensor, ordered by their index."""
    sensors = [kb.sensor(name) for name in sorted(detector.sensors)]
    tactile = [s for s in sensors if s.data_type == "pressure_matrix"]
    if len(tactile) != 1:
        raise ParameterError(
            f"detector {detector.name}: needs exactly one sensor of data type pressure_matrix, "
            f"found {[s.name for s in tactile]} among {sorted(detector.sensors)}"
        )
    sensor = tactile[0]
    if not sensor.pads:
        raise ParameterError(f"sensor {sensor.name}: no pads (slip:pad) in the knowledge base")
    return tuple(
        PadLayout(p.name, p.rows, p.cols) for p in sorted(sensor.pads, key=lambda p: p.index)
    )


# --- the motion monitor's conceptual space ------------------------------------------------------


@dataclass(frozen=True)
class MotionSpace:
    """The conceptual space as arrays.

    Attributes:
        dimensions: joint names, the columns of a sample, shape ``(d,)``.
        weights: per-dimension weight (its domain's weight), shape ``(d,)``.
        prototypes: prototype matrix, shape ``(k, d)``.
        prototype_names: ``(k,)`` names of the prototypes.
        prototype_concepts: ``(k,)`` the concept (motion context) of each prototype.
    """

    dimensions: tuple[str, ...]
    weights: FloatArray
    prototypes: FloatArray
    prototype_names: tuple[str, ...]
    prototype_concepts: tuple[str, ...]

    def __post_init__(self) -> None:
        d, k = len(self.dimensions), len(self.prototype_names)
        if len(set(self.dimensions)) != d:
            dup = sorted({x for x in self.dimensions if self.dimensions.count(x) > 1})
            raise ParameterError(f"conceptual space: dimensions named twice: {dup}")
        if k == 0:
            raise ParameterError("conceptual space: no prototypes")
        if self.prototypes.shape != (k, d) or len(self.prototype_concepts) != k:
            raise ParameterError(
                f"conceptual space: prototype matrix has shape {self.prototypes.shape}, "
                f"expected ({k}, {d}) with {k} concepts"
            )
        if self.weights.shape != (d,):
            raise ParameterError(
                f"conceptual space: weights have shape {self.weights.shape}, expected ({d},)"
            )
        if not np.all(np.isfinite(self.weights)) or np.any(self.weights <= 0):
            raise ParameterError("conceptual space: every domain weight must be finite and > 0")
        if not np.all(np.isfinite(self.prototypes)):
            raise ParameterError("conceptual space: prototype values must be finite")

    @property
    def concepts(self) -> tuple[str, ...]:
        """The distinct concepts in first-appearance order."""
        return tuple(dict.fromkeys(self.prototype_concepts))


def motion_space(space: ConceptualSpace) -> MotionSpace:
    """Arrays of a knowledge-base conceptual space (dimensions left out of a prototype are 0)."""
    dims = space.dimensions
    weights = np.array(
        [domain.weight for domain in space.domains for _ in domain.dimensions], dtype=np.float64
    )
    index = {name: i for i, name in enumerate(dims)}
    rows = np.zeros((len(space.prototypes), len(dims)), dtype=np.float64)
    for k, proto in enumerate(space.prototypes):
        unknown = sorted(set(proto.values) - set(index))
        if unknown:
            raise ParameterError(
                f"prototype {proto.name}: dimensions {unknown} are in no domain of "
                f"{space.name}; valid: {list(dims)}"
            )
        for name, value in proto.values.items():
            rows[k, index[name]] = float(value)
    return MotionSpace(
        dimensions=dims,
        weights=weights,
        prototypes=rows,
        prototype_names=tuple(p.name for p in space.prototypes),
        prototype_concepts=tuple(p.concept for p in space.prototypes),
    )


# --- validation helpers -------------------------------------------------------------------------


def _build(where: str, make: Callable[[], _T]) -> _T:
    """Run ``make`` and name the detector (not the generic parameter set) in any error."""
    try:
        return make()
    except ParameterError as exc:
        message = str(exc)
        for generic in ("force parameters", "tactile parameters"):
            message = message.replace(generic, where)
        raise ParameterError(message) from None


def _missing(where: str, key: str, params: Mapping[str, ParameterValue]) -> ParameterError:
    return ParameterError(
        f"{where}: parameter {key!r} is missing; present: {sorted(params) or '(none)'}"
    )


def _number(
    where: str, params: Mapping[str, ParameterValue], key: str, default: float | None = None
) -> float:
    if key not in params:
        if default is None:
            raise _missing(where, key, params)
        return default
    value = params[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{where}: parameter {key!r} must be a number, got {value!r}")
    return float(value)


def _integer(where: str, params: Mapping[str, ParameterValue], key: str) -> int:
    if key not in params:
        raise _missing(where, key, params)
    value = params[key]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(f"{where}: parameter {key!r} must be an integer, got {value!r}")
    return value


def _vector3(
    where: str, params: Mapping[str, ParameterValue], key: str
) -> tuple[float, float, float]:
    if key not in params:
        raise _missing(where, key, params)
    value = params[key]
    if not isinstance(value, tuple) or len(value) != 3:
        raise ParameterError(f"{where}: parameter {key!r} must be 3 numbers, got {value!r}")
    numbers = [v for v in value if isinstance(v, int | float) and not isinstance(v, bool)]
    if len(numbers) != 3:
        raise ParameterError(f"{where}: parameter {key!r} must be 3 numbers, got {value!r}")
    x, y, z = (float(v) for v in numbers)
    return (x, y, z)


def _matrix3(
    where: str, params: Mapping[str, ParameterValue], key: str
) -> tuple[tuple[float, float, float], ...]:
    if key not in params:
        raise _missing(where, key, params)
    value = params[key]
    rows_in = value if isinstance(value, tuple) else ()
    matrix = [row for row in rows_in if isinstance(row, tuple) and len(row) == 3]
    if len(rows_in) != 3 or len(matrix) != 3:
        raise ParameterError(
            f"{where}: parameter {key!r} must be a 3x3 row-major matrix (3 tuples of 3), "
            f"got {value!r}"
        )
    rows = []
    for row in matrix:
        vals = []
        for x in row:
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise ParameterError(f"{where}: parameter {key!r} has a non-number {x!r}")
            vals.append(float(x))
        rows.append((vals[0], vals[1], vals[2]))
    return tuple(rows)


def _positive(where: str, key: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ParameterError(f"{where}: {key} must be a finite number > 0, got {value!r}")


def _non_negative(where: str, key: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
        raise ParameterError(f"{where}: {key} must be a finite number >= 0, got {value!r}")


def _unit_vector(where: str, key: str, value: tuple[float, ...]) -> tuple[float, float, float]:
    vec = np.asarray(value, dtype=np.float64)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ParameterError(f"{where}: {key} must be 3 finite numbers, got {value!r}")
    norm = float(np.linalg.norm(vec))
    if norm == 0.0:
        raise ParameterError(f"{where}: {key} must not be the zero vector")
    # A threshold in newtons means the same for any length of the stated vector.
    x, y, z = (float(v) for v in vec / norm)
    return (x, y, z)


def _rotation(
    where: str, key: str, value: tuple[tuple[float, ...], ...]
) -> tuple[tuple[float, float, float], ...]:
    try:
        rot = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: {key} must be a 3x3 matrix, got {value!r}") from None
    if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
        raise ParameterError(f"{where}: {key} must be a finite 3x3 matrix, got {value!r}")
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise ParameterError(
            f"{where}: {key} must be a rotation (orthonormal, det +1), got {value!r}"
        )
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in rot)
