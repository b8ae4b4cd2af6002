"""The closed-loop simulated world: a tighter grip stops a slip, a release drops or hands over."""

from __future__ import annotations

import math

import numpy as np
import pytest
from slipkb.detectors.algorithms.frames import JointFrame, TactileFrame, WrenchSample
from slipkb.detectors.sim.world import (
    JOINT_NAMES,
    World,
    WorldConfig,
    parse_script,
    with_geometry,
)
from slipkb.ontology.errors import WorldError


def advance(world: World, until: float) -> list:
    return list(world.advance(until))


def run_until_phase(world: World, name: str, limit: float = 30.0) -> None:
    while world.state.phase != name and world.state.t < limit:
        advance(world, world.state.t + 0.05)
    assert world.state.phase == name


# --- physics ------------------------------------------------------------------------------------


def test_a_loose_grip_lets_the_object_slip_out_while_the_base_drives():
    world = World("carry")
    world.set_grip(0.3)
    advance(world, 12.0)
    assert world.state.slips, "the bumps should make the object slip"
    assert world.state.outcome == "dropped"
    assert world.state.displacement < -world.config.max_slip


def test_a_tight_grip_keeps_the_object_through_the_same_bumps():
    world = World("carry")
    world.set_grip(0.6)
    advance(world, 12.0)
    assert world.state.outcome == "held"
    assert world.state.slips == []
    assert world.state.displacement == 0.0


def test_tightening_stops_a_slip_that_is_under_way():
    world = World("hold")
    world.set_grip(0.2)  # friction 0.4 * 8 N = 3.2 N < weight 3.4 N: it slides after the lift
    run_until_phase(world, "hold")
    advance(world, world.state.t + 0.3)
    assert world.state.slip_velocity < 0.0
    world.set_grip(0.5)
    advance(world, world.state.t + 0.3)
    assert world.state.slip_velocity == 0.0
    stopped_at = world.state.displacement
    advance(world, world.state.t + 1.0)
    assert world.state.displacement == stopped_at
    assert world.state.outcome == "held"
    assert len(world.state.slips) == 1 and world.state.slips[0][2] < 0.0


def test_releasing_with_nobody_there_drops_the_object():
    world = World("hold")
    world.set_grip(0.5)
    run_until_phase(world, "hold")
    world.set_grip(0.0)
    advance(world, world.state.t + 0.5)
    assert world.state.outcome == "dropped"


def test_releasing_while_the_person_pulls_hands_the_object_over():
    world = World("hand_over")
    world.set_grip(0.6)
    for task, phase in (("pick", "hold"), ("carry", "stop"), ("hand_over", "hand over")):
        world.set_task(task)
        run_until_phase(world, phase)
    advance(world, world.state.t + 0.3)
    assert world.state.person_holding and world.state.pull > 1.0
    world.set_grip(0.0)
    advance(world, world.state.t + 0.5)
    assert world.state.outcome == "handed_over"


def test_a_hand_that_never_lets_go_loses_the_tug_of_war():
    world = World("hand_over", config=WorldConfig(pull_max=40.0))
    world.set_grip(0.3)
    for task, phase in (("pick", "hold"), ("carry", "stop"), ("hand_over", "hand over")):
        world.set_task(task)
        run_until_phase(world, phase)
    advance(world, world.state.t + 4.0)
    assert world.state.outcome in ("pulled_out", "dropped")


def test_phases_wait_for_the_planners_task():
    world = World("hand_over")
    world.set_grip(0.5)
    advance(world, 3.0)
    assert world.waiting_for == "pick"
    assert world.state.outcome == "not_grasped"
    world.set_task("pick")
    advance(world, 4.0)
    assert world.state.outcome == "held"


# --- rendering ----------------------------------------------------------------------------------


def test_frames_have_the_papers_rates_shapes_and_joint_names():
    world = World("carry", seed=3)
    world.set_grip(0.5)
    frames = advance(world, 4.0)
    joints = [f for f in frames if isinstance(f, JointFrame)]
    wrench = [f for f in frames if isinstance(f, WrenchSample)]
    tactile = [f for f in frames if isinstance(f, TactileFrame)]
    assert len(joints) == pytest.approx(200, abs=2)
    assert len(wrench) == pytest.approx(200, abs=2)
    assert len(tactile) == pytest.approx(120, abs=2)
    assert joints[0].names == JOINT_NAMES and len(JOINT_NAMES) == 17
    assert [p.shape for p in tactile[-1].pads] == [(14, 6), (13, 6)] * 3
    raw = np.concatenate([p.ravel() for f in tactile for p in f.pads])
    assert raw.min() >= 0 and raw.max() <= 4095 and np.all(raw == np.round(raw))
    assert raw.max() > 100  # the grasp loads the pads
    assert [f.seq for f in wrench] == list(range(1, len(wrench) + 1))
    times = [f.t for f in frames]
    assert times == sorted(times)


def test_the_same_seed_gives_the_same_frames():
    def digest(seed: int) -> float:
        world = World("carry", seed=seed)
        world.set_grip(0.4)
        total = 0.0
        for f in world.advance(3.0):
            if isinstance(f, WrenchSample):
                total += float(np.sum(f.force))
            elif isinstance(f, TactileFrame):
                total += float(sum(np.sum(p) for p in f.pads))
        return total

    assert digest(1) == digest(1)
    assert digest(1) != digest(2)


def test_wrench_is_rendered_in_the_sensor_frame_of_the_grasp_rotation():
    rot = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))  # sensor z is the slip axis
    config = with_geometry(
        WorldConfig(force_noise=0.0), slip_axis=(1.0, 0.0, 0.0), grasp_rotation=rot
    )
    world = World("hold", config=config)
    world.set_grip(0.5)
    run_until_phase(world, "hold")
    frames = [f for f in advance(world, world.state.t + 1.0) if isinstance(f, WrenchSample)]
    force = np.asarray(frames[-1].force)
    along = np.asarray(rot) @ force  # eq. 1: grasp frame
    weight = (world.object.mass_kg + world.config.hand_mass) * 9.81
    assert along[0] == pytest.approx(-weight, rel=1e-6)  # hanging object + hand: down the axis
    assert abs(force[0]) < 1e-9 and abs(force[2]) == pytest.approx(weight, rel=1e-6)


def test_a_stopped_sensor_sends_no_frames_in_its_window():
    world = World("hold?stop=wrench_sensor@1.0-2.0")
    world.set_grip(0.5)
    wrench_t = [f.t for f in advance(world, 3.0) if isinstance(f, WrenchSample)]
    assert wrench_t and not [t for t in wrench_t if 1.0 <= t < 2.0]
    assert any(t >= 2.0 for t in wrench_t)


def test_script_specs():
    assert parse_script("hand_over") == ("hand_over", ())
    assert parse_script("handover") == ("hand_over", ())  # the alias users typed
    name, (stop,) = parse_script("hold?stop=tactile_sensor@3")
    assert (name, stop.sensor, stop.start, stop.end) == ("hold", "tactile_sensor", 3.0, math.inf)
    name, stops = parse_script("carry?stop=tactile_sensor@1-2,wrench_sensor@4")
    assert name == "carry"
    assert [(s.sensor, s.start, s.end) for s in stops] == [
        ("tactile_sensor", 1.0, 2.0),
        ("wrench_sensor", 4.0, math.inf),
    ]


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("juggle", "valid: carry, drop, hand_over, hold"),
        ("hold?stop=camera@1", "valid: tactile_sensor, wrench_sensor"),
        ("hold?stop=wrench_sensor@soon", "times must be seconds"),
        ("hold?stop=wrench_sensor@3-1", "start < end"),
        ("hold?speed=2", "valid: stop="),
    ],
)
def test_bad_script_specs_say_what_is_valid(spec, says):
    with pytest.raises(WorldError, match=says):
        World(spec)
