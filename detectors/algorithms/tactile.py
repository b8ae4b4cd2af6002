r"""Tactile slip detector (§2.1, eq. 3-7), a literal reference path and a fast batch path.

For each pad, ``C[k] = P[k] * P[k-1]`` (full 2-D convolution, ``r x s = (2m-1) x (2n-1)`` for an
``m x n`` pad), ``p``/``q`` the column/row means of ``C[k]`` (eq. 4-5), ``a = [-(n-1), ...,
-(n-s)]`` (``a_j = j - n`` for ``j = 1..s``) and ``b`` likewise over rows, ``flow_x = a.p / sum p``
and ``flow_y = q.b / sum q`` (eq. 3), ``flow_tactile = ||flow[k] - flow[k-1]||^2`` (eq. 6) and
``slip_tactile = sum_pads mean(P_pad[k]) * flow_tactile_pad[k]`` (eq. 7).

**Why the fast path equals eq. 3-5.** Write ``A = P[k]``, ``B = P[k-1]`` (0-based indices),
``alpha_v = sum_u A[u, v]`` and ``beta_v`` the column sums, ``S_A = sum alpha``, ``S_B = sum
beta``. Summing the full 2-D convolution over its rows gives the 1-D convolution of the
row-summed inputs: ``sum_i C[i, j] = sum_{v + v' = j} alpha_v beta_v'``. So ``sum_j p_j =
S_A S_B / r`` and, with ``a`` at 0-based column ``j`` equal to ``j + 1 - n``::

    a.p = (1/r) sum_{v, v'} (v + v' + 1 - n) alpha_v beta_v'
        = (1/r) (S_B sum_v v alpha_v + S_A sum_v' v' beta_v' + (1 - n) S_A S_B)

(the first moment of a convolution is the sum of the first moments). Dividing::

    flow_x[k] = xbar(P[k]) + xbar(P[k-1]) + 1 - n,    xbar(P) = sum_v v alpha_v / S

the sum of the two frames' column centroids, and ``flow_y[k] = ybar(P[k]) + ybar(P[k-1]) + 1 -
m`` over rows. The fast path computes, per frame, ``S``, ``sum v alpha_v`` and ``sum u rowsum_u``
with one matrix product and never forms ``C``. A consequence worth knowing: ``flow[k] -
flow[k-1] = centroid(P[k]) - centroid(P[k-2])``, so ``flow_tactile`` is the squared distance
the pressure centroid moved over two frames (a blob moving one cell per frame gives 4).

**Steps the paper leaves open, and the rules used here** (also in docs/detectors.md):

* *Normalisation*: raw readings are clipped at 0 (a reading below the zero offset carries no
  pressure; it also keeps ``mean(P) >= 0`` so the signal stays unsigned) and divided by
  ``full_scale`` (4095 for the SDH-2's 12-bit DSA cells). The flows are scale-invariant, so
  only ``mean(P)`` and thus ``slip_tactile`` scale with ``1 / full_scale``.
* *Empty pads*: if ``P[k]`` or ``P[k-1]`` is all zero, ``sum p = 0`` and ``flow[k]`` is
  undefined. Such a flow is marked invalid, and ``flow_tactile`` is 0 at any frame where
  ``flow[k]`` or ``flow[k-1]`` is invalid (no evidence of movement). An empty pad has
  ``mean(P) = 0`` and contributes nothing to eq. 7 anyway.
* *First frames*: ``flow[k]`` needs ``P[k-1]`` and ``flow_tactile[k]`` needs ``flow[k-1]``, so
  after the start (or a reset) the first two frames give ``slip_tactile = 0``.
* *Dropped frames and stopped sensors (across gaps)*: a header ``seq`` step > 1 (dropped
  frames) or a time step > ``stale_after`` (a pause) is a *gap*. It does not restart the
  history: the first frame after it is compared with the last one before it, as if the gap
  were one frame step. ``flow[k]`` is eq. 3 on the two frames either side of the gap and
  ``flow_tactile[k] = ||c[k] - c[k-2]||^2`` the squared distance the pressure centroid moved
  over the gap, so a slip while the sensor was not seen raises an event on the first frame
  after it. The outputs whose eq. 6 reaches over a gap (the first and second frame after it)
  are marked ``across_gap`` with the gap's length (``gap_frames`` dropped, ``gap_seconds``
  between the frames either side; summed when two gaps fall in one comparison).
  *Why no noise is amplified*: eq. 3-6 hold no time step. ``flow`` is a position (the sum of
  two centroids) and ``flow_tactile`` a squared displacement per frame *step*, not a rate, so
  nothing is divided by ``dt``: a burst's jittery or tiny ``dt`` cannot blow it up, and the
  centroid's frame-to-frame noise (variance ``s^2`` per axis) gives the same expected
  ``4 s^2`` over a gap of any length. Dividing by the true ``dt`` would be the opposite error:
  a slide over G dropped frames, scaled to a per-frame rate, would shrink by ``(G + 1)^2``
  (2601 for 50 frames) and be missed. What a gap does add is motion that accumulates while
  unseen (a slow drift of ``v`` cells per frame gives ``((G + 2) v)^2`` over ``G`` dropped
  frames instead of ``(2 v)^2``); ``max_gap_seconds`` bounds it: a time step longer than that
  is a stopped sensor, *stale*: the history restarts there (a first frame, as before) and it
  is counted in ``stale_resets``. On the real SDH-2 no-slip recording every burst of 1-50
  frames at every position leaves the largest value at 1.46e-4 (9.83e-5 without drops), 6.9x
  below the threshold. The run's ``stats`` count
  ``gaps`` and ``dropped_frames`` (seq steps > 1), ``across_gaps`` (gaps compared across),
  ``pauses`` (of those, time steps with no dropped frame) and ``stale_resets``. A ``seq``
  that does not increase (publishers that leave it 0, ROS 2 headers) is counted
  (``seq_not_increasing``) and the gap is seen in time only. Time going backwards is a
  SignalError.
* *Pads of different sizes* (14x6 proximal, 13x6 distal) each use their own ``m``, ``n``,
  ``a`` and ``b``; a pad whose size differs from the layout is a SignalError.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from slipkb.detectors.algorithms.events import (
    STATE_NAMES,
    EventGate,
    GapMarks,
    events_from_states,
    state_of,
    unsigned_states,
)
from slipkb.detectors.algorithms.frames import Sample, SlipOutput, SlipTrace, TactileFrame
from slipkb.detectors.algorithms.params import PadLayout, TactileParameters
from slipkb.detectors.algorithms.streams import FloatArray, IntArray, TactileStream
from slipkb.ontology.errors import SignalError

NAME = "tactile_slip_detector"


# --- the literal reference path (eq. 3-7, as written) ------------------------------------------


def normalise(raw: FloatArray, full_scale: float) -> FloatArray:
    """Clip raw readings at 0 and divide by ``full_scale`` (any shape)."""
    return np.asarray(np.maximum(np.asarray(raw, dtype=np.float64), 0.0) / full_scale)


def literal_flow(current: FloatArray, previous: FloatArray) -> tuple[float, float] | None:
    """Eq. 3-5 for one pad: ``(flow_x, flow_y)`` of ``C = conv2d(P[k], P[k-1], "full")``.

    Args:
        current: ``(m, n)`` normalised ``P[k]``.
        previous: ``(m, n)`` normalised ``P[k-1]``.

    Returns:
        The flow, or None when it is undefined (``sum p = 0``: an empty pad).
    """
    # Imported here: only this reference needs scipy, and importing it costs most of a second.
    from scipy.signal import convolve2d

    m, n = current.shape
    conv = convolve2d(current, previous, mode="full")
    r, s = conv.shape  # (2m - 1, 2n - 1)
    p = conv.mean(axis=0)  # eq. 4: column means, length s
    q = conv.mean(axis=1)  # eq. 5: row means, length r
    a = np.arange(1, s + 1, dtype=np.float64) - n  # [-(n-1), ..., -(n-s)]
    b = np.arange(1, r + 1, dtype=np.float64) - m  # [-(m-1), ..., -(m-r)]
    if p.sum() == 0.0 or q.sum() == 0.0:
        return None
    return float(a @ p / p.sum()), float(q @ b / q.sum())


def literal_slip_tactile(
    pads: Sequence[FloatArray], full_scale: float, reset: np.ndarray | None = None
) -> FloatArray:
    """Eq. 3-7 frame by frame with ``scipy.signal.convolve2d``: the reference for tests.

    Args:
        pads: per pad a raw ``(n_frames, m_i, n_i)`` array.
        full_scale: divisor of the raw readings.
        reset: ``(n_frames,)`` True where the flow history restarts (gaps); None: only at 0.

    Returns:
        ``(n_frames,)`` slip_tactile.
    """
    n_frames = pads[0].shape[0]
    out = np.zeros(n_frames, dtype=np.float64)
    for raw in pads:
        frames = normalise(raw, full_scale)
        prev_flow: tuple[float, float] | None = None
        for k in range(n_frames):
            restart = k == 0 or (reset is not None and bool(reset[k]))
            flow = None if restart else literal_flow(frames[k], frames[k - 1])
            if flow is not None and prev_flow is not None:
                flow_tactile = (flow[0] - prev_flow[0]) ** 2 + (flow[1] - prev_flow[1]) ** 2
                out[k] += float(frames[k].mean()) * flow_tactile  # eq. 7
            prev_flow = flow
    return out


# --- the fast batch path ------------------------------------------------------------------------


@dataclass(frozen=True)
class PadFlow:
    """Per-frame flow of one pad, each ``(n_frames,)``; invalid flows are 0."""

    flow_x: FloatArray
    flow_y: FloatArray
    valid: np.ndarray  # flow[k] defined (P[k], P[k-1] non-empty, no reset at k)
    flow_tactile: FloatArray  # eq. 6; 0 where flow[k] or flow[k-1] is invalid
    mean_pressure: FloatArray  # E[P[k]] of normalised readings


def check_pad(raw: np.ndarray, pad: PadLayout, index: int, n_frames: int | None) -> FloatArray:
    """A pad's frames as float64 ``(n_frames, rows, cols)``, or a SignalError saying why."""
    arr = np.asarray(raw, dtype=np.float64)
    expected = (n_frames if n_frames is not None else "n_frames", pad.rows, pad.cols)
    if (
        arr.ndim != 3
        or arr.shape[1:] != pad.shape
        or (n_frames is not None and arr.shape[0] != n_frames)
    ):
        raise SignalError(
            f"tactile pad {index} ({pad.name}): array shape {arr.shape}, expected {expected}"
        )
    return arr


def _raise_not_finite(arr: FloatArray, pad: PadLayout, index: int) -> None:
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        k, row, col = (int(x) for x in bad[0])
        raise SignalError(
            f"tactile pad {index} ({pad.name}): frame {k} has a non-finite reading "
            f"{arr[k, row, col]} at row {row}, col {col}; readings must be finite numbers"
        )


def pad_flow(
    raw: FloatArray,
    full_scale: float,
    reset: np.ndarray | None = None,
    *,
    pad: PadLayout | None = None,
    index: int = 0,
) -> PadFlow:
    """Eq. 3-6 for one pad over all frames, without forming the convolution (see above).

    Args:
        raw: ``(n_frames, m, n)`` raw readings.
        full_scale: divisor of the raw readings (only the mean pressure depends on it).
        reset: ``(n_frames,)`` True where the flow history restarts; None: only at frame 0.
        pad: the expected layout (for messages); default: the array's own shape.
        index: the pad's index (for messages).
    """
    arr = np.asarray(raw, dtype=np.float64)
    if arr.ndim != 3:
        raise SignalError(
            f"tactile pad {index}: array shape {arr.shape}, expected (n_frames, rows, cols)"
        )
    layout = pad or PadLayout(f"pad{index}", arr.shape[1], arr.shape[2])
    arr = check_pad(arr, layout, index, None)
    n_frames, m, n = arr.shape
    if n_frames:
        lowest = float(arr.min())
        if not math.isfinite(lowest):  # NaN or -inf (which clipping would hide)
            _raise_not_finite(arr, layout, index)
        if lowest < 0.0:
            arr = np.maximum(arr, 0.0)
    # One pass over the readings: per row, its sum and its column moment.
    weights = np.stack([np.ones(n), np.arange(n, dtype=np.float64)], axis=1)  # (n, 2)
    with np.errstate(invalid="ignore"):  # +inf * 0 -> NaN: reported just below
        per_row = (arr.reshape(n_frames * m, n) @ weights).reshape(n_frames, m, 2)
        row_sums = per_row[:, :, 0]
        total = row_sums.sum(axis=1)
        moment_x = per_row[:, :, 1].sum(axis=1)
        moment_y = row_sums @ np.arange(m, dtype=np.float64)
    if not (np.all(np.isfinite(total)) and np.all(np.isfinite(moment_y))):
        _raise_not_finite(arr, layout, index)
    filled = total > 0.0
    safe = np.where(filled, total, 1.0)
    cx = np.where(filled, moment_x / safe, 0.0)
    cy = np.where(filled, moment_y / safe, 0.0)

    flow_x = np.zeros(n_frames)
    flow_y = np.zeros(n_frames)
    valid = np.zeros(n_frames, dtype=bool)
    if n_frames > 1:
        valid[1:] = filled[1:] & filled[:-1]
        if reset is not None:
            valid &= ~np.asarray(reset, dtype=bool)
        flow_x[1:] = np.where(valid[1:], cx[1:] + cx[:-1] + (1 - n), 0.0)
        flow_y[1:] = np.where(valid[1:], cy[1:] + cy[:-1] + (1 - m), 0.0)
    flow_tactile = np.zeros(n_frames)
    if n_frames > 2:
        both = valid[2:] & valid[1:-1]
        dx = flow_x[2:] - flow_x[1:-1]
        dy = flow_y[2:] - flow_y[1:-1]
        flow_tactile[2:] = np.where(both, dx * dx + dy * dy, 0.0)
    mean_pressure = total / (m * n * full_scale)
    return PadFlow(flow_x, flow_y, valid, flow_tactile, mean_pressure)


def slip_tactile(
    pads: Sequence[FloatArray],
    full_scale: float,
    reset: np.ndarray | None = None,
    layout: Sequence[PadLayout] | None = None,
) -> FloatArray:
    """Eq. 7 over a batch: ``sum_pads mean(P[k]) * flow_tactile[k]``, shape ``(n_frames,)``.

    Args:
        pads: per pad a raw ``(n_frames, m_i, n_i)`` array (pads may differ in size).
        full_scale: divisor of the raw readings.
        reset: ``(n_frames,)`` True where the flow history restarts.
        layout: the expected pad layout; None: the arrays' own shapes.
    """
    if not pads:
        raise SignalError("tactile: no pads given; expected one (n_frames, rows, cols) per pad")
    n_frames = np.asarray(pads[0]).shape[0] if np.ndim(pads[0]) == 3 else None
    if layout is not None and len(layout) != len(pads):
        raise SignalError(
            f"tactile: {len(pads)} pads given, expected {len(layout)} "
            f"({', '.join(p.name for p in layout)})"
        )
    out: FloatArray | None = None
    for i, raw in enumerate(pads):
        pad = layout[i] if layout is not None else None
        if pad is not None:
            raw = check_pad(raw, pad, i, n_frames)
        elif np.ndim(raw) == 3 and np.shape(raw)[0] != n_frames:
            raise SignalError(
                f"tactile pad {i}: {np.shape(raw)[0]} frames, expected {n_frames} like pad 0"
            )
        flow = pad_flow(raw, full_scale, reset, pad=pad, index=i)
        term = flow.mean_pressure * flow.flow_tactile
        out = term if out is None else out + term
    assert out is not None  # pads is non-empty
    return out


@dataclass(frozen=True)
class FrameGaps:
    """What lies between frame ``k - 1`` and frame ``k``, per frame (each ``(n_frames,)``).

    Attributes:
        reset: the time step exceeds ``max_gap_seconds``: the sensor stopped, the stream is
            stale there and the flow history restarts at ``k`` (no comparison).
        across: a gap compared across: a ``seq`` step > 1 (dropped frames) or a time step >
            ``stale_after`` (a pause), within ``max_gap_seconds``.
        frames: frames dropped before ``k`` where ``across`` (``seq`` step - 1), else 0.
        seconds: the time step ``t[k] - t[k-1]`` where ``across``, else 0.
        stats: ``gaps`` and ``dropped_frames`` (``seq`` steps > 1, stale or not),
            ``across_gaps`` (gaps compared across), ``pauses`` (of those, time steps without
            dropped frames), ``stale_resets`` (steps over ``max_gap_seconds``),
            ``seq_not_increasing``.
    """

    reset: np.ndarray
    across: np.ndarray
    frames: IntArray
    seconds: FloatArray
    stats: dict[str, float]

    def marks(self) -> GapMarks:
        """Per frame, the gaps its ``flow_tactile`` spans.

        ``flow_tactile[k] = ||c[k] - c[k-2]||^2`` compares frames ``k-2 .. k``, so the gap
        before ``k`` and the gap before ``k - 1`` are both inside it (a slip in a gap shows at
        the first and the second frame after it, as a one-frame jump does without a gap). A
        frame that restarts the history compares nothing and is not marked.
        """
        across = self.across.copy()
        seconds = self.seconds.copy()
        frames = self.frames.copy()
        if across.size > 1:
            across[1:] |= self.across[:-1]
            seconds[1:] = self.seconds[1:] + self.seconds[:-1]
            frames[1:] = self.frames[1:] + self.frames[:-1]
        across &= ~self.reset
        return GapMarks(across, np.where(across, seconds, 0.0), np.where(across, frames, 0))


def _gap_stats() -> dict[str, float]:
    return {
        "gaps": 0.0,
        "dropped_frames": 0.0,
        "across_gaps": 0.0,
        "pauses": 0.0,
        "stale_resets": 0.0,
        "seq_not_increasing": 0.0,
    }


def segment_gaps(
    t: FloatArray, seq: IntArray, stale_after: float, max_gap_seconds: float
) -> FrameGaps:
    """The gaps of a tactile stream by the rules of "Across gaps" (module docstring).

    Args:
        t: ``(n_frames,)`` frame times (s), non-decreasing.
        seq: ``(n_frames,)`` header ``seq`` numbers.
        stale_after: a time step longer than this is a pause (compared across).
        max_gap_seconds: a time step longer than this is a stopped sensor (stale, reset).
    """
    t = np.asarray(t, dtype=np.float64)
    seq = np.asarray(seq, dtype=np.int64)
    if t.ndim != 1 or seq.shape != t.shape:
        raise SignalError(f"tactile t {t.shape} and seq {seq.shape}: expected equal (n_frames,)")
    n = t.size
    reset = np.zeros(n, dtype=bool)
    across = np.zeros(n, dtype=bool)
    frames = np.zeros(n, dtype=np.int64)
    seconds = np.zeros(n, dtype=np.float64)
    if n < 2:
        return FrameGaps(reset, across, frames, seconds, _gap_stats())
    dt = np.diff(t)
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise SignalError(f"tactile t: frame {k} has a non-finite time {t[k]}")
    back = np.flatnonzero(dt < 0)
    if back.size:
        k = int(back[0]) + 1
        raise SignalError(
            f"tactile t: time goes backwards at frame {k} ({t[k - 1]} -> {t[k]}); "
            "frames must be in time order"
        )
    dseq = np.diff(seq)
    dropped = dseq > 1
    stale = dt > max_gap_seconds
    gap = (dropped | (dt > stale_after)) & ~stale
    reset[1:] = stale
    across[1:] = gap
    frames[1:] = np.where(gap & dropped, dseq - 1, 0)
    seconds[1:] = np.where(gap, dt, 0.0)
    stats = {
        "gaps": float(dropped.sum()),
        "dropped_frames": float((dseq[dropped] - 1).sum()),
        "across_gaps": float(gap.sum()),
        "pauses": float((gap & ~dropped).sum()),
        "stale_resets": float(stale.sum()),
        "seq_not_increasing": float((dseq < 1).sum()),
    }
    return FrameGaps(reset, across, frames, seconds, stats)


def check_layout(stream: TactileStream, params: TactileParameters) -> None:
    """The stream's pads match the parameters' layout (count and shapes)."""
    if len(stream.pads) != len(params.pads):
        raise SignalError(
            f"tactile stream has {len(stream.pads)} pads ({', '.join(stream.pad_names)}), "
            f"the tactile sensor has {len(params.pads)} ({', '.join(params.pad_names)})"
        )
    for i, (arr, pad) in enumerate(zip(stream.pads, params.pads, strict=True)):
        check_pad(arr, pad, i, len(stream))


def tactile_trace(stream: TactileStream, params: TactileParameters | None = None) -> SlipTrace:
    """The tactile detector over a whole stream: slip_tactile, states, events and stats."""
    params = params or TactileParameters()
    check_layout(stream, params)
    gaps = segment_gaps(stream.t, stream.seq, params.stale_after, params.max_gap_seconds)
    value = slip_tactile(stream.pads, params.full_scale, gaps.reset, params.pads)
    t = np.asarray(stream.t, dtype=np.float64)
    states = unsigned_states(value, params.threshold)
    marks = gaps.marks()
    stats = dict(gaps.stats)
    stats["frames"] = float(len(t))
    stats["empty_pad_frames"] = float(
        sum(int((~(np.asarray(p) > 0).any(axis=(1, 2))).sum()) for p in stream.pads)
    )
    return SlipTrace(
        detector=NAME,
        t=t,
        value=value,
        states=states,
        events=events_from_states(t, states, value, params.hold_off, marks),
        available=np.ones(len(t), dtype=bool),
        stats=stats,
        gaps=marks,
    )


# --- streaming ----------------------------------------------------------------------------------


class TactileSlipDetector:
    """Streaming eq. 3-7: ``update`` frame by frame equals :func:`slip_tactile` in batch.

    The pads are copied into one zero-padded ``(n_pads, max_rows, max_cols)`` buffer, so one
    matrix product gives every pad's sums and moments (the zero padding adds nothing to them).
    """

    name = NAME
    output_type = "unsigned_slip_signal"
    inputs = frozenset({"pressure_matrix"})

    def __init__(self, params: TactileParameters | None = None) -> None:
        self.params = params or TactileParameters()
        pads = self.params.pads
        self._shapes = tuple(p.shape for p in pads)
        rows = max(p.rows for p in pads)
        cols = max(p.cols for p in pads)
        self._buf = np.zeros((len(pads), rows, cols))
        self._flat = self._buf.reshape(len(pads) * rows, cols)
        self._weights = np.stack([np.ones(cols), np.arange(cols, dtype=np.float64)], axis=1)
        self._row_pos = np.arange(rows, dtype=np.float64)
        self._offset_x = np.array([1.0 - p.cols for p in pads])
        self._offset_y = np.array([1.0 - p.rows for p in pads])
        self._scale = np.array([1.0 / (p.rows * p.cols * self.params.full_scale) for p in pads])
        self._gate = EventGate(self.params.hold_off)
        self.reset()

    def reset(self) -> None:
        """Activation: forget the flow history and the counters."""
        n = len(self._shapes)
        self._prev_filled = np.zeros(n, dtype=bool)
        self._prev_cx = np.zeros(n)
        self._prev_cy = np.zeros(n)
        self._prev_fx = np.zeros(n)
        self._prev_fy = np.zeros(n)
        self._prev_valid = np.zeros(n, dtype=bool)
        self._has_prev = False
        self._last_seq: int | None = None
        self._last_t = -math.inf
        self._frames = 0
        # The newest frame's own gap (before it) and the gaps its comparison spans (see
        # FrameGaps.marks): None, or (seconds, frames dropped).
        self._own_gap: tuple[float, int] | None = None
        self.gap: tuple[float, int] | None = None
        self.stats: dict[str, float] = {"frames": 0.0, **_gap_stats()}
        self._gate.reset()

    def available(self, now: float) -> bool:
        """False before the first frame or when the newest frame is older than stale_after."""
        return now - self._last_t <= self.params.stale_after

    def _load(self, pads: Sequence[FloatArray]) -> None:
        shapes = self._shapes
        if len(pads) != len(shapes):
            raise SignalError(
                f"tactile frame {self._frames}: {len(pads)} pads, expected {len(shapes)} "
                f"({', '.join(self.params.pad_names)})"
            )
        buf = self._buf
        for i, pad in enumerate(pads):
            shape = getattr(pad, "shape", None) or np.shape(pad)
            if shape != shapes[i]:
                raise SignalError(
                    f"tactile pad {i} ({self.params.pads[i].name}): frame {self._frames} has "
                    f"shape {tuple(shape)}, expected {shapes[i]}"
                )
            rows, cols = shape
            buf[i, :rows, :cols] = pad

    def _raise_not_finite(self) -> None:
        for i, (rows, cols) in enumerate(self._shapes):
            block = self._buf[i, :rows, :cols]
            bad = np.argwhere(~np.isfinite(block))
            if bad.size:
                row, col = (int(x) for x in bad[0])
                raise SignalError(
                    f"tactile pad {i} ({self.params.pads[i].name}): frame {self._frames} has a "
                    f"non-finite reading {block[row, col]} at row {row}, col {col}; readings "
                    "must be finite numbers"
                )

    def update(self, t: float, seq: int, pads: Sequence[FloatArray]) -> float:
        """One tactile message: raw pads (stream order) -> slip_tactile."""
        self._load(pads)
        if t < self._last_t:
            raise SignalError(
                f"tactile frame {self._frames}: time goes backwards ({self._last_t} -> {t}); "
                "frames must be in time order"
            )
        stats = self.stats
        restart = not self._has_prev
        own_gap: tuple[float, int] | None = None
        if self._last_seq is not None:
            step = seq - self._last_seq
            dt = t - self._last_t
            if step > 1:
                stats["gaps"] += 1
                stats["dropped_frames"] += step - 1
            elif step < 1:
                stats["seq_not_increasing"] += 1
            if dt > self.params.max_gap_seconds:
                stats["stale_resets"] += 1
                restart = True
            elif step > 1 or dt > self.params.stale_after:
                stats["across_gaps"] += 1
                if step <= 1:
                    stats["pauses"] += 1
                own_gap = (dt, step - 1 if step > 1 else 0)
        prev_gap = self._own_gap
        if restart or (own_gap is None and prev_gap is None):
            self.gap = None
        elif own_gap is None or prev_gap is None:
            self.gap = own_gap or prev_gap
        else:
            self.gap = (own_gap[0] + prev_gap[0], own_gap[1] + prev_gap[1])
        self._own_gap = own_gap
        buf = self._buf
        lowest = float(buf.min())
        if not (math.isfinite(lowest) and math.isfinite(float(buf.sum()))):
            self._raise_not_finite()  # NaN, -inf (clipping would hide it) or +inf
        if lowest < 0.0:
            np.maximum(buf, 0.0, out=buf)
        per_row = (self._flat @ self._weights).reshape(buf.shape[0], buf.shape[1], 2)
        row_sums = per_row[:, :, 0]
        total = row_sums.sum(axis=1)
        moment_y = row_sums @ self._row_pos
        moment_x = per_row[:, :, 1].sum(axis=1)
        filled = total > 0.0
        safe = np.where(filled, total, 1.0)
        cx = moment_x / safe
        cy = moment_y / safe
        valid = np.zeros_like(filled) if restart else filled & self._prev_filled
        fx = cx + self._prev_cx + self._offset_x
        fy = cy + self._prev_cy + self._offset_y
        dx = fx - self._prev_fx
        dy = fy - self._prev_fy
        both = valid & self._prev_valid
        value = float((total * self._scale * (dx * dx + dy * dy)) @ both)
        self._prev_filled = filled
        self._prev_cx = cx
        self._prev_cy = cy
        self._prev_fx = fx
        self._prev_fy = fy
        self._prev_valid = valid
        self._has_prev = True
        self._last_seq = seq
        self._last_t = t
        self._frames += 1
        stats["frames"] += 1
        return value

    def feed(self, sample: Sample) -> SlipOutput | None:
        """The registry protocol: tactile frames in, a SlipOutput out; wrench ignored."""
        if not isinstance(sample, TactileFrame):
            return None
        value = self.update(sample.t, sample.seq, sample.pads)
        state = state_of(value, self.params.threshold, signed=False)
        gap = self.gap
        if gap is None:
            event = self._gate.update(sample.t, state, value)
            return SlipOutput(sample.t, value, STATE_NAMES[state], event, True)
        event = self._gate.update(sample.t, state, value, gap[0], gap[1])
        return SlipOutput(sample.t, value, STATE_NAMES[state], event, True, True, gap[0], gap[1])
