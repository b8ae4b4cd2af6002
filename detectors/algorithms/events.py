"""From continuous slip signals to discrete slip events.

Rules (the same in batch and stream):

* **State per sample.** An unsigned signal (tactile) is in state ``slip`` when
  ``value >= threshold``. A signed signal (force) is ``slip_up`` when ``value >= threshold``
  and ``slip_down`` when ``value <= -threshold``: positive means a force along the detector's
  ``direction`` vector, which points "up" in the grasp frame (§2.1: slip up iff
  slip_force >= threshold_force). Otherwise the state is ``none``. The combined detector
  computes its state from both signals (:mod:`.combined`).
* **Rising edge.** An event is emitted at a sample whose state is not ``none`` and differs
  from the previous sample's state (``none -> slip_up``, but also ``slip_up -> slip_down``).
* **Hold-off (refractory time).** A rising edge less than ``hold_off`` seconds after the last
  *emitted* event is swallowed, so one slip that dips below the threshold for a moment is one
  event. The event's ``value`` is the signal at the edge sample.
* **Across a gap.** An event whose sample compared frames on either side of dropped frames or
  a pause (:mod:`.tactile`, "Across gaps") says so: ``across_gap`` with the gap's length in
  frames dropped and seconds. Other events have ``across_gap = False`` and zero lengths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from slipkb.detectors.algorithms.streams import FloatArray
from slipkb.ontology.model import SlipKind

#: Integer codes of per-sample states in state arrays (index = code).
STATE_NAMES: tuple[str, ...] = ("none", "slip", "slip_up", "slip_down")
NONE, SLIP, SLIP_UP, SLIP_DOWN = 0, 1, 2, 3

StateArray = NDArray[np.int8]


@dataclass(frozen=True, slots=True)
class SlipEvent:
    """One slip: time (s from the start of the recording), kind, the signal value then.

    Attributes:
        across_gap: the sample compared frames on either side of a gap (dropped frames or a
            pause), so the slip may have happened while the sensor was not seen.
        gap_seconds: the gap's length: the time between the frames either side of it.
        gap_frames: frames dropped in the gap (header ``seq`` step - 1; 0 for a pause).
    """

    t: float
    kind: SlipKind
    value: float
    across_gap: bool = False
    gap_seconds: float = 0.0
    gap_frames: int = 0

    def to_json(self) -> dict[str, object]:
        """``t``, ``kind``, ``value``; and ``across_gap: true``, ``gap_seconds``, ``gap_frames``
        for an event seen across a gap (left out otherwise, so outputs of streams without gaps
        stay as they were)."""
        out: dict[str, object] = {"t": self.t, "kind": self.kind, "value": self.value}
        if self.across_gap:
            out.update(across_gap=True, gap_seconds=self.gap_seconds, gap_frames=self.gap_frames)
        return out


@dataclass(frozen=True)
class GapMarks:
    """Per sample, the gap its comparison spans (each ``(n,)``; see :class:`SlipEvent`)."""

    across: NDArray[np.bool_]
    seconds: FloatArray
    frames: NDArray[np.int64]

    @staticmethod
    def none(n: int) -> GapMarks:
        """No sample across a gap."""
        return GapMarks(np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n, dtype=np.int64))


def unsigned_states(value: FloatArray, threshold: float) -> StateArray:
    """``slip`` where ``value >= threshold``, ``none`` elsewhere; shape ``(n,)``."""
    return np.where(value >= threshold, SLIP, NONE).astype(np.int8)


def signed_states(value: FloatArray, threshold: float) -> StateArray:
    """``slip_up`` where ``value >= threshold``, ``slip_down`` where ``value <= -threshold``."""
    out = np.zeros(value.shape, dtype=np.int8)
    out[value >= threshold] = SLIP_UP
    out[value <= -threshold] = SLIP_DOWN
    return out


def state_of(value: float, threshold: float, signed: bool) -> int:
    """The per-sample state of one value (the streaming twin of the two functions above)."""
    if value >= threshold:
        return SLIP_UP if signed else SLIP
    if signed and value <= -threshold:
        return SLIP_DOWN
    return NONE


def events_from_states(
    t: FloatArray,
    states: StateArray,
    value: FloatArray,
    hold_off: float,
    gaps: GapMarks | None = None,
) -> list[SlipEvent]:
    """Rising edges of ``states`` with the hold-off applied.

    Args:
        t: ``(n,)`` sample times in seconds.
        states: ``(n,)`` state codes (:data:`STATE_NAMES`).
        value: ``(n,)`` the signal reported as each event's value.
        hold_off: seconds after an emitted event during which new edges are swallowed.
        gaps: per sample, the gap its comparison spans (None: no gaps).
    """
    if states.size == 0:
        return []
    prev = np.empty_like(states)
    prev[0] = NONE
    prev[1:] = states[:-1]
    edges = np.flatnonzero((states != NONE) & (states != prev))
    events: list[SlipEvent] = []
    last = -np.inf
    for k in edges.tolist():  # few edges: a Python loop over them is cheap
        tk = float(t[k])
        if tk - last < hold_off:
            continue
        kind = STATE_NAMES[states[k]]
        if gaps is not None and gaps.across[k]:
            events.append(
                SlipEvent(
                    tk, kind, float(value[k]), True, float(gaps.seconds[k]), int(gaps.frames[k])
                )
            )
        else:
            events.append(SlipEvent(tk, kind, float(value[k])))
        last = tk
    return events


class EventGate:
    """Streaming rising-edge detector with hold-off; equals :func:`events_from_states`."""

    __slots__ = ("_last", "_prev", "hold_off")

    def __init__(self, hold_off: float) -> None:
        self.hold_off = hold_off
        self._prev = NONE
        self._last = -np.inf

    def reset(self) -> None:
        self._prev = NONE
        self._last = -np.inf

    def update(
        self,
        t: float,
        state: int,
        value: float,
        gap_seconds: float | None = None,
        gap_frames: int = 0,
    ) -> SlipEvent | None:
        """Feed one sample's state; returns the event it starts, if any.

        ``gap_seconds`` is not None when the sample's comparison spans a gap of that length
        (and ``gap_frames`` dropped frames): the event is then marked ``across_gap``.
        """
        prev, self._prev = self._prev, state
        if state in (NONE, prev) or t - self._last < self.hold_off:
            return None
        self._last = t
        kind = STATE_NAMES[state]
        if gap_seconds is not None:
            return SlipEvent(t, kind, value, True, gap_seconds, gap_frames)  # type: ignore[arg-type]
        return SlipEvent(t, kind, value)  # type: ignore[arg-type]
