"""Thresholds from a recording without slip (``slipkb calibrate``).

The detector runs over the recording as it would on the robot (activated at the first sample,
so the force detector tares the weight held then). On a recording in which nothing slips,
every value of its continuous signal is noise, so:

* **noise floor** = the largest magnitude of the signal while the detector is available
  (``|slip_force|`` for the signed force signal, ``slip_tactile`` for the tactile signal; the
  combined detector has both, the force signal taken at its tactile frames). The median and
  the 95th / 99th percentiles are reported beside it, to show how peaky the noise is.
* **recommended threshold** = floor x (1 + margin), rounded up to two significant digits.
  The default margin 9 puts the threshold at ten times the largest value seen: a single
  recording is a small sample of a sensor's noise (a firmer grasp, more pads in contact or
  a moving arm raise it), and an order of magnitude is the headroom the paper's own force
  threshold has over the LWR4 estimate's noise.
* **alarms** = slip events at the threshold the knowledge base ships (and at the recommended
  one, which is 0 by construction unless the margin is negative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from slipkb.detectors.algorithms.batch import (
    Parameters,
    resolve_detector_name,
    run,
    with_thresholds,
)
from slipkb.detectors.algorithms.events import SlipEvent
from slipkb.detectors.algorithms.frames import SlipTrace
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
    TactileParameters,
)
from slipkb.detectors.algorithms.streams import Recording
from slipkb.ontology.errors import ParameterError, RecordingError

#: threshold = floor x (1 + DEFAULT_MARGIN): ten times the largest no-slip value.
DEFAULT_MARGIN = 9.0


@dataclass(frozen=True)
class NoiseFloor:
    """The noise of one continuous signal and the threshold it suggests.

    Attributes:
        signal: ``slip_force`` or ``slip_tactile``.
        parameter: the detector parameter it sets (``threshold``, ``force_threshold``, ...).
        samples: how many values the floor was taken over (the detector available).
        floor: the largest magnitude; ``at`` is its time (s from the recording's start).
        median, p95, p99: percentiles of the magnitude.
        recommended: floor x (1 + margin), rounded up to two significant digits.
        shipped: the threshold the knowledge base (or the defaults) ships.
    """

    signal: str
    parameter: str
    samples: int
    floor: float
    at: float
    median: float
    p95: float
    p99: float
    recommended: float
    shipped: float

    @property
    def shipped_margin(self) -> float:
        """How many times the floor the shipped threshold is (inf for a zero floor)."""
        return self.shipped / self.floor if self.floor > 0 else math.inf

    def to_json(self) -> dict[str, object]:
        return {
            "signal": self.signal,
            "parameter": self.parameter,
            "samples": self.samples,
            "floor": self.floor,
            "at": self.at,
            "median": self.median,
            "p95": self.p95,
            "p99": self.p99,
            "recommended": self.recommended,
            "shipped": self.shipped,
            "shipped_over_floor": None if math.isinf(self.shipped_margin) else self.shipped_margin,
        }


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`."""

    detector: str
    margin: float
    floors: tuple[NoiseFloor, ...]
    alarms_shipped: tuple[SlipEvent, ...]
    alarms_recommended: tuple[SlipEvent, ...]
    stats: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        return {
            "detector": self.detector,
            "margin": self.margin,
            "rule": "recommended = floor x (1 + margin), rounded up to 2 significant digits; "
            "floor = largest |signal| while the detector is available",
            "floors": [f.to_json() for f in self.floors],
            "alarms_at_shipped": len(self.alarms_shipped),
            "alarms_at_recommended": len(self.alarms_recommended),
            "events_at_shipped": [e.to_json() for e in self.alarms_shipped],
            "stats": self.stats,
        }


def round_up(value: float, digits: int = 2) -> float:
    """``value`` rounded up to ``digits`` significant digits (0 stays 0)."""
    if value <= 0 or not math.isfinite(value):
        return value
    exponent = math.floor(math.log10(value)) - (digits - 1)
    scale = 10.0**exponent
    # The small tolerance keeps 1.2 from becoming 1.3 through floating-point noise.
    return round(math.ceil(value / scale - 1e-9) * scale, max(0, -exponent))


def _floor(
    signal: str,
    parameter: str,
    t: np.ndarray,
    values: np.ndarray,
    margin: float,
    shipped: float,
    source: str = "",
) -> NoiseFloor:
    mag = np.abs(np.asarray(values, dtype=np.float64))
    if mag.size == 0:
        raise RecordingError(
            f"no {signal} values to calibrate on (the detector was never available: is the "
            "recording shorter than the tare?)",
            file=source or None,
        )
    k = int(np.argmax(mag))
    floor = float(mag[k])
    return NoiseFloor(
        signal=signal,
        parameter=parameter,
        samples=int(mag.size),
        floor=floor,
        at=float(t[k]),
        median=float(np.median(mag)),
        p95=float(np.percentile(mag, 95)),
        p99=float(np.percentile(mag, 99)),
        recommended=round_up(floor * (1.0 + margin)),
        shipped=shipped,
    )


def calibrate(
    name: str, recording: Recording, params: Parameters, *, margin: float = DEFAULT_MARGIN
) -> Calibration:
    """Noise floor and recommended threshold(s) of one detector on a no-slip recording.

    Args:
        name: the detector (full or short name).
        recording: a recording in which nothing slips.
        params: the shipped parameters (their thresholds are the "shipped" ones).
        margin: threshold = floor x (1 + margin).

    Returns:
        The floors, the recommended thresholds and the alarms at shipped and recommended.
    """
    if not math.isfinite(margin) or margin < 0:
        raise ParameterError(f"margin must be a finite number >= 0, got {margin}")
    full = resolve_detector_name(name)
    trace = run(full, recording, params)
    ok = np.asarray(trace.available, dtype=bool)
    floors: list[NoiseFloor] = []
    if isinstance(params, ForceParameters):
        floors.append(_floor("slip_force", "threshold", trace.t[ok], trace.value[ok], margin,
                             params.threshold, recording.source))
    elif isinstance(params, TactileParameters):
        floors.append(_floor("slip_tactile", "threshold", trace.t[ok], trace.value[ok], margin,
                             params.threshold, recording.source))
    else:
        tactile_all = trace.signals.get("tactile", trace.value)
        # Tactile noise counts wherever the tactile signal exists, force only where available.
        floors.append(_floor("slip_tactile", "tactile_threshold", trace.t, tactile_all, margin,
                             params.tactile.threshold, recording.source))
        floors.append(_floor("slip_force", "force_threshold", trace.t[ok],
                             trace.signals["force"][ok], margin, params.force.threshold,
                             recording.source))
    recommended = _recommended(params, floors)
    again: SlipTrace = run(full, recording, recommended)
    stats = dict(trace.stats)
    stats["unavailable"] = float((~ok).sum())
    return Calibration(
        detector=full,
        margin=margin,
        floors=tuple(floors),
        alarms_shipped=tuple(trace.events),
        alarms_recommended=tuple(again.events),
        stats=stats,
    )


def _recommended(params: Parameters, floors: list[NoiseFloor]) -> Parameters:
    # A zero floor (a signal that never moved) recommends 0, which is no threshold: keep the
    # shipped value then.
    values = {f.parameter: (f.recommended if f.recommended > 0 else f.shipped) for f in floors}
    if isinstance(params, CombinedParameters):
        return with_thresholds(
            params, force=values["force_threshold"], tactile=values["tactile_threshold"]
        )
    return with_thresholds(params, threshold=values["threshold"])
