"""Combined slip detector (§2.1): ``slip_up`` / ``slip_down`` / none from both signals.

``slip_up`` if ``slip_tactile >= threshold_tactile`` and ``slip_force >= threshold_force``;
``slip_down`` if ``slip_tactile >= threshold_tactile`` and ``slip_force <= -threshold_force``;
none otherwise.

**Alignment of the two rates** (tactile 30 Hz, wrench 50 Hz): the output is computed at each
tactile frame, with the force signal of the latest wrench sample at or before that frame's
time (sample-and-hold; at equal times the wrench sample counts as before). The force there is
*unavailable*, and the output is none, when there is no such sample yet, when that sample was
still taring the object's weight (:mod:`.force`), or when it is older than the force
``stale_after`` (the wrench sensor stopped). A streaming detector must be fed in time order,
wrench before tactile at equal times; then it equals the batch path.

The continuous ``value`` reported is ``slip_tactile``; the aligned force is in
``SlipTrace.signals["force"]``; events follow :mod:`.events` (rising edges with hold-off).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from slipkb.detectors.algorithms.events import (
    NONE,
    SLIP_DOWN,
    SLIP_UP,
    STATE_NAMES,
    EventGate,
    StateArray,
    events_from_states,
)
from slipkb.detectors.algorithms.force import ForceSlipDetector, check_force, tared_force_signal
from slipkb.detectors.algorithms.frames import (
    Sample,
    SlipOutput,
    SlipTrace,
    TactileFrame,
    WrenchSample,
)
from slipkb.detectors.algorithms.params import CombinedParameters
from slipkb.detectors.algorithms.streams import FloatArray, TactileStream, WrenchStream
from slipkb.detectors.algorithms.tactile import TactileSlipDetector, tactile_trace
from slipkb.ontology.errors import SignalError

NAME = "combined_slip_detector"


def combined_states(
    tactile: FloatArray,
    force: FloatArray,
    available: np.ndarray,
    tactile_threshold: float,
    force_threshold: float,
) -> StateArray:
    """§2.1 per tactile frame; all arrays ``(n,)``, force already aligned to the frames."""
    touch = (tactile >= tactile_threshold) & available
    out = np.full(tactile.shape, NONE, dtype=np.int8)
    out[touch & (force >= force_threshold)] = SLIP_UP
    out[touch & (force <= -force_threshold)] = SLIP_DOWN
    return out


def align_latest(
    t_frames: FloatArray, t_samples: FloatArray, stale_after: float, first_ready: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Sample-and-hold alignment.

    Args:
        t_frames: ``(n,)`` times of the output frames (tactile).
        t_samples: ``(w,)`` non-decreasing times of the held stream (wrench).
        stale_after: a held sample older than this is unavailable.
        first_ready: samples with an index below this are unavailable (taring).

    Returns:
        ``index`` ``(n,)`` of the latest sample at or before each frame (-1: none) and
        ``available`` ``(n,)``.
    """
    t_samples = np.asarray(t_samples, dtype=np.float64)
    if t_samples.size > 1 and np.any(np.diff(t_samples) < 0):
        k = int(np.flatnonzero(np.diff(t_samples) < 0)[0]) + 1
        raise SignalError(
            f"wrench t: time goes backwards at sample {k} ({t_samples[k - 1]} -> "
            f"{t_samples[k]}); samples must be in time order"
        )
    index = np.searchsorted(t_samples, t_frames, side="right") - 1
    if t_samples.size == 0:
        return index, np.zeros(index.shape, dtype=bool)
    have = index >= 0
    age = np.where(have, t_frames - t_samples[np.maximum(index, 0)], np.inf)
    available = have & (index >= first_ready) & (age <= stale_after)
    return index, available


def combined_trace(
    tactile: TactileStream, wrench: WrenchStream, params: CombinedParameters | None = None
) -> SlipTrace:
    """The combined detector over a recording's tactile and wrench streams."""
    params = params or CombinedParameters()
    tac = tactile_trace(tactile, params.tactile)
    force = tared_force_signal(check_force(wrench.force), params.force)
    index, available = align_latest(
        tac.t, wrench.t, params.force.stale_after, params.force.tare_samples
    )
    force_at = np.where(available, force[np.maximum(index, 0)] if force.size else 0.0, 0.0)
    states = combined_states(
        tac.value, force_at, available, params.tactile.threshold, params.force.threshold
    )
    stats = dict(tac.stats)
    stats["wrench_samples"] = float(len(wrench))
    stats["force_unavailable_frames"] = float((~available).sum())
    return SlipTrace(
        detector=NAME,
        t=tac.t,
        value=tac.value,
        states=states,
        events=events_from_states(tac.t, states, tac.value, params.hold_off),
        available=available,
        signals={"force": force_at, "tactile": tac.value},
        stats=stats,
    )


class CombinedSlipDetector:
    """Streaming §2.1 with sample-and-hold of the wrench; equals :func:`combined_trace`."""

    name = NAME
    output_type = "directional_slip_event"
    inputs = frozenset({"wrench", "pressure_matrix"})

    def __init__(self, params: CombinedParameters | None = None) -> None:
        self.params = params or CombinedParameters()
        self.force = ForceSlipDetector(self.params.force)
        self.tactile = TactileSlipDetector(self.params.tactile)
        self._gate = EventGate(self.params.hold_off)
        self.reset()

    def reset(self) -> None:
        self.force.reset()
        self.tactile.reset()
        self._gate.reset()
        self._force_value = 0.0
        self._force_t = -math.inf
        self._force_ready = False

    def available(self, now: float) -> bool:
        return self.force.available(now) and self.tactile.available(now)

    def update_wrench(self, t: float, force: Sequence[float] | FloatArray) -> float:
        """Hold this wrench sample's slip_force for the following tactile frames."""
        value = self.force.update(t, force)
        self._force_value = value
        self._force_t = t
        self._force_ready = self.force.ready
        return value

    def update_tactile(
        self, t: float, seq: int, pads: Sequence[FloatArray]
    ) -> tuple[int, float, float, bool]:
        """One tactile frame -> (state code, slip_tactile, held slip_force, force available)."""
        tac = self.tactile.update(t, seq, pads)
        ok = self._force_ready and t - self._force_t <= self.params.force.stale_after
        force = self._force_value if ok else 0.0
        state = NONE
        if ok and tac >= self.params.tactile.threshold:
            if force >= self.params.force.threshold:
                state = SLIP_UP
            elif force <= -self.params.force.threshold:
                state = SLIP_DOWN
        return state, tac, force, ok

    def feed(self, sample: Sample) -> SlipOutput | None:
        """Wrench samples are held (None); each tactile frame gives a SlipOutput."""
        if isinstance(sample, WrenchSample):
            self.update_wrench(sample.t, sample.force)
            return None
        if not isinstance(sample, TactileFrame):
            return None
        state, tac, _force, ok = self.update_tactile(sample.t, sample.seq, sample.pads)
        event = self._gate.update(sample.t, state, tac)
        return SlipOutput(sample.t, tac, STATE_NAMES[state], event, ok)
