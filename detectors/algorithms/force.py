"""Force slip detector (§2.1, eq. 1-2).

``f_grasp = R f_sensor`` (eq. 1), ``slip_force = f_grasp . d`` (eq. 2), with ``R`` the
``grasp_rotation`` parameter (it maps sensor-frame coordinates to the grasp frame, eq. 1
applied literally) and ``d`` the unit slip axis ``direction``. Since ``(R f) . d = f . (R^T d)``
both paths project on the precomputed sensor-frame axis ``R^T d`` (one dot product per sample).

**The object's weight.** A grasped object's weight (and the hand's) is a constant force on the
wrist that would read as a permanent slip. The detector therefore tares: the mean force of the
first ``tare_samples`` samples after activation (``reset()``, or the start of a batch) is
subtracted, in the sensor frame, before the rotation. While taring, the detector cannot tell
weight from slip and outputs exactly 0.0. ``tare_samples = 0`` disables taring (the paper's
literal eq. 1-2). A slip that is already under way at activation is tared away with the
weight; the selection service activates the detector before the motion that may make it slip.

Output: a signed continuous signal; positive is a force along ``direction`` (``slip_up``).
The wrench torque is ignored, as in the paper (its measurements were at noise level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from slipkb.detectors.algorithms.events import (
    STATE_NAMES,
    EventGate,
    events_from_states,
    signed_states,
    state_of,
)
from slipkb.detectors.algorithms.frames import Sample, SlipOutput, SlipTrace, WrenchSample
from slipkb.detectors.algorithms.params import IDENTITY, ForceParameters
from slipkb.detectors.algorithms.streams import FloatArray, WrenchStream
from slipkb.ontology.errors import SignalError

NAME = "force_slip_detector"


def check_force(force: np.ndarray, what: str = "wrench force") -> FloatArray:
    """``force`` as a float64 ``(n, 3)`` array of finite values, or a SignalError."""
    arr = np.asarray(force, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise SignalError(f"{what}: shape {arr.shape}, expected (n_samples, 3)")
    return arr


def _raise_not_finite(arr: FloatArray, what: str) -> None:
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        k, axis = (int(x) for x in bad[0])
        raise SignalError(
            f"{what}: sample {k} has a non-finite reading {arr[k].tolist()} "
            f"(axis {'xyz'[axis]}); readings must be finite numbers"
        )


def force_signal(
    force: FloatArray,
    rotation: FloatArray | Sequence[Sequence[float]] = IDENTITY,
    direction: FloatArray | Sequence[float] = (1.0, 0.0, 0.0),
    tare: FloatArray | Sequence[float] | None = None,
) -> FloatArray:
    """Eq. 1-2 over a batch.

    Args:
        force: ``(n, 3)`` force in the sensor frame (N).
        rotation: ``(3, 3)`` ``R``, sensor -> grasp frame.
        direction: ``(3,)`` slip axis in the grasp frame, used as given.
        tare: ``(3,)`` force subtracted in the sensor frame before the rotation, or None.

    Returns:
        ``(n,)`` signed slip_force.
    """
    arr = check_force(force)
    rot = np.asarray(rotation, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    if rot.shape != (3, 3) or d.shape != (3,):
        raise SignalError(f"rotation {rot.shape} / direction {d.shape}: expected (3, 3) / (3,)")
    axis = rot.T @ d
    with np.errstate(invalid="ignore"):  # inf * 0 -> NaN: located just below
        out = arr @ axis
    if tare is not None:
        out -= float(np.asarray(tare, dtype=np.float64) @ axis)
    if not np.all(np.isfinite(out)):
        _raise_not_finite(arr, "wrench force")
    return np.asarray(out)


def tared_force_signal(force: FloatArray, params: ForceParameters) -> FloatArray:
    """Eq. 1-2 with the weight tared as the module docstring says; ``(n, 3) -> (n,)``."""
    arr = check_force(force)
    n_tare = params.tare_samples
    out = np.zeros(arr.shape[0], dtype=np.float64)
    if n_tare == 0:
        return force_signal(arr, params.grasp_rotation, params.direction)
    if arr.shape[0] <= n_tare:
        if not np.all(np.isfinite(arr)):
            _raise_not_finite(arr, "wrench force")
        return out
    head = arr[:n_tare]
    if not np.all(np.isfinite(head)):
        _raise_not_finite(arr, "wrench force")
    tare = head.mean(axis=0)
    try:
        out[n_tare:] = force_signal(arr[n_tare:], params.grasp_rotation, params.direction, tare)
    except SignalError:
        _raise_not_finite(arr, "wrench force")  # re-locate with the full stream's indices
        raise
    return out


def force_trace(stream: WrenchStream, params: ForceParameters | None = None) -> SlipTrace:
    """The force detector over a whole wrench stream: signal, states and events."""
    params = params or ForceParameters()
    value = tared_force_signal(stream.force, params)
    t = np.asarray(stream.t, dtype=np.float64)
    states = signed_states(value, params.threshold)
    available = np.arange(len(t)) >= params.tare_samples
    return SlipTrace(
        detector=NAME,
        t=t,
        value=value,
        states=states,
        events=events_from_states(t, states, value, params.hold_off),
        available=available,
        stats={"samples": float(len(t)), "tare_samples": float(params.tare_samples)},
    )


class ForceSlipDetector:
    """Streaming eq. 1-2 with taring; ``update`` equals :func:`tared_force_signal`."""

    name = NAME
    output_type = "signed_slip_signal"
    inputs = frozenset({"wrench"})

    def __init__(self, params: ForceParameters | None = None) -> None:
        self.params = params or ForceParameters()
        ax, ay, az = (float(v) for v in self.params.axis)
        self._ax, self._ay, self._az = ax, ay, az
        self._gate = EventGate(self.params.hold_off)
        self.reset()

    def reset(self) -> None:
        """Activation: forget the tare and start taring again."""
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._offset = 0.0
        self._ready = False
        self._last_t = -math.inf
        self._gate.reset()

    @property
    def taring(self) -> bool:
        """True until the tare is known (the next sample will still be a taring one)."""
        return self._n < self.params.tare_samples

    @property
    def ready(self) -> bool:
        """True when the newest sample gave a real value (not a taring 0.0)."""
        return self._ready

    @property
    def samples(self) -> int:
        return self._n

    def available(self, now: float) -> bool:
        """False while taring, before any sample, or when the newest is older than stale_after."""
        return self._ready and now - self._last_t <= self.params.stale_after

    def update(self, t: float, force: Sequence[float] | FloatArray) -> float:
        """One wrench sample (force ``(3,)`` in N, sensor frame) -> slip_force."""
        if len(force) != 3:
            raise SignalError(
                f"wrench force at sample {self._n}: {len(force)} values, expected 3 (x, y, z)"
            )
        fx, fy, fz = float(force[0]), float(force[1]), float(force[2])
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
            raise SignalError(
                f"wrench force: sample {self._n} has a non-finite reading {[fx, fy, fz]}; "
                "readings must be finite numbers"
            )
        n = self._n
        self._n = n + 1
        self._last_t = t
        n_tare = self.params.tare_samples
        if n < n_tare:
            s = self._sum
            s[0] += fx
            s[1] += fy
            s[2] += fz
            if n + 1 == n_tare:
                self._offset = (s[0] * self._ax + s[1] * self._ay + s[2] * self._az) / n_tare
            return 0.0
        self._ready = True
        return fx * self._ax + fy * self._ay + fz * self._az - self._offset

    def feed(self, sample: Sample) -> SlipOutput | None:
        """The registry protocol: wrench samples in, a SlipOutput out; tactile frames ignored."""
        if not isinstance(sample, WrenchSample):
            return None
        value = self.update(sample.t, sample.force)
        state = state_of(value, self.params.threshold, signed=True)
        event = self._gate.update(sample.t, state, value)
        return SlipOutput(sample.t, value, STATE_NAMES[state], event, self._ready)
