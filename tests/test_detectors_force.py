"""Force slip detector (eq. 1-2): sign, rotation, taring of the weight, stream == batch."""

from __future__ import annotations

import numpy as np
import pytest
from slipkb.detectors.algorithms.force import (
    ForceSlipDetector,
    force_signal,
    force_trace,
    tared_force_signal,
)
from slipkb.detectors.algorithms.frames import WrenchSample
from slipkb.detectors.algorithms.params import ForceParameters
from slipkb.detectors.algorithms.streams import WrenchStream

# 90 degrees about z: grasp x = sensor y, grasp y = -sensor x (R maps sensor -> grasp).
RZ90 = ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0))


def test_a_force_along_the_slip_axis_gives_a_signed_output() -> None:
    force = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0], [0.0, 5.0, -7.0]])
    np.testing.assert_allclose(force_signal(force), [3.0, -3.0, 0.0])


def test_the_rotation_is_applied_as_eq_1_says() -> None:
    force = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 0.0], [0.3, -0.4, 2.0]])
    out = force_signal(force, RZ90, (1.0, 0.0, 0.0))
    np.testing.assert_allclose(out, [2.0, 0.0, -0.4])
    # literally: f_grasp = R f (eq. 1), f_direction = f_grasp . d (eq. 2)
    literal = [float((np.asarray(RZ90) @ f) @ np.array([1.0, 0.0, 0.0])) for f in force]
    np.testing.assert_allclose(out, literal)
    # the same through the parameters, with the direction along grasp y
    params = ForceParameters(direction=(0.0, 1.0, 0.0), grasp_rotation=RZ90, tare_samples=0)
    np.testing.assert_allclose(tared_force_signal(force, params), [0.0, -1.0, -0.3])


def test_the_direction_is_normalised_so_the_threshold_stays_in_newtons() -> None:
    params = ForceParameters(direction=(2.0, 0.0, 0.0), tare_samples=0)
    assert params.direction == (1.0, 0.0, 0.0)
    assert tared_force_signal(np.array([[3.0, 0.0, 0.0]]), params)[0] == pytest.approx(3.0)


def weight_then_pull(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """50 Hz: the object's weight (-6.5 N along z) with noise, a +3 N pull up from 2 s."""
    n = 200
    t = np.arange(n) / 50.0
    force = np.zeros((n, 3))
    force[:, 2] = -6.5
    force += rng.normal(0.0, 0.05, size=force.shape)
    force[t >= 2.0, 2] += 3.0
    return t, force


def test_the_weight_is_tared_from_the_first_samples() -> None:
    t, force = weight_then_pull(np.random.default_rng(0))
    up = (0.0, 0.0, 1.0)
    untared = tared_force_signal(force, ForceParameters(direction=up, tare_samples=0))
    assert np.all(untared[t < 2.0] < -6.0)  # without taring the weight reads as slip_down
    params = ForceParameters(direction=up, tare_samples=25)
    out = tared_force_signal(force, params)
    assert np.all(out[:25] == 0.0)  # taring: no output
    tare = force[:25].mean(axis=0)
    np.testing.assert_allclose(out[25:], force[25:, 2] - tare[2])
    assert np.all(np.abs(out[(t >= 0.5) & (t < 2.0)]) < 0.5)
    assert np.all(out[t >= 2.0] > 2.5)
    trace = force_trace(WrenchStream(t, np.arange(len(t)), force, np.zeros_like(force)), params)
    assert [e.kind for e in trace.events] == ["slip_up"]
    assert trace.events[0].t == pytest.approx(2.0)
    assert not trace.available[:25].any() and trace.available[25:].all()


def test_the_tare_subtracts_before_the_rotation() -> None:
    force = np.array([[0.0, 4.0, 0.0]] * 3 + [[0.0, 5.0, 0.0]])
    params = ForceParameters(grasp_rotation=RZ90, tare_samples=3)
    np.testing.assert_allclose(tared_force_signal(force, params), [0, 0, 0, 1.0])


def test_stream_equals_batch_and_reset_re_tares() -> None:
    t, force = weight_then_pull(np.random.default_rng(1))
    params = ForceParameters(direction=(0.0, 0.0, 1.0), grasp_rotation=RZ90, tare_samples=10)
    batch = tared_force_signal(force, params)
    det = ForceSlipDetector(params)
    streamed = np.array([det.update(float(ti), f) for ti, f in zip(t, force, strict=True)])
    np.testing.assert_allclose(streamed, batch, rtol=1e-12, atol=1e-12)
    # activation again mid-pull: the pull becomes the new tare
    det.reset()
    later = [det.update(float(ti), f) for ti, f in zip(t[150:], force[150:], strict=True)]
    np.testing.assert_allclose(later, tared_force_signal(force[150:], params), atol=1e-12)
    assert abs(later[-1]) < 0.5


def test_feed_gives_states_events_and_availability() -> None:
    t, force = weight_then_pull(np.random.default_rng(2))
    params = ForceParameters(direction=(0.0, 0.0, 1.0), tare_samples=25)
    det = ForceSlipDetector(params)
    outs = [
        det.feed(WrenchSample(float(ti), i, f))
        for i, (ti, f) in enumerate(zip(t, force, strict=True))
    ]
    assert all(o is not None for o in outs)
    assert [o.available for o in outs if o] == [i >= 25 for i in range(len(t))]
    events = [o.event for o in outs if o and o.event]
    trace = force_trace(WrenchStream(t, np.arange(len(t)), force, np.zeros_like(force)), params)
    assert events == trace.events
    assert det.available(float(t[-1]) + 0.1)
    assert not det.available(float(t[-1]) + 1.0)  # the wrench stream stopped
