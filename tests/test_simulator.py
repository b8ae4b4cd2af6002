"""The simulator of the paper's experiment: seeded, at the paper's rates, stated physics."""

from __future__ import annotations

import numpy as np
import pytest
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.sim.simulator import (
    ACTIONS,
    GRASPS,
    HOLD,
    JOINT_NAMES,
    OBJECTS,
    PAD_NAMES,
    PAD_SHAPES,
    TrialSpec,
    action_segment,
    render_contact,
    simulate_trial,
    surface_profile,
    trial_specs,
)
from slipkb.ontology.errors import SignalError


def _spec(action: str, obj: str = "pringles_can", grasp: str = "three_finger", k: int = 0
          ) -> TrialSpec:
    return next(
        s for s in trial_specs(k + 1, 7, actions=(action,), objects=(obj,), grasps=(grasp,))
        if s.trial == k
    )


def _tared_axis_force(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Force along the grasp's up axis (identity rotation) minus its mean before the action."""
    assert rec.wrench is not None
    start, _ = action_segment(rec)
    fx = rec.wrench.force[:, 0]
    return rec.wrench.t, fx - fx[rec.wrench.t < start - 0.1].mean()


def _column_centroid(rec: Recording, pad: int) -> np.ndarray:
    """Column centroid of one pad's pressure per frame (NaN on empty frames)."""
    assert rec.tactile is not None
    p = rec.tactile.pads[pad]
    total = p.sum(axis=(1, 2))
    cols = (p.sum(axis=1) * np.arange(p.shape[2])).sum(axis=1)
    return np.where(total > 0, cols / np.where(total > 0, total, 1), np.nan)


def _segment_frames(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    assert rec.tactile is not None
    start, end = action_segment(rec)
    t = rec.tactile.t
    return t < start, (t >= start) & (t < end), t >= end


def test_trial_set_is_every_action_object_grasp_times_trials() -> None:
    specs = trial_specs(10, 0)
    assert len(specs) == 7 * 3 * 2 * 10
    assert {s.action for s in specs} == set(ACTIONS)
    assert {s.object for s in specs} == set(OBJECTS)
    assert {s.grasp for s in specs} == set(GRASPS)
    assert len({s.seed for s in specs}) == len(specs)


def test_a_trial_does_not_depend_on_the_set_it_is_drawn_from() -> None:
    whole = {s.name: s.seed for s in trial_specs(3, 5)}
    part = trial_specs(2, 5, actions=("slip_up",), objects=("paper_cup",))
    assert all(whole[s.name] == s.seed for s in part)


def test_unknown_names_are_refused_with_the_valid_ones() -> None:
    with pytest.raises(SignalError, match="valid: grasp, move_base"):
        trial_specs(1, 0, actions=("juggle",))
    with pytest.raises(SignalError, match="trials must be"):
        trial_specs(0, 0)


def test_same_seed_same_recording_other_seed_other_noise() -> None:
    spec = _spec("slip_down")
    a, b = simulate_trial(spec), simulate_trial(spec)
    assert a.tactile is not None and b.tactile is not None
    for pa, pb in zip(a.tactile.pads, b.tactile.pads, strict=True):
        np.testing.assert_array_equal(pa, pb)
    assert a.wrench is not None and b.wrench is not None
    np.testing.assert_array_equal(a.wrench.force, b.wrench.force)
    other = simulate_trial(TrialSpec(spec.action, spec.object, spec.grasp, 0, spec.seed + 1))
    assert other.wrench is not None
    assert not np.array_equal(other.wrench.force[:50], a.wrench.force[:50])


def test_streams_have_the_paper_rates_shapes_and_joint_names() -> None:
    rec = simulate_trial(_spec("move_base", "sprite_bottle", "two_finger"))
    tac, wre, jnt = rec.tactile, rec.wrench, rec.joints
    assert tac is not None and wre is not None and jnt is not None
    assert tac.pad_names == PAD_NAMES
    for pad, shape in zip(tac.pads, PAD_SHAPES, strict=True):
        assert pad.shape == (len(tac), *shape)
        assert pad.min() >= 0 and pad.max() <= 4095
        np.testing.assert_array_equal(pad, np.rint(pad))  # raw 12-bit counts
    assert np.median(np.diff(tac.t)) == pytest.approx(1 / 30, abs=1e-3)
    assert np.median(np.diff(wre.t)) == pytest.approx(1 / 50, abs=1e-6)
    assert np.median(np.diff(jnt.t)) == pytest.approx(1 / 50, abs=1e-6)
    np.testing.assert_array_equal(np.diff(tac.seq), 1)
    assert wre.force.shape == wre.torque.shape == (len(wre), 3)
    assert jnt.names == JOINT_NAMES and len(JOINT_NAMES) == 17
    assert jnt.velocity.shape == jnt.position.shape == (len(jnt), 17)
    assert 2.5 < wre.t[-1] < 6.0  # a few seconds per trial


@pytest.mark.parametrize("action", ACTIONS)
def test_labels_are_hold_action_hold(action: str) -> None:
    rec = simulate_trial(_spec(action))
    assert rec.labels is not None
    assert rec.labels.names == (HOLD, action, HOLD)
    start, end = action_segment(rec)
    assert 0.5 < start < end <= rec.labels.t[-1] + 1e-9
    assert rec.labels.at(start + 0.01) == action
    assert rec.meta["action"] == action


def test_two_finger_grasp_leaves_the_thumb_pads_empty() -> None:
    rec = simulate_trial(_spec("rotate_cw", grasp="two_finger"))
    assert rec.tactile is not None
    assert rec.tactile.pads[0].max() == 0 and rec.tactile.pads[1].max() == 0
    assert rec.tactile.pads[3].max() > 100 and rec.tactile.pads[5].max() > 100


def test_grasp_has_pressure_onset_while_the_hand_closes() -> None:
    rec = simulate_trial(_spec("grasp"))
    before, _, after = _segment_frames(rec)
    assert rec.tactile is not None and rec.joints is not None
    total = sum(p.reshape(len(p), -1).sum(axis=1) for p in rec.tactile.pads)
    assert total[before].max() == 0  # no contact before the grasp
    assert total[after].min() > 1000  # held after it
    start, end = action_segment(rec)
    inside = (rec.joints.t >= start) & (rec.joints.t < end)
    closing = rec.joints.velocity[:, JOINT_NAMES.index("sdh_finger_12_joint")]
    assert closing[inside].max() > 0.3 and closing[~inside].max() < 0.05


def test_release_pressure_decays_and_the_hand_opens() -> None:
    rec = simulate_trial(_spec("release", "sprite_bottle"))
    before, _, after = _segment_frames(rec)
    assert rec.tactile is not None and rec.joints is not None
    total = sum(p.reshape(len(p), -1).sum(axis=1) for p in rec.tactile.pads)
    assert total[before].min() > 1000 and total[after].max() == 0
    opening = rec.joints.velocity[:, JOINT_NAMES.index("sdh_finger_12_joint")]
    assert opening.min() < -0.3
    t, fx = _tared_axis_force(rec)
    weight = OBJECTS["sprite_bottle"].mass_kg * 9.81
    # Once dropped, the tared weight leaves the wrist: +m g along the up axis.
    assert fx[t > t[-1] - 0.5].mean() == pytest.approx(weight, abs=0.5)


@pytest.mark.parametrize("action, sign", [("slip_down", -1.0), ("slip_up", 1.0)])
def test_slip_gives_a_force_along_the_axis_and_a_translating_pattern(action: str, sign: float
                                                                     ) -> None:
    rec = simulate_trial(_spec(action))
    t, fx = _tared_axis_force(rec)
    start, end = action_segment(rec)
    inside = (t >= start) & (t < end)
    assert (sign * fx[inside]).max() > 1.5  # beyond the paper's force threshold
    assert (-sign * fx[inside]).max() < 0.8  # and not the other way
    before, _, after = _segment_frames(rec)
    centroid = _column_centroid(rec, 1)
    moved = np.nanmean(centroid[after]) - np.nanmean(centroid[before])
    moved = np.nanmean(centroid[after]) - np.nanmean(centroid[before])
    # Down moves towards higher columns on every pad (module docstring).
    assert -sign * moved > 0.3


def test_move_base_gives_inertial_force_but_a_still_pattern() -> None:
    rec = simulate_trial(_spec("move_base"))
    assert rec.joints is not None
    vx = rec.joints.velocity[:, JOINT_NAMES.index("base_x")]
    assert vx.max() == pytest.approx(0.25, abs=0.03) and vx.min() == pytest.approx(-0.25, abs=0.03)
    # Forward 20 cm and back: the base returns where it started.
    x = rec.joints.position[:, JOINT_NAMES.index("base_x")]
    assert x.max() == pytest.approx(0.2, abs=0.03) and abs(x[-1]) < 0.03
    t, fx = _tared_axis_force(rec)
    start, end = action_segment(rec)
    inside = (t >= start) & (t < end)
    assert np.abs(fx[inside]).max() > 1.0
    centroid = _column_centroid(rec, 1)
    _, during, _ = _segment_frames(rec)
    assert np.nanmax(np.abs(centroid[during] - np.nanmean(centroid))) < 0.25


@pytest.mark.parametrize("action, sign", [("rotate_ccw", 1.0), ("rotate_cw", -1.0)])
def test_rotation_turns_the_contact_pattern(action: str, sign: float) -> None:
    rec = simulate_trial(_spec(action, "paper_cup"))
    assert rec.tactile is not None
    before, _, after = _segment_frames(rec)

    def orientation(frames: np.ndarray) -> float:
        p = rec.tactile.pads[0][frames].mean(axis=0)  # thumb proximal: a strip
        r, c = np.mgrid[: p.shape[0], : p.shape[1]]
        w = p / p.sum()
        mr, mc = (w * r).sum(), (w * c).sum()
        crc = (w * (r - mr) * (c - mc)).sum()
        crr, ccc = (w * (r - mr) ** 2).sum(), (w * (c - mc) ** 2).sum()
        return 0.5 * float(np.arctan2(2 * crc, ccc - crr))

    turned = orientation(after) - orientation(before)
    assert sign * turned > np.radians(3)


def test_hold_noise_is_at_the_stated_levels() -> None:
    rec = simulate_trial(_spec("rotate_cw"))
    assert rec.wrench is not None
    start, _ = action_segment(rec)
    quiet = rec.wrench.t < start
    std = rec.wrench.force[quiet].std(axis=0)
    assert np.all((std > 0.08) & (std < 0.4))
    assert rec.wrench.torque[quiet].std(axis=0).max() < 0.03


def test_render_contact_checks_shapes_and_keeps_the_load() -> None:
    obj = OBJECTS["pringles_can"]
    rng = np.random.default_rng(0)
    profile = surface_profile(rng)
    with pytest.raises(SignalError, match="expected"):
        render_contact((14, 6), np.ones(3), np.zeros((2, 2)), np.zeros(3), np.zeros(3), obj,
                       profile, distal=False)
    light = render_contact((14, 6), np.array([1.0]), np.array([[6.5, 2.5]]), np.zeros(1),
                           np.zeros(1), obj, profile, distal=True)
    heavy = render_contact((14, 6), np.array([4.0]), np.array([[6.5, 2.5]]), np.zeros(1),
                           np.zeros(1), obj, profile, distal=True)
    assert heavy.max() > 2 * light.max()  # more force, more pressure (and a wider patch)
    assert int(np.argmax(heavy[0].sum(axis=1))) in (6, 7)  # centred where asked
