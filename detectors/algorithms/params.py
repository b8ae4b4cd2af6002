"""Detector and motion-monitor parameters as the frozen values the numpy code reads.

Which parameters each algorithm takes, with their types, units, bounds and defaults, is
declared once, in :mod:`.catalog` (checked against the knowledge base by ``slipkb validate``,
resolved by :func:`slipkb.ontology.algorithms.detector_parameters`). This module turns resolved
values into :class:`ForceParameters`, :class:`TactileParameters` and
:class:`CombinedParameters`, which check what a single value's schema cannot (a rotation, a
non-zero axis, positive sizes) and precompute what the equations use. ``from_values`` takes the
resolved values of one graph node; ``from_detector`` resolves a paper detector's and reads them.
With no knowledge base the defaults are the paper's values.

Every check raises :class:`ParameterError` naming the detector and the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from slipkb.detectors.algorithms.catalog import (
    DIRECTION,
    FULL_SCALE,
    GRASP_ROTATION,
    HOLD_OFF,
    MAX_GAP_SECONDS,
    STALE_AFTER,
    TARE_SAMPLES,
)
from slipkb.detectors.algorithms.streams import FloatArray
from slipkb.ontology.algorithms import ParameterSpec, detector_parameters
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import (
    FEATURE_KINDS,
    VELOCITY,
    ConceptualSpace,
    Detector,
    Feature,
    KnowledgeBase,
    ParameterValue,
    Sensor,
)

_P = TypeVar("_P")


def _default(spec: ParameterSpec) -> float:
    assert isinstance(spec.default, int | float)  # the catalog declares numbers here
    return float(spec.default)


#: The default tactile threshold on ``slip_tactile`` of readings normalised by ``full_scale``,
#: for runs without a knowledge base (the knowledge base states its own: a threshold has no
#: schema default). Calibrated on the real SDH-2 no-slip recording: its largest value there is
#: 9.83e-5 (frame 285 of ``no_slippage.bag``); 1e-3 leaves a margin of 10.2x
#: (docs/recordings.md).
DEFAULT_TACTILE_THRESHOLD = 1.0e-3
#: The paper's tactile threshold (§2.2). Its scale (how the readings were normalised) is not
#: given, so it is kept for reference only.
PAPER_TACTILE_THRESHOLD = 5.0e-3
#: The paper's force threshold (§2.2), for runs without a knowledge base.
DEFAULT_FORCE_THRESHOLD = 1.5
DEFAULT_FULL_SCALE = _default(FULL_SCALE)
DEFAULT_TARE_SAMPLES = int(_default(TARE_SAMPLES))
DEFAULT_STALE_AFTER = _default(STALE_AFTER)
DEFAULT_MAX_GAP_SECONDS = _default(MAX_GAP_SECONDS)
DEFAULT_HOLD_OFF = _default(HOLD_OFF)

IDENTITY: tuple[tuple[float, float, float], ...] = GRASP_ROTATION.default  # type: ignore[assignment]

#: The SDH-2 of the paper: rows x cols per pad, in the order of the real bag.
SDH2_PADS: tuple[tuple[str, int, int], ...] = (
    ("thumb_proximal", 14, 6),
    ("thumb_distal", 13, 6),
    ("finger1_proximal", 14, 6),
    ("finger1_distal", 13, 6),
    ("finger2_proximal", 14, 6),
    ("finger2_distal", 13, 6),
)

#: The Care-O-bot 3's arm (KUKA LWR4) and hand (SDH-2) joints as its JointState names them (the
#: simulator's streams and the controllers' command topics; the knuckle only spreads the
#: fingers, the others flex them, 0 rad = open).
ARM_JOINTS: tuple[str, ...] = tuple(f"arm_{i}_joint" for i in range(1, 8))
HAND_JOINTS: tuple[str, ...] = (
    "sdh_knuckle_joint",
    "sdh_thumb_2_joint",
    "sdh_thumb_3_joint",
    "sdh_finger_12_joint",
    "sdh_finger_13_joint",
    "sdh_finger_22_joint",
    "sdh_finger_23_joint",
)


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
    direction: tuple[float, float, float] = DIRECTION.default  # type: ignore[assignment]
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
    def from_values(
        cls, values: Mapping[str, ParameterValue], *, threshold: str = "threshold", where: str = ""
    ) -> ForceParameters:
        """A force projection node's resolved values (``threshold`` names its threshold)."""
        return _named(
            where,
            lambda: cls(
                threshold=_get(values, threshold, DEFAULT_FORCE_THRESHOLD),
                direction=values["direction"],  # type: ignore[arg-type]
                grasp_rotation=values["grasp_rotation"],  # type: ignore[arg-type]
                tare_samples=values["tare_samples"],  # type: ignore[arg-type]
                stale_after=_get(values, "stale_after", DEFAULT_STALE_AFTER),
                hold_off=_get(values, "hold_off", DEFAULT_HOLD_OFF),
            ),
        )

    @classmethod
    def from_detector(cls, detector: Detector, kb: KnowledgeBase) -> ForceParameters:
        """The force detector's values, resolved against the catalog."""
        return cls.from_values(
            detector_parameters(detector, kb), where=f"detector {detector.name}"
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
    def from_values(
        cls,
        values: Mapping[str, ParameterValue],
        pads: tuple[PadLayout, ...],
        *,
        threshold: str = "threshold",
        where: str = "",
    ) -> TactileParameters:
        """A tactile flow node's resolved values and its sensor's pads."""
        return _named(
            where,
            lambda: cls(
                threshold=_get(values, threshold, DEFAULT_TACTILE_THRESHOLD),
                full_scale=_get(values, "full_scale", DEFAULT_FULL_SCALE),
                pads=pads,
                stale_after=_get(values, "stale_after", DEFAULT_STALE_AFTER),
                hold_off=_get(values, "hold_off", DEFAULT_HOLD_OFF),
                max_gap_seconds=_get(values, "max_gap_seconds", DEFAULT_MAX_GAP_SECONDS),
            ),
        )

    @classmethod
    def from_detector(cls, detector: Detector, kb: KnowledgeBase) -> TactileParameters:
        """The tactile detector's values, resolved; the pads come from its tactile sensor."""
        return cls.from_values(
            detector_parameters(detector, kb), pads_of(detector, kb),
            where=f"detector {detector.name}",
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
        """The combined detector's values: the fusion's two thresholds, the rest shared."""
        values = detector_parameters(detector, kb)
        where = f"detector {detector.name}"
        return cls(
            force=ForceParameters.from_values(values, threshold="force_threshold", where=where),
            tactile=TactileParameters.from_values(
                values, pads_of(detector, kb), threshold="tactile_threshold", where=where
            ),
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
    return sensor_pads(tactile[0])


def sensor_pads(sensor: Sensor) -> tuple[PadLayout, ...]:
    """A tactile sensor's pads, ordered by their index (ParameterError when it has none)."""
    if not sensor.pads:
        raise ParameterError(f"sensor {sensor.name}: no pads (slip:hasPad) in the knowledge base")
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
        features: ``(d,)`` what each dimension measures (:class:`~slipkb.ontology.model.Feature`);
            empty: every dimension is the velocity of the joint of its name.
    """

    dimensions: tuple[str, ...]
    weights: FloatArray
    prototypes: FloatArray
    prototype_names: tuple[str, ...]
    prototype_concepts: tuple[str, ...]
    features: tuple[Feature, ...] = ()

    def __post_init__(self) -> None:
        d, k = len(self.dimensions), len(self.prototype_names)
        if not self.features:
            object.__setattr__(self, "features", tuple(Feature(x) for x in self.dimensions))
        if len(self.features) != d:
            raise ParameterError(
                f"conceptual space: {len(self.features)} features for {d} dimensions"
            )
        for name, feature in zip(self.dimensions, self.features, strict=True):
            if feature.kind not in FEATURE_KINDS:
                raise ParameterError(
                    f"conceptual space: dimension {name} has feature {feature.kind!r}; valid: "
                    f"{', '.join(FEATURE_KINDS)}"
                )
            windowed = feature.kind != VELOCITY
            if windowed != (math.isfinite(feature.window) and feature.window > 0):
                raise ParameterError(
                    f"conceptual space: dimension {name} ({feature.kind}) has window "
                    f"{feature.window!r} s; a window feature needs a window > 0 s, a velocity none"
                )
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
    def joints(self) -> tuple[str, ...]:
        """The distinct joints the dimensions are features of, in first-appearance order."""
        return tuple(dict.fromkeys(f.joint for f in self.features))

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
        features=tuple(space.feature(d) for d in dims),
    )


# --- validation helpers -------------------------------------------------------------------------


def _named(where: str, make: Callable[[], _P]) -> _P:
    """Run ``make`` and name the detector (not the generic parameter set) in any error."""
    try:
        return make()
    except ParameterError as exc:
        if not where:
            raise
        message = str(exc)
        for generic in ("force parameters", "tactile parameters"):
            message = message.replace(generic, where)
        raise ParameterError(message) from None


def _get(values: Mapping[str, ParameterValue], key: str, default: float) -> float:
    """A resolved number; ``default`` only for a value the node's graph position never reads
    (a threshold or hold-off of a node inside a fusion)."""
    value = values.get(key, default)
    assert isinstance(value, int | float)  # resolved against the schema
    return float(value)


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
