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
    """One slip: time (s from the start of the recording), kind, the signal value then."""

    t: float
    kind: SlipKind
    value: float

    def to_json(self) -> dict[str, object]:
        return {"t": self.t, "kind": self.kind, "value": self.value}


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
    t: FloatArray, states: StateArray, value: FloatArray, hold_off: float
) -> list[SlipEvent]:
    """Rising edges of ``states`` with the hold-off applied.

    Args:
        t: ``(n,)`` sample times in seconds.
        states: ``(n,)`` state codes (:data:`STATE_NAMES`).
        value: ``(n,)`` the signal reported as each event's value.
        hold_off: seconds after an emitted event during which new edges are swallowed.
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
        events.append(SlipEvent(tk, STATE_NAMES[states[k]], float(value[k])))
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

    def update(self, t: float, state: int, value: float) -> SlipEvent | None:
        """Feed one sample's state; returns the event it starts, if any."""
        prev, self._prev = self._prev, state
        if state in (NONE, prev) or t - self._last < self.hold_off:
            return None
        self._last = t
        return SlipEvent(t, STATE_NAMES[state], value)  # type: ignore[arg-type]
