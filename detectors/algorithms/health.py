"""Sensor health: is a detector's input stream alive, or would "no slip" be a lie?

A dead wrench sensor that publishes zeros, a frozen driver that re-sends its last array, a
stream that trickles in at a tenth of its rate, or NaN readings all make a detector quiet. This
module turns them into a state with a human reason, one per sensor, so the tools can say it
first and the worker can report the sensor unavailable (the rules then choose a detector that
does not need it).

States (checked in this order, the first that holds wins):

=============  =================================================================================
``no_data``    no sample at all (batch: the stream is absent or empty in the window; streaming:
               :meth:`SensorHealth.check` after ``silence`` s without a sample)
``nan``        this sample holds a NaN or infinite value
``all_zero``   every value of the last ``zero_samples`` samples is exactly 0 (only for sensors
               whose zero means dead: a wrench always reads gravity and noise, while a tactile
               pad out of contact reads exactly 0 in the DSA's dead band)
``frozen``     the last ``frozen_samples`` samples are identical (value for value, not all zero)
``low_rate``   fewer than ``min_rate_fraction`` x ``rate_hz`` x ``rate_window`` samples in the
               last ``rate_window`` s, once the stream has run that long since it (re)started
``healthy``    none of these
=============  =================================================================================

Thresholds come from the sensor's declared rate in the knowledge base (``slip:rateHz``) through
:func:`limits_for`: ``frozen_samples`` and ``zero_samples`` are :data:`FROZEN_SECONDS` of
samples at that rate (at least :data:`MIN_RUN`); without a declared rate they are
:data:`DEFAULT_RUN` samples and the rate is not checked. A stream restarts after a silence
longer than ``silence`` s (the rate window starts again, so a stream coming back is not called
slow while its window fills).

:func:`check_stream` is the batch form over a whole stream (per-sample state codes, the episodes
with their reasons); :class:`SensorHealth` the streaming one. Both give the same state at every
sample (tests hold them to it).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
from slipkb.detectors.algorithms.streams import FloatArray, Recording
from slipkb.ontology.model import KnowledgeBase

HealthState: TypeAlias = Literal["healthy", "no_data", "nan", "all_zero", "frozen", "low_rate"]
#: State codes of :class:`HealthTrace.states`, index = code.
STATE_NAMES: tuple[HealthState, ...] = (
    "healthy",
    "no_data",
    "nan",
    "all_zero",
    "frozen",
    "low_rate",
)
_CODE = {name: code for code, name in enumerate(STATE_NAMES)}

#: Seconds of identical (or all-zero) samples, at the declared rate, that count as frozen (dead).
FROZEN_SECONDS = 0.5
#: The fewest identical samples that count as frozen, however slow the declared rate.
MIN_RUN = 5
#: Identical samples that count as frozen for a sensor with no declared rate.
DEFAULT_RUN = 25
#: A stream below this share of its declared rate is ``low_rate``.
MIN_RATE_FRACTION = 0.5
#: Seconds over which the rate is counted.
RATE_WINDOW = 1.0
#: Seconds without a sample after which a stream is silent (``no_data``) and later restarts.
SILENCE = 0.5

#: Data types whose exact zero means a dead sensor (a tactile pad out of contact reads 0).
_ZERO_IS_DEAD = {"wrench": True, "pressure_matrix": False}
_HINTS: dict[HealthState, str] = {
    "no_data": "not publishing, or the wrong topic?",
    "nan": "a driver or calibration fault?",
    "all_zero": "dead or unplugged?",
    "frozen": "a hung driver re-sending its last message?",
    "low_rate": "an overloaded driver or link?",
}


@dataclass(frozen=True)
class HealthLimits:
    """When a stream counts as sick (see the module docstring; :func:`limits_for` fills it in).

    Attributes:
        rate_hz: the declared rate; None: the rate is not checked.
        frozen_samples: identical samples in a row that count as frozen.
        zero_samples: all-zero samples in a row that count as dead.
        zero_is_dead: whether all-zero samples are sick at all.
        min_rate_fraction: below this share of ``rate_hz`` a stream is ``low_rate``.
        rate_window: seconds the rate is counted over.
        silence: seconds without a sample that make a stream silent (and restart it).
    """

    rate_hz: float | None = None
    frozen_samples: int = DEFAULT_RUN
    zero_samples: int = DEFAULT_RUN
    zero_is_dead: bool = True
    min_rate_fraction: float = MIN_RATE_FRACTION
    rate_window: float = RATE_WINDOW
    silence: float = SILENCE

    def __post_init__(self) -> None:
        if self.frozen_samples < 2 or self.zero_samples < 1:
            raise ValueError(
                f"frozen_samples must be >= 2 and zero_samples >= 1, got "
                f"{self.frozen_samples}, {self.zero_samples}"
            )
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")

    @property
    def min_samples(self) -> float:
        """Samples a healthy stream has at least in one rate window (0: rate not checked)."""
        if self.rate_hz is None:
            return 0.0
        return self.min_rate_fraction * self.rate_hz * self.rate_window


def limits_for(
    sensor: str, kb: KnowledgeBase | None, *, silence: float = SILENCE
) -> HealthLimits:
    """The limits of ``sensor`` from its declared rate and data type in ``kb`` (else defaults)."""
    known = {s.name: s for s in kb.sensors} if kb is not None else {}
    spec = known.get(sensor)
    zero_is_dead = _ZERO_IS_DEAD.get(spec.data_type if spec else _type_of(sensor), True)
    if spec is None or not spec.rate_hz > 0:
        return HealthLimits(zero_is_dead=zero_is_dead, silence=silence)
    run = max(MIN_RUN, round(FROZEN_SECONDS * spec.rate_hz))
    return HealthLimits(
        rate_hz=float(spec.rate_hz),
        frozen_samples=run,
        zero_samples=run,
        zero_is_dead=zero_is_dead,
        silence=silence,
    )


def _type_of(sensor: str) -> str:
    return "pressure_matrix" if sensor.startswith("tactile") else "wrench"


@dataclass(frozen=True)
class Health:
    """A sensor's state now, with the reason a person reads (empty when healthy)."""

    sensor: str
    state: HealthState
    reason: str = ""
    since: float | None = None

    @property
    def healthy(self) -> bool:
        return self.state == "healthy"


# --- the reasons ----------------------------------------------------------------------------------


def _reason(
    sensor: str,
    state: HealthState,
    limits: HealthLimits,
    *,
    count: int,
    where: str,
    value: float = 0.0,
    rate: float = 0.0,
) -> str:
    """One line: what is wrong, how much of it, where, and a guess at why."""
    hint = _HINTS.get(state, "")
    if state == "no_data":
        text = f"no message{where}"
    elif state == "nan":
        text = f"non-finite values (NaN or infinity) in {_messages(count)}{where}"
    elif state == "all_zero":
        text = f"every value is 0.0 in {_messages(count)}{where}"
    elif state == "frozen":
        text = f"the same values ({value:.6g}, ...) repeated in {_messages(count)}{where}"
    else:
        declared = limits.rate_hz or 0.0
        text = f"{rate:.3g} messages/s{where}, declared {declared:g} Hz"
    return f"{sensor}: {text} ({hint})" if hint else f"{sensor}: {text}"


def _messages(n: int) -> str:
    return f"{n} message" if n == 1 else f"{n} messages"


# --- streaming ------------------------------------------------------------------------------------


class SensorHealth:
    """The health of one sensor's stream, a sample at a time (the batch :func:`check_stream`'s
    twin: the state after each :meth:`feed` equals that sample's batch state).

    Args:
        sensor: the sensor's name (for the reasons).
        limits: when the stream is sick (:func:`limits_for`).
    """

    def __init__(self, sensor: str, limits: HealthLimits | None = None) -> None:
        self.sensor = sensor
        self.limits = limits or HealthLimits()
        self.reset()

    def reset(self) -> None:
        """Forget the stream (as if no sample had come)."""
        self._last: np.ndarray | None = None
        self._last_t: float | None = None
        self._same = 0  # samples in a row equal to their predecessor, + 1
        self._zero = 0  # all-zero samples in a row
        self._bad = 0  # non-finite samples in a row
        self._times: deque[float] = deque()
        self._segment_start = 0.0
        self._run_start = 0.0
        self.health = Health(self.sensor, "no_data", self._silent_reason(None))

    def feed(self, t: float, values: Sequence[float] | FloatArray | Sequence[FloatArray]) -> Health:
        """Take one sample (every value of one message, any shape) at time ``t`` (s)."""
        arr = _flat(values)
        lim = self.limits
        if self._last_t is None or t - self._last_t > lim.silence:
            self._segment_start = t
        self._last_t = t
        self._times.append(t)
        while self._times[0] <= t - lim.rate_window:
            self._times.popleft()
        finite = bool(np.all(np.isfinite(arr)))
        zero = finite and not np.any(arr)
        same = self._last is not None and arr.shape == self._last.shape and bool(
            np.array_equal(arr, self._last)
        )
        self._bad = self._bad + 1 if not finite else 0
        self._zero = self._zero + 1 if zero else 0
        if not same:
            self._run_start = t
        self._same = self._same + 1 if same else 1
        self._last = arr
        state = _state(
            finite=finite,
            zero_run=self._zero,
            same_run=self._same,
            zero=zero,
            in_window=len(self._times),
            age=t - self._segment_start,
            limits=lim,
        )
        if state != self.health.state:
            self.health = Health(self.sensor, state, self._reason_now(state, t, arr), t)
        return self.health

    def check(self, now: float) -> Health:
        """The state at ``now`` (s) between samples: ``no_data`` once the stream is silent."""
        silent = self._last_t is None or now - self._last_t > self.limits.silence
        if silent and self.health.state != "no_data":
            self.health = Health(self.sensor, "no_data", self._silent_reason(now), now)
        return self.health

    def _silent_reason(self, now: float | None) -> str:
        if self._last_t is None or now is None:
            return _reason(self.sensor, "no_data", self.limits, count=0, where=" yet")
        where = f" for {now - self._last_t:.3g} s (the last at t={self._last_t:.3f} s)"
        return _reason(self.sensor, "no_data", self.limits, count=0, where=where)

    def _reason_now(self, state: HealthState, t: float, arr: np.ndarray) -> str:
        lim = self.limits
        if state == "healthy":
            return ""
        if state == "nan":
            return _reason(self.sensor, state, lim, count=self._bad, where=f" at t={t:.3f} s")
        if state == "all_zero":
            return _reason(self.sensor, state, lim, count=self._zero, where=" in a row")
        if state == "frozen":
            value = float(arr.flat[0]) if arr.size else 0.0
            where = f" in a row since t={self._run_start:.3f} s"
            return _reason(self.sensor, state, lim, count=self._same, where=where, value=value)
        rate = len(self._times) / lim.rate_window
        return _reason(
            self.sensor, state, lim, count=0, where=f" in the last {lim.rate_window:g} s", rate=rate
        )


def _flat(values: Sequence[float] | FloatArray | Sequence[FloatArray]) -> np.ndarray:
    if isinstance(values, np.ndarray):
        return values.astype(np.float64, copy=False).ravel()
    if len(values) and isinstance(values[0], np.ndarray):
        return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in values])
    return np.asarray(values, dtype=np.float64).ravel()


def _state(
    *,
    finite: bool,
    zero_run: int,
    same_run: int,
    zero: bool,
    in_window: int,
    age: float,
    limits: HealthLimits,
) -> HealthState:
    # The one rule, shared by both forms (the batch form computes the same runs with numpy).
    if not finite:
        return "nan"
    if limits.zero_is_dead and zero_run >= limits.zero_samples:
        return "all_zero"
    if not zero and same_run >= limits.frozen_samples:
        return "frozen"
    if limits.rate_hz is not None and age >= limits.rate_window and in_window < limits.min_samples:
        return "low_rate"
    return "healthy"


# --- batch ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Episode:
    """A stretch of samples in one unhealthy state: ``[start, end]`` (s), ``samples`` of them."""

    state: HealthState
    start: float
    end: float
    samples: int
    reason: str

    def to_json(self) -> dict[str, object]:
        return {
            "state": self.state,
            "start": self.start,
            "end": self.end,
            "samples": self.samples,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class HealthTrace:
    """The batch check of one sensor's stream.

    Attributes:
        sensor: the sensor's name.
        t: ``(n,)`` sample times.
        states: ``(n,)`` state codes (:data:`STATE_NAMES`), equal to :class:`SensorHealth`'s.
        episodes: the unhealthy stretches in time order, each with its reason.
    """

    sensor: str
    t: FloatArray
    states: np.ndarray
    episodes: tuple[Episode, ...]

    @property
    def healthy(self) -> bool:
        return not self.episodes

    @property
    def reasons(self) -> list[str]:
        return [e.reason for e in self.episodes]

    def to_json(self) -> dict[str, object]:
        return {
            "sensor": self.sensor,
            "healthy": self.healthy,
            "samples": len(self.t),
            "episodes": [e.to_json() for e in self.episodes],
        }


def check_stream(
    sensor: str, t: FloatArray, values: FloatArray, limits: HealthLimits | None = None
) -> HealthTrace:
    """The health of a whole stream.

    Args:
        sensor: the sensor's name (for the reasons).
        t: ``(n,)`` sample times (s), non-decreasing.
        values: ``(n, ...)`` every value of each sample (flattened per sample).
        limits: when the stream is sick (:func:`limits_for`).
    """
    lim = limits or HealthLimits()
    t = np.asarray(t, dtype=np.float64)
    n = int(t.shape[0])
    if n == 0:
        reason = _reason(sensor, "no_data", lim, count=0, where=" in the recording")
        episode = Episode("no_data", 0.0, 0.0, 0, reason)
        return HealthTrace(sensor, t, np.zeros(0, dtype=np.int8), (episode,))
    v = np.asarray(values, dtype=np.float64).reshape(n, -1)
    finite = np.all(np.isfinite(v), axis=1)
    zero = finite & ~np.any(v, axis=1)
    same = np.zeros(n, dtype=bool)
    same[1:] = np.all(v[1:] == v[:-1], axis=1)
    zero_run = _runs(zero)
    same_run = _runs(same) + 1
    restart = np.ones(n, dtype=bool)
    restart[1:] = (t[1:] - t[:-1]) > lim.silence
    segment_start = t[np.maximum.accumulate(np.where(restart, np.arange(n), 0))]
    in_window = np.arange(1, n + 1) - np.searchsorted(t, t - lim.rate_window, side="right")
    age = t - segment_start
    states = np.array(
        [
            _CODE[
                _state(
                    finite=bool(finite[i]),
                    zero_run=int(zero_run[i]),
                    same_run=int(same_run[i]),
                    zero=bool(zero[i]),
                    in_window=int(in_window[i]),
                    age=float(age[i]),
                    limits=lim,
                )
            ]
            for i in range(n)
        ],
        dtype=np.int8,
    )
    episodes = []
    for state, i, j in _stretches(states):
        if state == "healthy":
            continue
        episodes.append(
            _episode(sensor, state, lim, t, v, i, j, n=n)
        )
    return HealthTrace(sensor, t, states, tuple(episodes))


def _runs(flags: np.ndarray) -> np.ndarray:
    """``(n,)`` how many of ``flags`` in a row are True, ending at each sample (0 if False)."""
    idx = np.arange(len(flags))
    last_false = np.maximum.accumulate(np.where(~flags, idx, -1))
    return np.where(flags, idx - last_false, 0)


def _stretches(states: np.ndarray) -> list[tuple[HealthState, int, int]]:
    """``(state, first index, last index)`` of each run of equal states."""
    if len(states) == 0:
        return []
    cuts = np.flatnonzero(states[1:] != states[:-1]) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts - 1, [len(states) - 1]])
    pairs = zip(starts, ends, strict=True)
    return [(STATE_NAMES[int(states[i])], int(i), int(j)) for i, j in pairs]


def _episode(
    sensor: str,
    state: HealthState,
    lim: HealthLimits,
    t: FloatArray,
    v: np.ndarray,
    i: int,
    j: int,
    *,
    n: int,
) -> Episode:
    # The run that made the state started before its first sick sample: count it whole.
    first = i
    if state == "all_zero":
        first = max(0, i - lim.zero_samples + 1)
    elif state == "frozen":
        first = max(0, i - lim.frozen_samples + 1)
    count = j - first + 1
    whole = first == 0 and j == n - 1
    where = "" if whole else f" from t={t[first]:.3f} to {t[j]:.3f} s"
    rate = 0.0
    if state == "low_rate":
        span = float(t[j] - t[i])
        rate = (j - i) / span if span > 0 else 0.0
        where = f" from t={t[i]:.3f} to {t[j]:.3f} s"
    value = float(v[first].flat[0]) if v.shape[1] else 0.0
    reason = _reason(sensor, state, lim, count=count, where=where, value=value, rate=rate)
    return Episode(state, float(t[first]), float(t[j]), count, reason)


#: Recording stream of each detector sensor.
STREAM_OF_SENSOR = {"wrench_sensor": "wrench", "tactile_sensor": "tactile"}


def stream_values(recording: Recording, sensor: str) -> tuple[FloatArray, FloatArray] | None:
    """``(t, values (n, k))`` of ``sensor``'s stream in ``recording`` (None: not recorded)."""
    if sensor == "wrench_sensor":
        w = recording.wrench
        if w is None:
            return None
        # The force only: what a worker's wrench samples carry and the detectors read.
        return w.t, w.force
    if sensor == "tactile_sensor":
        s = recording.tactile
        if s is None:
            return None
        n = len(s)
        return s.t, np.concatenate([p.reshape(n, -1) for p in s.pads], axis=1)
    raise ValueError(f"sensor {sensor!r} has no stream; known: {', '.join(STREAM_OF_SENSOR)}")


def check_recording(
    recording: Recording, sensors: Sequence[str], kb: KnowledgeBase | None
) -> dict[str, HealthTrace]:
    """The batch check of each of ``sensors`` (``wrench_sensor``, ``tactile_sensor``)."""
    out = {}
    for sensor in sensors:
        limits = limits_for(sensor, kb)
        data = stream_values(recording, sensor)
        if data is None:
            empty = np.zeros(0)
            out[sensor] = check_stream(sensor, empty, empty.reshape(0, 1), limits)
        else:
            out[sensor] = check_stream(sensor, data[0], data[1], limits)
    return out
