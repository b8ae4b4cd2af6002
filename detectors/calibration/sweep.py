"""Thresholds from labelled data: sweep, trade-off and recommendation (``slipkb calibrate``).

The data are windows (a bag, or the ``window`` groups of a CSV file) whose labels split them
into **segments** (a label holds until the next one or the window's end). A segment is a
*slip* segment when its label is one of the slip labels, a *no-slip* segment when it is one of
the no-slip labels, and left out otherwise (counted in :attr:`LabelledCalibration.ignored`).
The detector runs over each window as on the robot (activated at its first sample, the force
detector taring there), once; the sweep then reads its signal:

* A segment is **detected** at threshold ``th`` when the detector's state is slip at one of
  its samples, i.e. its **peak** (largest ``|slip_force|``, or ``slip_tactile``) is ``>= th``
  (the evaluation's rule for Tables 1-2). A caught slip is a detected slip segment; a false
  alarm is a detected no-slip segment (per window) or a slip event (rising edge, hold-off
  applied, as the detector emits them) inside a no-slip segment (per minute of no-slip data).
* Between two consecutive peaks every threshold gives the same detected segments, so the
  sweep has one point per such interval (at its geometric middle) and is exact per window.
  Events per minute can change inside an interval (a signal that crosses a level twice); they
  are counted at the point, and the recommended value is checked again.
* **Recommendation** for a target false-alarm rate: among the intervals that meet the target
  on the data, those that catch the most slips; of these the widest (ratio of its ends), and
  in it the geometric middle, rounded to two significant digits where that stays inside. A
  threshold just above the largest no-slip peak would meet the target on these data and
  miss it on the next recording; the middle of the widest gap keeps the largest margin to
  both classes (reported as ``margin_below`` / ``margin_above``, ratios to the nearest peaks).
* **Only no-slip data** (no slip segment): the noise-floor rule of :mod:`.thresholds`
  (largest no-slip peak x (1 + margin)), said as such in :attr:`LabelledCalibration.rule`.

The combined detector has two thresholds; this sweep takes one (force or tactile).
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

import numpy as np
from slipkb.detectors.algorithms.batch import (
    Parameters,
    fit_tare,
    resolve_detector_name,
    run,
)
from slipkb.detectors.algorithms.events import events_from_states, signed_states, unsigned_states
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
)
from slipkb.detectors.calibration.thresholds import DEFAULT_MARGIN, round_up
from slipkb.detectors.io.csvfile import Window
from slipkb.ontology.errors import ParameterError, RecordingError

#: The recommendation stays at least this factor above the no-slip data's edge.
DEFAULT_GUARD = 1.25
SLIP = "slip"
NO_SLIP = "no_slip"
_TARGET = re.compile(r"^\s*([0-9.eE+-]+)\s*(%|/min)?\s*$")


@dataclass(frozen=True)
class Target:
    """A false-alarm rate: a fraction of no-slip segments, or alarms per minute of no-slip data.

    Parsed from ``0.05`` or ``5%`` (fraction) and ``2/min`` (per minute).
    """

    rate: float
    unit: str  # "fraction" or "per_minute"

    @classmethod
    def parse(cls, text: str) -> Target:
        match = _TARGET.match(text)
        value = math.nan
        if match:
            try:
                value = float(match[1])
            except ValueError:
                value = math.nan
        if not match or not math.isfinite(value) or value < 0:
            raise ParameterError(
                f"--target-false-alarms {text!r}: expected a fraction of no-slip windows "
                "(0.05 or 5%) or alarms per minute of no-slip data (2/min), >= 0"
            )
        if match[2] == "/min":
            return cls(value, "per_minute")
        fraction = value / 100 if match[2] == "%" else value
        if fraction > 1:
            raise ParameterError(
                f"--target-false-alarms {text!r}: a fraction is at most 1 (or 100%); for "
                "alarms per minute write e.g. 2/min"
            )
        return cls(fraction, "fraction")

    def text(self) -> str:
        if self.unit == "per_minute":
            return f"{self.rate:g} false alarms per minute of no-slip data"
        return f"{self.rate:.3g} of no-slip segments alarmed"

    def to_json(self) -> dict[str, object]:
        return {"rate": self.rate, "unit": self.unit}


@dataclass(frozen=True)
class Segment:
    """One labelled stretch of a window, with the detector's peak over it."""

    window: str | None
    label: str
    kind: str  # SLIP or NO_SLIP
    start: float
    end: float
    peak: float  # nan: the detector was never available in it (e.g. inside the tare)


@dataclass(frozen=True)
class SweepPoint:
    """The outcome of one threshold (the middle of an interval between peaks)."""

    threshold: float
    lower: float  # the interval (lower, upper] around it
    upper: float
    slips_caught: int
    alarmed_segments: int
    false_alarms: int  # events inside no-slip segments

    def to_json(self, no_slip: int, minutes: float, slips: int) -> dict[str, object]:
        return {
            "threshold": self.threshold,
            "slips_caught": self.slips_caught,
            "slips_caught_fraction": self.slips_caught / slips if slips else None,
            "alarmed_no_slip_segments": self.alarmed_segments,
            "false_alarm_fraction": self.alarmed_segments / no_slip if no_slip else None,
            "false_alarms": self.false_alarms,
            "false_alarms_per_minute": self.false_alarms / minutes if minutes > 0 else None,
        }


@dataclass(frozen=True)
class LabelledCalibration:
    """The result of :func:`calibrate_labelled`."""

    detector: str
    signal: str
    parameter: str
    shipped: float
    rule: str
    target: Target
    recommended: float
    segments: tuple[Segment, ...]
    points: tuple[SweepPoint, ...]
    chosen: SweepPoint
    margin_below: float | None
    margin_above: float | None
    no_slip_minutes: float
    at_shipped: SweepPoint | None = None
    ignored: dict[str, int] = field(default_factory=dict)
    unscored: int = 0
    sources: tuple[str, ...] = ()

    @property
    def slips(self) -> int:
        return sum(1 for s in self.segments if s.kind == SLIP)

    @property
    def no_slips(self) -> int:
        return sum(1 for s in self.segments if s.kind == NO_SLIP)

    def rate(self, point: SweepPoint) -> float:
        """The point's false-alarm rate in the target's unit."""
        if self.target.unit == "per_minute":
            return point.false_alarms / self.no_slip_minutes if self.no_slip_minutes > 0 else 0.0
        return point.alarmed_segments / self.no_slips if self.no_slips else 0.0

    def to_json(self) -> dict[str, object]:
        slips, no_slips, minutes = self.slips, self.no_slips, self.no_slip_minutes
        chosen = self.chosen.to_json(no_slips, minutes, slips)
        return {
            "detector": self.detector,
            "labelled": True,
            "rule": self.rule,
            "target": self.target.to_json(),
            "floors": [
                {
                    "signal": self.signal,
                    "parameter": self.parameter,
                    "recommended": self.recommended,
                    "shipped": self.shipped,
                    "margin_below": self.margin_below,
                    "margin_above": self.margin_above,
                    **{k: v for k, v in chosen.items() if k != "threshold"},
                }
            ],
            "at_shipped": None if self.at_shipped is None
            else self.at_shipped.to_json(no_slips, minutes, slips),
            "segments": {"slip": slips, "no_slip": no_slips, "unscored": self.unscored,
                         "ignored_labels": self.ignored},
            "no_slip_minutes": minutes,
            "sweep": [p.to_json(no_slips, minutes, slips) for p in self.points],
            "sources": list(self.sources),
        }


@dataclass
class _Run:
    window: Window
    t: np.ndarray
    value: np.ndarray  # the signal, 0 where unavailable
    hold_off: float


def _segments(run_: _Run, slip: Collection[str], no_slip: Collection[str],
              ignored: dict[str, int]) -> list[Segment]:
    rec = run_.window.recording
    labels = rec.labels
    if labels is None or not labels.names:
        raise RecordingError(
            "no labels; labelled calibration needs a label per window (CSV column 'label') "
            "or a label topic (--label-topic)",
            file=rec.source or None,
        )
    t = run_.t
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    last = float(t[-1]) + period if len(t) else 0.0
    out = []
    for i, name in enumerate(labels.names):
        start = float(labels.t[i])
        end = float(labels.t[i + 1]) if i + 1 < len(labels.names) else max(last, start)
        if name in slip:
            kind = SLIP
        elif name in no_slip:
            kind = NO_SLIP
        else:
            ignored[name] = ignored.get(name, 0) + 1
            continue
        inside = (t >= start) & (t < end)
        mag = np.abs(run_.value[inside])
        peak = float(mag.max()) if mag.size else math.nan
        out.append(Segment(run_.window.name, name, kind, start, end, peak))
    return out


def _signal(name: str, params: Parameters) -> tuple[str, float, bool, float]:
    """(signal, shipped threshold, signed, hold_off) of a one-threshold detector."""
    if isinstance(params, CombinedParameters):
        raise ParameterError(
            f"{name}: labelled calibration sweeps one threshold; the combined detector has "
            "two (calibrate force_slip_detector and tactile_slip_detector separately)"
        )
    if isinstance(params, ForceParameters):
        return "slip_force", params.threshold, True, params.hold_off
    return "slip_tactile", params.threshold, False, params.hold_off


def calibrate_labelled(
    name: str,
    windows: Sequence[Window],
    params: Parameters,
    *,
    slip_labels: Collection[str],
    no_slip_labels: Collection[str],
    target: Target,
    margin: float = DEFAULT_MARGIN,
    tare_seconds: float | None = None,
    guard: float = DEFAULT_GUARD,
) -> LabelledCalibration:
    """Sweep one detector's threshold over labelled windows and recommend one.

    Args:
        name: the force or tactile detector (full or short name).
        windows: the labelled windows (from :func:`~slipkb.detectors.io.recordings.read_windows`).
        params: the detector's parameters (its threshold is the "shipped" one).
        slip_labels, no_slip_labels: the data's own label names of each class.
        target: the false-alarm rate the recommendation must meet on the data.
        margin: the noise-floor rule's margin, used with only no-slip data.
        tare_seconds: the tare in seconds per window (None: the parameters' samples).
        guard: the recommendation stays at least this factor above the no-slip edge (the
            lowest threshold from which the target is met on the data).

    Raises:
        ParameterError: a label given in both sets, a label the data do not have (lists
            theirs), no no-slip segment, the combined detector, a tare that covers a window.
        RecordingError: a window without labels.
    """
    full = resolve_detector_name(name)
    signal, shipped, signed, hold_off = _signal(full, params)
    if not math.isfinite(guard) or guard < 1:
        raise ParameterError(f"guard must be a finite number >= 1, got {guard}")
    both = sorted(set(slip_labels) & set(no_slip_labels))
    if both:
        raise ParameterError(f"labels {both} are given as slip and as no-slip")
    if not windows:
        raise ParameterError("no windows to calibrate on")
    runs: list[_Run] = []
    for window in windows:
        rec = window.recording
        where = rec.source or (f"window {window.name}" if window.name else "")
        p = fit_tare(params, rec, seconds=tare_seconds, where=where)
        trace = run(full, rec, p)
        value = np.where(np.asarray(trace.available, dtype=bool), trace.value, 0.0)
        runs.append(_Run(window, np.asarray(trace.t), np.asarray(value), hold_off))
    seen = sorted({n for r in runs if r.window.recording.labels for n in
                   r.window.recording.labels.names})
    missing = sorted((set(slip_labels) | set(no_slip_labels)) - set(seen))
    if missing:
        raise ParameterError(
            f"labels {missing} do not occur in the data; its labels are: {', '.join(seen)}"
        )
    ignored: dict[str, int] = {}
    per_run = [_segments(r, slip_labels, no_slip_labels, ignored) for r in runs]
    segments = [s for segs in per_run for s in segs]
    scored = [s for s in segments if math.isfinite(s.peak)]
    unscored = len(segments) - len(scored)
    no_slip = [s for s in scored if s.kind == NO_SLIP]
    slips = [s for s in scored if s.kind == SLIP]
    if not no_slip:
        raise ParameterError(
            "no no-slip segment to measure false alarms on; give --no-slip-labels with labels "
            f"of the data ({', '.join(seen)})"
        )
    minutes = sum(s.end - s.start for s in no_slip) / 60.0
    quiet = [[s for s in segs if s.kind == NO_SLIP and math.isfinite(s.peak)] for segs in per_run]

    def outcome(th: float, lower: float, upper: float) -> SweepPoint:
        caught = sum(1 for s in slips if s.peak >= th)
        alarmed = sum(1 for s in no_slip if s.peak >= th)
        events = 0
        for r, segs in zip(runs, quiet, strict=True):
            if not segs:
                continue
            states = signed_states(r.value, th) if signed else unsigned_states(r.value, th)
            for e in events_from_states(r.t, states, r.value, r.hold_off):
                events += any(s.start <= e.t < s.end for s in segs)
        return SweepPoint(th, lower, upper, caught, alarmed, events)

    peaks = sorted({s.peak for s in scored if s.peak > 0})
    if not slips:
        floor = max(s.peak for s in no_slip)
        recommended = round_up(floor * (1.0 + margin)) if floor > 0 else shipped
        point = outcome(recommended, floor, math.inf)
        return LabelledCalibration(
            detector=full, signal=signal, parameter="threshold", shipped=shipped,
            rule=f"only no-slip data: the noise-floor rule, recommended = largest no-slip peak "
            f"x (1 + {margin:g}), rounded up to 2 significant digits (no slip segment to "
            "sweep against)",
            target=target, recommended=recommended, segments=tuple(segments),
            points=(point,), chosen=point, margin_below=recommended / floor if floor else None,
            margin_above=None, no_slip_minutes=minutes, ignored=ignored, unscored=unscored,
            at_shipped=outcome(shipped, shipped, shipped),
            sources=tuple(r.window.recording.source for r in runs),
        )
    bounds = list(zip(peaks, [*peaks[1:], math.inf], strict=True))
    points = [
        outcome(math.sqrt(lo * hi) if math.isfinite(hi) else lo * 2.0, lo, hi)
        for lo, hi in bounds
    ]
    result = LabelledCalibration(
        detector=full, signal=signal, parameter="threshold", shipped=shipped, rule="",
        target=target, recommended=math.nan, segments=tuple(segments), points=tuple(points),
        chosen=points[-1], margin_below=None, margin_above=None, no_slip_minutes=minutes,
    )
    # The lowest threshold from which every higher one meets the target on the data (the
    # per-minute count need not fall monotonically), then the guard above it.
    k = len(points)
    while k > 0 and result.rate(points[k - 1]) <= target.rate + 1e-12:
        k -= 1
    edge = points[k].lower if k < len(points) else points[-1].upper
    lower = edge * guard
    upper = min((s.peak for s in slips if s.peak >= lower), default=math.inf)
    if math.isfinite(upper):
        recommended = _inside(math.sqrt(lower * upper), lower, upper)
    else:
        recommended = round_up(lower)
    again = outcome(recommended, lower, upper)
    best = again.slips_caught
    rule = (
        f"labelled: the lowest threshold from which every higher one meets {target.text()} "
        f"on the data, times the guard {guard:g}; from there the thresholds catching the most "
        "slips reach up to the next slip peak; recommended = the geometric middle of that "
        "range (the widest margin to both classes), rounded to 2 significant digits where "
        "that stays inside it"
    )
    if best == 0:
        rule += "; no threshold that meets the target catches a slip"
    return LabelledCalibration(
        detector=full, signal=signal, parameter="threshold", shipped=shipped, rule=rule,
        target=target, recommended=recommended, segments=tuple(segments),
        points=tuple(points), chosen=again,
        margin_below=recommended / edge,
        margin_above=upper / recommended if math.isfinite(upper) else None,
        no_slip_minutes=minutes, ignored=ignored, unscored=unscored,
        at_shipped=outcome(shipped, shipped, shipped),
        sources=tuple(r.window.recording.source for r in runs),
    )


def _inside(value: float, lower: float, upper: float) -> float:
    """``value`` with the fewest significant digits (from 2) that stays in ``(lower, upper)``."""
    for digits in range(2, 17):
        rounded = float(f"{value:.{digits - 1}e}")
        if lower < rounded < upper:
            return rounded
    return value
