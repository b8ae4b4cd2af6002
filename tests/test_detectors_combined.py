"""Combined slip detector (§2.1): slip_up / slip_down / none, alignment of 30 Hz and 50 Hz."""

from __future__ import annotations

import numpy as np
import pytest
from slipkb.detectors.algorithms.combined import (
    CombinedSlipDetector,
    align_latest,
    combined_states,
    combined_trace,
)
from slipkb.detectors.algorithms.events import NONE, SLIP_DOWN, SLIP_UP, STATE_NAMES
from slipkb.detectors.algorithms.frames import TactileFrame, WrenchSample
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
    TactileParameters,
)
from slipkb.detectors.algorithms.streams import TactileStream, WrenchStream

PARAMS = CombinedParameters(
    force=ForceParameters(tare_samples=5),
    tactile=TactileParameters(threshold=1e-3),
)
SHAPES = [(14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6)]


def tactile_stream(slide: tuple[float, float], duration: float = 3.0) -> TactileStream:
    """30 Hz; a pressed 2x2 patch on pad 0 that slides one row per frame during ``slide``."""
    t = np.arange(0.0, duration, 1 / 30)
    pads = [np.zeros((len(t), *s)) for s in SHAPES]
    row = 2
    for k, tk in enumerate(t):
        if slide[0] <= tk < slide[1]:
            row = 2 + (k % 10)
        pads[0][k, row : row + 2, 2:4] = 3000.0
        pads[5][k, 4:6, 1:3] = 1500.0  # a still contact on another pad
    return TactileStream(t, np.arange(len(t)), tuple(pads), tuple(f"p{i}" for i in range(6)))


def wrench_stream(push: tuple[float, float], fx: float, duration: float = 3.0) -> WrenchStream:
    """50 Hz; a constant weight, plus ``fx`` N along the slip axis during ``push``."""
    t = np.arange(0.0, duration, 1 / 50)
    force = np.tile([0.2, -0.1, -6.0], (len(t), 1))
    force[(t >= push[0]) & (t < push[1]), 0] += fx
    return WrenchStream(t, np.arange(len(t)), force, np.zeros_like(force))


def test_states_follow_section_2_1() -> None:
    tactile = np.array([0.0, 2e-3, 2e-3, 2e-3, 2e-3, 5e-4])
    force = np.array([3.0, 3.0, -3.0, 1.0, -1.5, 3.0])
    available = np.array([True, True, True, True, True, True])
    states = combined_states(tactile, force, available, 1e-3, 1.5)
    assert [STATE_NAMES[s] for s in states] == [
        "none",  # no tactile slip
        "slip_up",
        "slip_down",
        "none",  # force below threshold
        "slip_down",  # <= -threshold counts
        "none",
    ]
    available[1] = False
    assert combined_states(tactile, force, available, 1e-3, 1.5)[1] == NONE


def test_alignment_is_sample_and_hold_at_or_before() -> None:
    t_tac = np.array([0.00, 0.033, 0.066, 0.10, 0.50])
    t_w = np.array([0.00, 0.02, 0.04, 0.06, 0.08, 0.10])
    index, available = align_latest(t_tac, t_w, stale_after=0.25)
    np.testing.assert_array_equal(index, [0, 1, 3, 5, 5])  # equal times count as before
    np.testing.assert_array_equal(available, [True, True, True, True, False])  # 0.4 s old
    index, available = align_latest(np.array([-0.01, 0.05]), t_w, 0.25, first_ready=3)
    np.testing.assert_array_equal(index, [-1, 2])
    assert not available.any()  # none yet / still taring


@pytest.mark.parametrize(("fx", "kind"), [(3.0, "slip_up"), (-3.0, "slip_down")])
def test_a_slide_with_a_force_gives_one_directional_event(fx: float, kind: str) -> None:
    trace = combined_trace(tactile_stream((1.0, 1.5)), wrench_stream((1.0, 1.5), fx), PARAMS)
    assert [e.kind for e in trace.events] == [kind]
    assert 1.0 <= trace.events[0].t < 1.5
    assert set(np.unique(trace.states)) <= {NONE, SLIP_UP if fx > 0 else SLIP_DOWN}


def test_either_signal_alone_is_no_slip() -> None:
    no_force = combined_trace(tactile_stream((1.0, 1.5)), wrench_stream((1.0, 1.5), 0.0), PARAMS)
    assert no_force.events == [] and (no_force.value >= 1e-3).any()
    no_slide = combined_trace(tactile_stream((9.0, 9.5)), wrench_stream((1.0, 1.5), 3.0), PARAMS)
    assert no_slide.events == [] and (np.abs(no_slide.signals["force"]) >= 1.5).any()


def test_a_stopped_wrench_sensor_makes_the_force_unavailable() -> None:
    wrench = wrench_stream((1.0, 1.5), 3.0)
    keep = wrench.t < 0.8  # the wrench stream stops at 0.8 s
    stopped = WrenchStream(
        wrench.t[keep], wrench.seq[keep], wrench.force[keep], wrench.torque[keep]
    )
    trace = combined_trace(tactile_stream((1.0, 1.5)), stopped, PARAMS)
    assert trace.events == []
    assert not trace.available[trace.t > 0.8 + PARAMS.force.stale_after].any()
    assert trace.available[(trace.t > 0.2) & (trace.t < 0.78)].all()
    assert trace.stats["force_unavailable_frames"] > 0


def merged(tactile: TactileStream, wrench: WrenchStream) -> list[TactileFrame | WrenchSample]:
    """Samples in time order, wrench before tactile at equal times (the stream contract)."""
    items: list[tuple[float, int, TactileFrame | WrenchSample]] = []
    for i in range(len(wrench)):
        items.append((float(wrench.t[i]), 0, WrenchSample(float(wrench.t[i]), i, wrench.force[i])))
    for k in range(len(tactile)):
        frame = TactileFrame(float(tactile.t[k]), int(tactile.seq[k]), [p[k] for p in tactile.pads])
        items.append((float(tactile.t[k]), 1, frame))
    items.sort(key=lambda x: (x[0], x[1]))
    return [x[2] for x in items]


@pytest.mark.parametrize("fx", [3.0, -3.0])
def test_stream_equals_batch(fx: float) -> None:
    tactile, wrench = tactile_stream((1.0, 1.5)), wrench_stream((1.0, 1.5), fx)
    trace = combined_trace(tactile, wrench, PARAMS)
    det = CombinedSlipDetector(PARAMS)
    outs = [det.feed(s) for s in merged(tactile, wrench)]
    frames = [o for o in outs if o is not None]
    assert len(frames) == len(tactile)
    np.testing.assert_allclose([o.value for o in frames], trace.value, rtol=1e-9, atol=1e-18)
    assert [o.state for o in frames] == [STATE_NAMES[s] for s in trace.states]
    assert [o.available for o in frames] == trace.available.tolist()
    assert [o.event for o in frames if o.event] == trace.events
