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

**Across gaps.** The tactile part follows :mod:`.tactile`'s rule: after dropped tactile frames
or a pause within ``max_gap_seconds`` the first frame after the gap is compared with the last
one before it, and an event there is marked ``across_gap`` with the gap's length. Its
``slip_tactile`` then measures the motion over the whole gap, so the force it is paired with
must cover the gap too: at a frame marked ``across_gap`` (frame ``k``, comparing frames
``k-2 .. k``) the force is the wrench sample of largest ``|slip_force|`` among the tared samples
in ``(t[k-2], t[k]]`` (the first of equal ones), and it is available when there is one or the
held sample is. Without this a pull that ended inside the gap would meet a force back at rest
and the slip would be missed. Elsewhere the force is sample-and-hold as above. The force
detector itself needs no gap rule: eq. 1-2 compare no samples (the tare is fixed at
activation), so a wrench gap only makes it unavailable while the newest sample is older than
``stale_after``.
"""

from __future__ import annotations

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
from slipkb.detectors.algorithms.frames import Sample, SlipDetector, SlipOutput, SlipTrace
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


def span_force(
    force_at: FloatArray,
    available: np.ndarray,
    t_frames: FloatArray,
    across: np.ndarray,
    t_samples: FloatArray,
    force: FloatArray,
    index: np.ndarray,
    params: CombinedParameters,
) -> None:
    """At frames compared across a gap, the force of largest magnitude over the comparison's span
    (module docstring, "Across gaps"); updates ``force_at`` and ``available`` in place."""
    first_ready = params.force.tare_samples
    for k in np.flatnonzero(across).tolist():
        lo = 0 if k < 2 else int(np.searchsorted(t_samples, t_frames[k - 2], side="right"))
        lo = max(lo, first_ready)
        hi = int(index[k]) + 1
        if hi <= lo:
            continue  # no tared sample inside the span: the held sample's rule stands
        span = force[lo:hi]
        force_at[k] = span[int(np.argmax(np.abs(span)))]
        available[k] = True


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
    if tac.gaps is not None and tac.gaps.across.any():
        span_force(force_at, available, tac.t, tac.gaps.across, wrench.t, force, index, params)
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
        events=events_from_states(tac.t, states, tac.value, params.hold_off, tac.gaps),
        available=available,
        signals={"force": force_at, "tactile": tac.value},
        stats=stats,
        gaps=tac.gaps,
    )


class SlipFusion:
    """Streaming §2.1 over any two nodes: a signed signal (held) and an unsigned one (clocks).

    ``force`` and ``tactile`` are the upstream nodes of the graph (in the paper's combined
    detector a :class:`ForceSlipDetector` and a :class:`TactileSlipDetector`); each is fed every
    sample and answers the samples of the streams it reads. Only their values, availability and
    gap marks are read, never their own states: the thresholds are the fusion's.
    """

    name = NAME
    output_type = "directional_slip_event"

    def __init__(
        self,
        force: SlipDetector,
        tactile: SlipDetector,
        *,
        force_threshold: float,
        tactile_threshold: float,
        hold_off: float,
    ) -> None:
        self.force = force
        self.tactile = tactile
        self.inputs = frozenset(force.inputs | tactile.inputs)
        self.force_threshold = force_threshold
        self.tactile_threshold = tactile_threshold
        self._gate = EventGate(hold_off)
        self.reset()

    def reset(self) -> None:
        self.force.reset()
        self.tactile.reset()
        self._gate.reset()
        self._force_value = 0.0
        # The first tared slip_force of largest magnitude since the previous tactile frame, and
        # between the two before: together, that of the span (t[k-2], t[k]] of a frame compared
        # across a gap. Two numbers, however long the tactile stream is silent.
        self._since: float | None = None
        self._since_before: float | None = None

    def available(self, now: float) -> bool:
        return self.force.available(now) and self.tactile.available(now)

    def _hold(self, out: SlipOutput) -> None:
        """Hold this signed sample's value for the following frames of the unsigned signal."""
        value = out.value
        self._force_value = value
        if out.available and (self._since is None or abs(value) > abs(self._since)):
            self._since = value

    def feed(self, sample: Sample) -> SlipOutput | None:
        """Signed samples are held (None); each unsigned one gives a SlipOutput."""
        held = self.force.feed(sample)
        if held is not None:
            self._hold(held)
        tac = self.tactile.feed(sample)
        if tac is None:
            return None
        t = sample.t
        ok = self.force.available(t)
        force = self._force_value if ok else 0.0
        before, since = self._since_before, self._since
        self._since_before, self._since = since, None
        span = [x for x in (before, since) if x is not None]
        if tac.across_gap and span:
            # the earlier of equal magnitudes, as np.argmax over the span in batch
            force = span[-1] if abs(span[-1]) > abs(span[0]) else span[0]
            ok = True
        state = NONE
        if ok and tac.value >= self.tactile_threshold:
            if force >= self.force_threshold:
                state = SLIP_UP
            elif force <= -self.force_threshold:
                state = SLIP_DOWN
        if not tac.across_gap:
            event = self._gate.update(t, state, tac.value)
            return SlipOutput(t, tac.value, STATE_NAMES[state], event, ok)
        event = self._gate.update(t, state, tac.value, tac.gap_seconds, tac.gap_frames)
        return SlipOutput(
            t, tac.value, STATE_NAMES[state], event, ok, True, tac.gap_seconds, tac.gap_frames
        )


class CombinedSlipDetector(SlipFusion):
    """The paper's combined detector called directly: the fusion of a force and a tactile
    detector built from :class:`CombinedParameters`; equals :func:`combined_trace`."""

    inputs = frozenset({"wrench", "pressure_matrix"})

    def __init__(self, params: CombinedParameters | None = None) -> None:
        self.params = params or CombinedParameters()
        super().__init__(
            ForceSlipDetector(self.params.force),
            TactileSlipDetector(self.params.tactile),
            force_threshold=self.params.force.threshold,
            tactile_threshold=self.params.tactile.threshold,
            hold_off=self.params.hold_off,
        )
