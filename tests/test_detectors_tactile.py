"""Tactile slip detector (eq. 3-7): hand-worked values, fast == literal, stream == batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from slipkb.detectors.algorithms.params import PadLayout, TactileParameters
from slipkb.detectors.algorithms.streams import TactileStream
from slipkb.detectors.algorithms.tactile import (
    TactileSlipDetector,
    literal_flow,
    literal_slip_tactile,
    pad_flow,
    segment_gaps,
    slip_tactile,
    tactile_trace,
)

FULL = 4095.0
SDH2 = [(14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6)]


def moving_cell(shape: tuple[int, int], cells: list[tuple[int, int]], value: float) -> np.ndarray:
    """Frames with one pressed cell at ``cells[k]`` in frame ``k``."""
    frames = np.zeros((len(cells), *shape))
    for k, (row, col) in enumerate(cells):
        frames[k, row, col] = value
    return frames


def test_single_cell_moving_along_x_matches_the_hand_derivation() -> None:
    # A 14x6 pad (m = 14 rows, n = 6 columns): one cell of raw value 2000 at row 5, in column
    # 1, 2, 3, 4 in frames 0..3 (one cell per frame along x).
    # Eq. 3-5 by hand: the full convolution of two single cells is one non-zero entry
    # C[5+5, c_k + c_(k-1)] = v^2 (0-based). So p has one non-zero entry, at 1-based column
    # j = c_k + c_(k-1) + 1, where a_j = j - n = c_k + c_(k-1) - 5; flow_x = a_j p_j / p_j.
    #   frame 1: c = 2, 1 -> flow_x = 3 - 5 = -2
    #   frame 2: c = 3, 2 -> flow_x = 5 - 5 =  0
    #   frame 3: c = 4, 3 -> flow_x = 7 - 5 = +2
    # q has one non-zero entry at 1-based row 5 + 5 + 1 = 11, b_11 = 11 - m = -3: flow_y = -3.
    # Eq. 6: flow_tactile[2] = (0 - (-2))^2 + 0^2 = 4, flow_tactile[3] = (2 - 0)^2 = 4.
    # Eq. 7: mean(P[k]) = (2000 / 4095) / 84 cells, slip = mean(P) * 4.
    raw = moving_cell((14, 6), [(5, 1), (5, 2), (5, 3), (5, 4)], 2000.0)
    norm = raw / FULL
    assert literal_flow(norm[1], norm[0]) == pytest.approx((-2.0, -3.0))
    assert literal_flow(norm[2], norm[1]) == pytest.approx((0.0, -3.0))
    assert literal_flow(norm[3], norm[2]) == pytest.approx((2.0, -3.0))

    flow = pad_flow(raw, FULL)
    np.testing.assert_allclose(flow.flow_x, [0.0, -2.0, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(flow.flow_y, [0.0, -3.0, -3.0, -3.0], atol=1e-12)
    np.testing.assert_array_equal(flow.valid, [False, True, True, True])
    np.testing.assert_allclose(flow.flow_tactile, [0.0, 0.0, 4.0, 4.0], atol=1e-12)

    expected = 2000.0 / FULL / 84.0 * 4.0
    slip = slip_tactile([raw], FULL)
    np.testing.assert_allclose(slip, [0.0, 0.0, expected, expected], rtol=1e-12)
    np.testing.assert_allclose(literal_slip_tactile([raw], FULL), slip, rtol=1e-12)


def test_two_by_two_blob_moving_along_y_on_a_distal_pad() -> None:
    # A 13x6 pad (m = 13): a 2x2 blob of ones (raw 1000), top-left cell at (r_k, 2) with
    # r_k = 3, 4, 5. The convolution of two 2x2 blocks is the 3x3 block [1 2 1; 2 4 2; 1 2 1]
    # (times v^2) with top-left at (r_k + r_(k-1), 4); it is symmetric, so the mean position
    # is its centre: 0-based row r_k + r_(k-1) + 1, column 5.
    # flow_y = (centre row + 1) - m = r_k + r_(k-1) + 2 - 13: frame 1 -> 7 + 2 - 13 = -4,
    # frame 2 -> 9 + 2 - 13 = -2. flow_x = (5 + 1) - 6 = 0 in both.
    # flow_tactile[2] = (-2 - (-4))^2 = 4; mean(P) = 4 * 1000 / 4095 / 78 cells.
    raw = np.zeros((3, 13, 6))
    for k, r in enumerate([3, 4, 5]):
        raw[k, r : r + 2, 2:4] = 1000.0
    flow = pad_flow(raw, FULL)
    np.testing.assert_allclose(flow.flow_y[1:], [-4.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(flow.flow_x[1:], [0.0, 0.0], atol=1e-12)
    assert flow.flow_tactile[2] == pytest.approx(4.0)
    assert slip_tactile([raw], FULL)[2] == pytest.approx(4 * 1000 / FULL / 78 * 4.0)


def test_a_still_blob_gives_zero_flow_tactile() -> None:
    raw = np.zeros((6, 14, 6))
    raw[:, 4:7, 1:4] = [[100, 300, 100], [300, 900, 300], [100, 300, 100]]
    flow = pad_flow(raw, FULL)
    assert np.all(flow.valid[1:])
    np.testing.assert_allclose(flow.flow_tactile, 0.0, atol=1e-20)
    np.testing.assert_allclose(slip_tactile([raw], FULL), 0.0, atol=1e-20)


def test_pads_of_two_sizes_in_one_hand_add_up() -> None:
    proximal = moving_cell((14, 6), [(5, 1), (5, 2), (5, 3)], 2000.0)  # along x
    distal = moving_cell((13, 6), [(2, 3), (3, 3), (4, 3)], 1000.0)  # along y
    # Each moves one cell per frame: flow_tactile = 4 at frame 2 on each pad.
    expected = 2000.0 / FULL / 84 * 4 + 1000.0 / FULL / 78 * 4
    slip = slip_tactile([proximal, distal], FULL)
    assert slip[2] == pytest.approx(expected)
    np.testing.assert_allclose(literal_slip_tactile([proximal, distal], FULL), slip, rtol=1e-12)


def test_an_empty_pad_gives_no_flow_and_no_contribution() -> None:
    raw = moving_cell((14, 6), [(5, 1), (5, 2), (5, 3), (5, 4), (5, 5)], 2000.0)
    raw[2] = 0.0  # the contact vanishes for one frame
    flow = pad_flow(raw, FULL)
    # flow[2] (P[2] empty) and flow[3] (P[2] empty) are undefined: flow_tactile 0 at 2, 3, 4.
    np.testing.assert_array_equal(flow.valid, [False, True, False, False, True])
    np.testing.assert_allclose(flow.flow_tactile, 0.0)
    np.testing.assert_allclose(literal_slip_tactile([raw], FULL), 0.0)


def test_normalisation_scales_the_signal_and_clips_negative_readings() -> None:
    rng = np.random.default_rng(3)
    raw = rng.integers(0, 4096, size=(20, 14, 6)).astype(float)
    base = slip_tactile([raw], FULL)
    np.testing.assert_allclose(slip_tactile([raw], FULL / 2), 2 * base, rtol=1e-12)
    noisy = raw.copy()
    noisy[raw < 200] = -50.0  # below the zero offset: read as no pressure
    clipped = np.where(raw < 200, 0.0, raw)
    np.testing.assert_allclose(slip_tactile([noisy], FULL), slip_tactile([clipped], FULL))
    assert np.all(slip_tactile([noisy], FULL) >= 0.0)


def random_pads(rng: np.random.Generator, n: int, sparse: float = 0.6) -> list[np.ndarray]:
    pads = []
    for shape in SDH2:
        raw = rng.integers(0, 4096, size=(n, *shape)).astype(float)
        raw[rng.random(raw.shape) < sparse] = 0.0
        raw[rng.random(n) < 0.1] = 0.0  # whole empty frames
        pads.append(raw)
    pads[1][:] = 0.0  # a pad that never touches, like the real bag's pads 1 and 2
    return pads


def test_fast_path_equals_literal_formula_on_random_frames() -> None:
    rng = np.random.default_rng(7)
    pads = random_pads(rng, 60)
    reset = np.zeros(60, dtype=bool)
    reset[[17, 18, 40]] = True
    fast = slip_tactile(pads, FULL, reset)
    literal = literal_slip_tactile(pads, FULL, reset)
    assert np.count_nonzero(literal) > 20  # the comparison is not between zeros
    np.testing.assert_allclose(fast, literal, rtol=1e-9, atol=1e-18)


def read_real_tactile(path: Path) -> TactileStream:
    try:
        from slipkb.detectors.io.recordings import read_recording
    except ImportError:  # the recordings module is not there yet: read the bag directly
        from rosbags.highlevel import AnyReader

        t, seq, frames = [], [], []
        with AnyReader([path]) as reader:
            for conn, _, raw in reader.messages(connections=reader.connections):
                msg = reader.deserialize(raw, conn.msgtype)
                t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                seq.append(msg.header.seq)
                frames.append(
                    [
                        np.asarray(m.tactile_array, dtype=float).reshape(m.cells_y, m.cells_x)
                        for m in msg.tactile_matrix
                    ]
                )
        ts = np.asarray(t)
        return TactileStream(
            t=ts - ts[0],
            seq=np.asarray(seq, dtype=np.int64),
            pads=tuple(np.stack([f[i] for f in frames]) for i in range(6)),
            pad_names=tuple(f"pad{i}" for i in range(6)),
        )
    recording = read_recording(path, require=("tactile",))
    assert recording.tactile is not None
    return recording.tactile


@pytest.mark.real_data
def test_fast_path_equals_literal_formula_on_the_real_sdh2_bag(sdh2_bag: Path) -> None:
    stream = read_real_tactile(sdh2_bag)
    assert [p.shape[1:] for p in stream.pads] == SDH2
    gaps = segment_gaps(stream.t, stream.seq, 0.25, 2.0)
    assert gaps.stats["gaps"] == 0
    fast = slip_tactile(stream.pads, FULL, gaps.reset)
    literal = literal_slip_tactile(stream.pads, FULL, gaps.reset)
    assert np.count_nonzero(literal) > 100
    np.testing.assert_allclose(fast, literal, rtol=1e-9, atol=1e-18)


@pytest.mark.real_data
def test_the_default_threshold_raises_no_alarm_on_the_no_slip_recording(sdh2_bag: Path) -> None:
    stream = read_real_tactile(sdh2_bag)
    params = TactileParameters()
    trace = tactile_trace(stream, params)
    assert trace.events == []
    # the stated margin (README_detectors.md): the threshold is > 10x the largest value
    assert params.threshold / trace.value.max() > 10.0
    assert trace.stats["empty_pad_frames"] == 2 * len(stream)  # pads 1 and 2 read zero


def feed_stream(det: TactileSlipDetector, t: np.ndarray, seq: np.ndarray, pads: list) -> np.ndarray:
    return np.array(
        [det.update(float(t[k]), int(seq[k]), [p[k] for p in pads]) for k in range(len(t))]
    )


def test_stream_equals_batch_with_gaps_and_a_stopped_sensor() -> None:
    rng = np.random.default_rng(11)
    n = 80
    pads = random_pads(rng, n, sparse=0.3)
    t = np.arange(n) / 30.0
    seq = np.arange(n, dtype=np.int64) + 100
    seq[30:] += 3  # three dropped frames before frame 30
    t[45:] += 1.0  # a pause of a second before frame 45: compared across
    t[60:] += 3.0  # the sensor stopped for 3 s (> max_gap_seconds 2 s) before frame 60
    stream = TactileStream(t, seq, tuple(pads), tuple(f"p{i}" for i in range(6)))
    params = TactileParameters()
    trace = tactile_trace(stream, params)
    det = TactileSlipDetector(params)
    streamed = feed_stream(det, t, seq, pads)
    np.testing.assert_allclose(streamed, trace.value, rtol=1e-9, atol=1e-18)
    assert trace.stats["gaps"] == det.stats["gaps"] == 1
    assert trace.stats["dropped_frames"] == det.stats["dropped_frames"] == 3
    assert trace.stats["across_gaps"] == det.stats["across_gaps"] == 2
    assert trace.stats["pauses"] == det.stats["pauses"] == 1
    assert trace.stats["stale_resets"] == det.stats["stale_resets"] == 1
    # flow across the two gaps, none across the stop: the frame after it and the next give 0
    assert trace.value[30] > 0 and trace.value[45] > 0
    assert trace.value[60] == trace.value[61] == 0.0
    gaps = segment_gaps(t, seq, params.stale_after, params.max_gap_seconds)
    np.testing.assert_array_equal(np.flatnonzero(gaps.reset), [60])
    np.testing.assert_array_equal(np.flatnonzero(gaps.across), [30, 45])
    np.testing.assert_allclose(
        literal_slip_tactile(pads, FULL, gaps.reset), trace.value, rtol=1e-9, atol=1e-18
    )


def test_reset_forgets_the_flow_history() -> None:
    raw = moving_cell((14, 6), [(5, 1), (5, 2), (5, 3), (5, 4)], 2000.0)
    det = TactileSlipDetector(TactileParameters(pads=(PadLayout("p", 14, 6),)))
    values = [det.update(k / 30, k, [raw[k]]) for k in range(3)]
    assert values[2] > 0
    det.reset()
    assert det.update(0.2, 3, [raw[3]]) == 0.0
    assert det.stats["frames"] == 1


def test_a_seq_that_does_not_increase_is_counted_not_reset() -> None:
    raw = moving_cell((14, 6), [(5, 1), (5, 2), (5, 3)], 2000.0)
    t = np.arange(3) / 30.0
    seq = np.zeros(3, dtype=np.int64)  # a publisher that leaves seq at 0
    gaps = segment_gaps(t, seq, 0.25, 2.0)
    assert not gaps.reset.any() and not gaps.across.any()
    assert gaps.stats["seq_not_increasing"] == 2
    stream = TactileStream(t, seq, (raw,), ("p",))
    trace = tactile_trace(stream, TactileParameters(pads=(PadLayout("p", 14, 6),)))
    assert trace.value[2] > 0
