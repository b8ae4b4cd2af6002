"""Motion monitor (§3.2): ground the motion context from joint velocities.

Each joint-velocity sample ``x`` goes to the nearest prototype of the conceptual space by
domain-weighted Euclidean distance ``d(x, p) = sqrt(sum_i w_i (x_i - p_i)^2)``, where ``w_i``
is the weight of dimension ``i``'s domain (1 = the paper's plain Euclidean distance). The
sample's concept (motion context) is the winning prototype's concept.

**Confidence** is the margin to the runner-up *concept* (another prototype of the same concept
is no rival): with ``d1`` the distance to the nearest prototype and ``d2`` the distance to the
nearest prototype of any other concept, ``confidence = 1 - d1 / d2`` in ``[0, 1]``: 0 on the
border between two concepts, 1 exactly on a prototype. With ``d1 = d2 = 0`` it is 0; with a
single concept it is 1.

**Flicker suppression.** A new context is reported only after it has been the nearest concept
for ``min_dwell`` seconds without interruption (from the first sample of that run to the
current one). The very first sample's context is reported at once: at start-up there is no
earlier context to protect. ``min_dwell = 0`` reports every sample's nearest concept.

**Features.** A dimension is a causal feature of one joint's velocity
(:class:`~slipkb.ontology.model.Feature`): ``velocity`` (the sample's own, the paper's space),
``window_max`` / ``window_min`` (the highest / lowest velocity of the joint over the samples
with ``t_now - window < t <= t_now``). The window features keep a motion visible while it
pauses or ends slowly (fingers stop once the pads touch, the base stops between its legs;
docs/detectors.md, "Motion monitor features") and keep its sign (closing vs opening). Both
paths compute them from the same samples with max / min, which are exact, so batch and
streaming give the same features bit for bit (the streaming path keeps the last ``window``
seconds of samples; a sample older than the one before restarts its history).

**Joint names.** A :class:`~slipkb.detectors.algorithms.streams.JointStream`'s columns are
matched to the joints of the space's dimensions by name; joints missing from the stream are a
SignalError naming them, extra joints are ignored.

The batch path computes ``|x|^2_w - 2 x.(w p) + |p|^2_w`` with one matrix product per chunk;
the streaming path computes ``sum w (x - p)^2`` directly; they agree to rounding.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from slipkb.detectors.algorithms.params import MotionSpace
from slipkb.detectors.algorithms.streams import FloatArray, JointStream
from slipkb.ontology.errors import SignalError
from slipkb.ontology.model import VELOCITY, WINDOW_MAX

IndexArray = NDArray[np.intp]
_CHUNK = 8192  # rows per block: keeps the (chunk, k) temporaries in cache


@dataclass(frozen=True)
class Nearest:
    """Per sample (each ``(n,)``): nearest prototype, its concept index, the confidence."""

    prototype: IndexArray
    concept: IndexArray
    confidence: FloatArray
    distance: FloatArray  # d1


class MotionEstimate(NamedTuple):
    """The monitor's answer to one sample (a named tuple: cheap to make per sample).

    Attributes:
        t: sample time.
        concept: the reported motion context (after flicker suppression).
        raw: the nearest concept of this sample alone.
        prototype: the nearest prototype's name.
        confidence: this sample's margin (see module docstring).
        changed: True when ``concept`` differs from the one reported before.
    """

    t: float
    concept: str
    raw: str
    prototype: str
    confidence: float
    changed: bool


@dataclass(frozen=True)
class MotionTrace:
    """A batch run: per sample (``(n,)``) reported and raw concept indices into ``concepts``."""

    t: FloatArray
    concepts: tuple[str, ...]
    reported: IndexArray
    raw: IndexArray
    prototype: IndexArray
    confidence: FloatArray

    def names(self) -> list[str]:
        """The reported concept of every sample."""
        return [self.concepts[i] for i in self.reported.tolist()]

    def changes(self) -> list[tuple[float, str]]:
        """``(t, concept)`` at the first sample and wherever the reported concept changes."""
        if self.reported.size == 0:
            return []
        at = np.flatnonzero(np.diff(self.reported, prepend=-1) != 0)
        return [(float(self.t[i]), self.concepts[int(self.reported[i])]) for i in at]


def dwell_filter(t: FloatArray, raw: IndexArray, min_dwell: float) -> IndexArray:
    """Reported concept per sample under the minimum-dwell rule (module docstring).

    Args:
        t: ``(n,)`` non-decreasing times.
        raw: ``(n,)`` nearest concept per sample.
        min_dwell: seconds a new concept must win without interruption.
    """
    n = raw.shape[0]
    if n == 0:
        return raw.copy()
    change = np.empty(n, dtype=bool)
    change[0] = True
    change[1:] = raw[1:] != raw[:-1]
    starts = np.flatnonzero(change)
    run = np.cumsum(change) - 1
    elapsed = t - t[starts[run]]
    confirmed = elapsed >= min_dwell
    confirmed[0] = True
    last = np.maximum.accumulate(np.where(confirmed, np.arange(n), -1))
    return np.asarray(raw[last])


def window_features(space: MotionSpace, t: FloatArray, velocity: FloatArray) -> FloatArray:
    """``(n, d)`` features of the space's dimensions from ``(n, J)`` velocities of its joints.

    Args:
        space: the space (its :attr:`~MotionSpace.features` say what each dimension is).
        t: ``(n,)`` non-decreasing sample times.
        velocity: ``(n, J)`` velocities in the order of :attr:`MotionSpace.joints`.
    """
    joints = {name: j for j, name in enumerate(space.joints)}
    n = velocity.shape[0]
    out = np.empty((n, len(space.features)))
    reduced: dict[tuple[str, float], FloatArray] = {}
    for dim, feature in enumerate(space.features):
        col = joints[feature.joint]
        if feature.kind == VELOCITY:
            out[:, dim] = velocity[:, col]
            continue
        key = (feature.kind, feature.window)
        if key not in reduced:
            reduced[key] = _window_reduce(t, velocity, feature.window, feature.kind == WINDOW_MAX)
        out[:, dim] = reduced[key][:, col]
    return out


def _window_reduce(t: FloatArray, x: FloatArray, window: float, highest: bool) -> FloatArray:
    """Max (or min) of ``x`` over the samples ``j <= i`` with ``t[j] > t[i] - window``."""
    first = np.searchsorted(t, t - window, side="right")
    out = x.copy()
    index = np.arange(t.shape[0])
    reduce = np.maximum if highest else np.minimum
    span = int((index - first).max()) if t.shape[0] else 0
    for back in range(1, span + 1):  # the window's samples at this distance back, all rows at once
        rows = np.flatnonzero(index - back >= first)
        out[rows] = reduce(out[rows], x[rows - back])
    return out


class _WindowState:
    """The streaming side of :func:`window_features`: the last ``window`` seconds of samples."""

    def __init__(self, space: MotionSpace) -> None:
        self.space = space
        self.joints = {name: j for j, name in enumerate(space.joints)}
        self.windows = sorted({f.window for f in space.features if f.kind != VELOCITY})
        self.longest = self.windows[-1] if self.windows else 0.0
        self.times: deque[float] = deque()
        self.rows: deque[FloatArray] = deque()
        # Each dimension's joint column, once: the streaming path runs per sample (µs count).
        self.columns = np.array([self.joints[f.joint] for f in space.features], dtype=np.intp)
        self.identity = not self.windows and bool(
            np.array_equal(self.columns, np.arange(len(space.joints)))
        )

    def reset(self) -> None:
        self.times.clear()
        self.rows.clear()

    def features(self, t: float, x: FloatArray) -> FloatArray:
        if not self.windows:  # velocities only: the paper's space
            return x if self.identity else x[self.columns]
        if self.times and t < self.times[-1]:
            self.reset()  # time went back (a new recording): its history is not this one's
        self.times.append(t)
        self.rows.append(x)
        while self.times[0] <= t - self.longest:
            self.times.popleft()
            self.rows.popleft()
        stacked = np.array(self.rows)
        times = np.array(self.times)
        reduced: dict[tuple[str, float], FloatArray] = {}
        out = np.empty(len(self.space.features))
        for dim, feature in enumerate(self.space.features):
            col = self.joints[feature.joint]
            if feature.kind == VELOCITY:
                out[dim] = x[col]
                continue
            key = (feature.kind, feature.window)
            if key not in reduced:
                part = stacked[int(np.searchsorted(times, t - feature.window, side="right")):]
                reduced[key] = part.max(axis=0) if feature.kind == WINDOW_MAX else part.min(axis=0)
            out[dim] = reduced[key][col]
        return out


class MotionMonitor:
    """Nearest-prototype classification of joint velocities, batch and streaming.

    Args:
        space: the conceptual space as arrays
            (:func:`~slipkb.detectors.algorithms.params.motion_space`).
        min_dwell: seconds a new context must win before it is reported.
    """

    def __init__(self, space: MotionSpace, min_dwell: float = 0.2) -> None:
        if not (math.isfinite(min_dwell) and min_dwell >= 0):
            raise SignalError(f"motion monitor: min_dwell must be >= 0 s, got {min_dwell!r}")
        self.space = space
        self.min_dwell = float(min_dwell)
        self.concepts = space.concepts
        concept_of = np.array([self.concepts.index(c) for c in space.prototype_concepts])
        # Prototypes grouped by concept, so a per-concept minimum is one reduceat.
        self._order = np.argsort(concept_of, kind="stable")
        self._concept_of = concept_of[self._order]
        self._starts = np.flatnonzero(np.diff(self._concept_of, prepend=-1) != 0)
        protos = space.prototypes[self._order]
        w = space.weights
        self._w = w
        self._protos = np.ascontiguousarray(protos)
        self._cross_t = np.ascontiguousarray(-2.0 * protos * w)  # (k, d)
        bounds = [*self._starts.tolist(), len(self._order)]
        self._groups = list(itertools.pairwise(bounds))
        # per concept: its first prototype row and the other rows (for the streaming scan)
        self._scan = [(c, lo, tuple(range(lo + 1, hi))) for c, (lo, hi) in enumerate(self._groups)]
        self._sorted_names = [space.prototype_names[i] for i in self._order.tolist()]
        self._sample_shape = (len(space.joints),)
        self._window = _WindowState(space)
        self._pnorm = (protos * protos) @ w  # (k,)
        self._index_cache: dict[tuple[str, ...], IndexArray] = {}
        self.reset()

    @property
    def dimensions(self) -> tuple[str, ...]:
        return self.space.dimensions

    # --- name mapping -------------------------------------------------------------------------

    def columns(self, names: Sequence[str]) -> IndexArray:
        """Column of each of the space's joints (:attr:`MotionSpace.joints`) in a sample whose
        joints are ``names``."""
        key = tuple(names)
        cached = self._index_cache.get(key)
        if cached is not None:
            return cached
        where = {name: i for i, name in enumerate(key)}
        missing = [d for d in self.space.joints if d not in where]
        if missing:
            raise SignalError(
                f"joint states lack the motion monitor's dimensions {missing}; present: {list(key)}"
            )
        cols = np.array([where[d] for d in self.space.joints], dtype=np.intp)
        self._index_cache[key] = cols
        return cols

    # --- batch --------------------------------------------------------------------------------

    def nearest(self, velocity: FloatArray) -> Nearest:
        """Nearest prototype and confidence of every sample of ``velocity`` ``(n, d)``: the
        features of the space's dimensions (:func:`window_features`; for a space of velocities
        only, the velocities in dimension order)."""
        x = np.asarray(velocity, dtype=np.float64)
        d = len(self.space.dimensions)
        if x.ndim != 2 or x.shape[1] != d:
            raise SignalError(
                f"joint velocities: shape {x.shape}, expected (n_samples, {d}) in the order "
                f"{list(self.space.dimensions)}"
            )
        n = x.shape[0]
        proto = np.empty(n, dtype=np.intp)
        concept = np.empty(n, dtype=np.intp)
        conf = np.empty(n)
        dist = np.empty(n)
        for lo in range(0, n, _CHUNK):
            hi = min(lo + _CHUNK, n)
            self._nearest_block(x[lo:hi], proto[lo:hi], concept[lo:hi], conf[lo:hi], dist[lo:hi])
        if n and not np.all(np.isfinite(dist)):
            k = int(np.flatnonzero(~np.isfinite(dist))[0])
            bad = [self.space.dimensions[j] for j in np.flatnonzero(~np.isfinite(x[k]))]
            raise SignalError(f"joint velocities: sample {k} has non-finite values for {bad}")
        return Nearest(self._order[proto], concept, conf, dist)

    def _nearest_block(
        self,
        x: FloatArray,
        proto: IndexArray,
        concept: IndexArray,
        conf: FloatArray,
        dist: FloatArray,
    ) -> None:
        # (k, b): one contiguous row of squared distances (minus |x|^2_w) per prototype, so
        # the per-concept minimum and the top two below run over contiguous 1-D arrays.
        d2 = self._cross_t @ x.T
        d2 += self._pnorm[:, None]
        m1 = np.empty(x.shape[0])
        m2 = np.full(x.shape[0], np.inf)
        for c, (lo, hi) in enumerate(self._groups):
            row = d2[lo]
            if hi - lo > 1:  # several prototypes of one concept: the nearest of them
                row = row.copy()
                best_here = np.full(x.shape[0], lo, dtype=np.intp)
                for r in range(lo + 1, hi):
                    closer = d2[r] < row
                    np.copyto(best_here, r, where=closer)
                    np.minimum(row, d2[r], out=row)
            else:
                best_here = None
            if c == 0:
                m1[:] = row
                concept[:] = 0
                proto[:] = lo if best_here is None else best_here
                continue
            closer = row < m1  # strict: ties go to the earlier concept, like argmin
            np.minimum(m2, np.maximum(m1, row), out=m2)
            np.minimum(m1, row, out=m1)
            np.copyto(concept, c, where=closer)
            np.copyto(proto, lo if best_here is None else best_here, where=closer)
        xnorm = (x * x) @ self._w
        m1 += xnorm
        np.maximum(m1, 0.0, out=m1)
        np.sqrt(m1, out=dist)
        m2 += xnorm
        np.maximum(m2, 0.0, out=m2)
        np.sqrt(m2, out=m2)  # inf stays inf (a single concept)
        with np.errstate(invalid="ignore", divide="ignore"):
            np.divide(dist, m2, out=conf)
        np.subtract(1.0, conf, out=conf)
        conf[~(m2 > 0)] = 0.0

    def classify(self, joints: JointStream) -> MotionTrace:
        """The whole joint stream: nearest concept per sample and the dwell-filtered context."""
        cols = self.columns(joints.names)
        velocity = np.asarray(joints.velocity, dtype=np.float64)
        if velocity.ndim != 2 or velocity.shape != (len(joints), len(joints.names)):
            raise SignalError(
                f"joint velocities: shape {velocity.shape}, expected "
                f"({len(joints)}, {len(joints.names)}) for joints {list(joints.names)}"
            )
        t = np.asarray(joints.t, dtype=np.float64)
        if t.size > 1 and np.any(np.diff(t) < 0):
            k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
            raise SignalError(f"joint states: time goes backwards at sample {k}")
        near = self.nearest(window_features(self.space, t, velocity[:, cols]))
        return MotionTrace(
            t=t,
            concepts=self.concepts,
            reported=dwell_filter(t, near.concept, self.min_dwell),
            raw=near.concept,
            prototype=near.prototype,
            confidence=near.confidence,
        )

    # --- streaming ----------------------------------------------------------------------------

    def reset(self) -> None:
        self._reported = -1
        self._run = -1
        self._run_start = 0.0
        self._samples = 0
        if hasattr(self, "_window"):
            self._window.reset()

    @property
    def context(self) -> str | None:
        """The reported motion context (None before the first sample)."""
        return self.concepts[self._reported] if self._reported >= 0 else None

    def update(
        self, t: float, velocity: Sequence[float] | FloatArray, names: Sequence[str] | None = None
    ) -> MotionEstimate:
        """One joint-velocity sample; ``names`` (the message's joint names) selects columns.

        Without ``names`` the sample must be in the order of the space's joints
        (:attr:`MotionSpace.joints`; the dimension order for a space of velocities only).
        Window features are computed from this sample and the ones before it (module
        docstring), exactly as :meth:`classify` computes them.
        """
        x = np.asarray(velocity, dtype=np.float64)
        if names is not None:
            if x.shape != (len(names),):
                raise SignalError(
                    f"joint state sample {self._samples}: {x.shape[0] if x.ndim else 0} "
                    f"velocities for {len(names)} joint names"
                )
            x = x[self.columns(names)]
        elif x.shape != self._sample_shape:
            raise SignalError(
                f"joint state sample {self._samples}: shape {x.shape}, expected "
                f"({len(self.space.joints)},) in the order {list(self.space.joints)}"
            )
        # A window keeps a non-finite sample for its length: refuse it before it goes in (a
        # space of velocities only finds it in the distances below, for free).
        if self._window.windows and not np.all(np.isfinite(x)):
            order = list(self.space.joints)
            bad = [order[j] for j in np.flatnonzero(~np.isfinite(x))]
            raise SignalError(
                f"joint state sample {self._samples}: non-finite velocities for {bad}"
            )
        x = self._window.features(float(t), x)
        diff = self._protos - x
        diff *= diff
        dists = (diff @ self._w).tolist()  # k squared distances, grouped by concept
        if not math.isfinite(dists[0]):
            bad = [self.space.dimensions[j] for j in np.flatnonzero(~np.isfinite(x))]
            raise SignalError(
                f"joint state sample {self._samples}: non-finite velocities for {bad}"
            )
        # Nearest and runner-up concept in plain Python: k and the number of concepts are
        # small, and this beats several numpy calls on 8 numbers.
        concept = proto = -1
        d1 = second = math.inf
        for c, lo, rest in self._scan:
            here, at = dists[lo], lo
            for r in rest:
                if dists[r] < here:
                    here, at = dists[r], r
            if here < d1:  # strict: ties go to the earlier concept, like the batch path
                second, d1, concept, proto = d1, here, c, at
            elif here < second:
                second = here
        r1 = math.sqrt(d1) if d1 > 0 else 0.0
        if second == math.inf:
            conf = 1.0
        else:
            r2 = math.sqrt(second) if second > 0 else 0.0
            conf = 1.0 - r1 / r2 if r2 > 0 else 0.0
        self._samples += 1
        if concept != self._run:
            self._run = concept
            self._run_start = t
        changed = False
        if self._reported < 0 or t - self._run_start >= self.min_dwell:
            changed = concept != self._reported
            self._reported = concept
        names_ = self.concepts
        return MotionEstimate(
            t,
            names_[self._reported],
            names_[concept],
            self._sorted_names[proto],
            conf,
            changed,
        )
