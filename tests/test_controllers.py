"""Grasp controllers: the registry's contract, and what each controller does with a slip."""

from __future__ import annotations

import pytest
from slipkb.detectors.algorithms.controllers import (
    ControllerError,
    GripCommand,
    make_controller,
)
from slipkb.ontology.algorithms import load_catalog
from slipkb.ontology.errors import UnknownNameError

#: The registered controller algorithms.
ALGORITHMS = sorted(load_catalog().controllers)
#: The paper's controllers (ontology/care_o_bot3.ttl).
KB_CONTROLLERS = [
    "force_minimising_controller",
    "hand_over_controller",
    "place_controller",
    "tighten_on_slip_controller",
]

ACTIONS = {"keep", "tighten", "relax", "release"}
THRESHOLD = 1.5  # the force detector's, in N


@pytest.fixture(scope="module")
def kb(snapshot):
    return snapshot.kb


def run(ctl, values, dt=0.02, t0=0.0):
    """Feed ``values`` at ``1/dt`` Hz; returns the commands."""
    return [ctl.step(t0 + i * dt, v) for i, v in enumerate(values)]


# --- contract: every registered controller ------------------------------------------------------


def test_every_kb_controller_names_a_registered_algorithm(kb):
    assert sorted(c.name for c in kb.controllers) == KB_CONTROLLERS
    assert {c.algorithm for c in kb.controllers} == set(ALGORITHMS)


@pytest.mark.parametrize("name", KB_CONTROLLERS)
def test_contract(name, kb):
    ctl = make_controller(kb.controller(name), threshold=THRESHOLD)
    assert ctl.name == name
    ctl.reset()
    assert ctl.grip == pytest.approx(float(kb.controller(name).parameters.get("min_grip", 0.2)))
    inputs = [None, 0.0, 0.5, 3.0, -3.0, "slip", "slip_down", None, 10.0, "slip_up", None]
    for cmd in run(ctl, inputs):
        assert isinstance(cmd, GripCommand)
        assert cmd.action in ACTIONS
        assert 0.0 <= cmd.grip <= 1.0
    ctl.reset(grip=0.55)
    assert ctl.grip == pytest.approx(0.55)
    assert ctl.step(0.0, None).grip == pytest.approx(0.55)  # first step: no time has passed


@pytest.mark.parametrize("name", ALGORITHMS)
def test_grip_stays_within_limits(name):
    ctl = make_controller(name, parameters={"min_grip": 0.3, "max_grip": 0.7}, threshold=1.0)
    ctl.reset()
    grips = [c.grip for c in run(ctl, [-50.0] * 300 + [None] * 3000)]
    assert max(grips) <= 0.7 + 1e-12
    assert min(grips) >= 0.0


def test_unknown_controller_lists_the_registered_ones():
    with pytest.raises(UnknownNameError) as err:
        make_controller("squeeze_controller")
    for name in ALGORITHMS:
        assert name in str(err.value)


@pytest.mark.parametrize(
    "params",
    [{"gain": "fast"}, {"min_grip": 0.9, "max_grip": 0.5}, {"release_grip": 0.5, "min_grip": 0.2}],
)
def test_bad_parameters_are_refused(params):
    with pytest.raises(ControllerError):
        make_controller("tighten_on_slip", parameters=params)


# --- tighten on slip ----------------------------------------------------------------------------


def test_tighten_raises_grip_in_proportion_to_the_slip_signal():
    rises = []
    for value in (1.5, 3.0):  # 1x and 2x the threshold
        ctl = make_controller(
            "tighten_on_slip", parameters={"gain": 0.5, "min_grip": 0.3},
            threshold=THRESHOLD,
        )
        ctl.reset()
        cmds = run(ctl, [value] * 11)  # 0.2 s
        assert cmds[-1].action == "tighten"
        rises.append(cmds[-1].grip - 0.3)
    assert rises[0] == pytest.approx(0.5 * 1.0 * 0.2)
    assert rises[1] == pytest.approx(2 * rises[0])


def test_tighten_ignores_noise_below_threshold_and_relaxes_slowly_to_the_floor():
    ctl = make_controller(
        "tighten_on_slip",
        parameters={"min_grip": 0.3, "relax_rate": 0.05},
        threshold=THRESHOLD,
    )
    ctl.reset(grip=0.6)
    cmds = run(ctl, [1.0, -1.2, 0.5] * 17)  # 1 s of sub-threshold noise
    assert cmds[-1].action == "relax"
    assert cmds[-1].grip == pytest.approx(0.6 - 0.05 * 1.0, abs=1e-9)
    cmds = run(ctl, [None] * 1000, t0=2.0)
    assert cmds[-1].grip == pytest.approx(0.3)
    assert cmds[-1].action == "keep"


def test_tighten_uses_the_magnitude_of_a_signed_signal():
    up = make_controller("tighten_on_slip", threshold=THRESHOLD)
    down = make_controller("tighten_on_slip", threshold=THRESHOLD)
    assert run(up, [3.0] * 5)[-1].grip == pytest.approx(run(down, [-3.0] * 5)[-1].grip)


# --- hand over ----------------------------------------------------------------------------------


@pytest.mark.parametrize("slip_up", [2.0, "slip_up"])
def test_hand_over_releases_on_slip_up_and_stays_open(slip_up):
    ctl = make_controller(
        "release_on_slip_up", parameters={"release_grip": 0.0}, threshold=THRESHOLD
    )
    ctl.reset(grip=0.6)
    cmds = run(ctl, [None, 0.4, slip_up, None, "slip_down", -5.0])
    assert [c.action for c in cmds[:2]] == ["keep", "keep"]
    assert cmds[2] == GripCommand(0.0, "release")
    assert all(c.action == "keep" and c.grip == 0.0 for c in cmds[3:])


@pytest.mark.parametrize("slip_down", [-2.0, "slip_down"])
def test_hand_over_tightens_on_slip_down(slip_down):
    ctl = make_controller("release_on_slip_up", threshold=THRESHOLD)
    ctl.reset(grip=0.5)
    cmds = run(ctl, [slip_down] * 10)
    assert cmds[-1].action == "tighten"
    assert cmds[-1].grip > 0.5


def test_hand_over_keeps_the_grip_on_a_slip_without_direction():
    ctl = make_controller("release_on_slip_up", threshold=THRESHOLD)
    ctl.reset(grip=0.5)
    assert {c for c in run(ctl, ["slip"] * 10)} == {GripCommand(0.5, "keep")}


# --- place --------------------------------------------------------------------------------------


def test_place_holds_while_lowering_and_releases_when_the_support_pushes_up():
    ctl = make_controller(
        "release_on_slip_up", parameters={"release_grip": 0.05}, threshold=THRESHOLD
    )
    ctl.reset(grip=0.5)
    lowering = run(ctl, [None, 0.3, -0.4] * 20)
    assert {c.grip for c in lowering} == {0.5}
    touch = ctl.step(2.0, "slip_up")
    assert touch == GripCommand(0.05, "release")


# --- force minimising (§3.4) --------------------------------------------------------------------


def test_force_minimising_lowers_the_grip_until_slip_then_raises_it_with_a_margin():
    ctl = make_controller(
        "force_minimising",
        parameters={"min_grip": 0.1, "relax_rate": 0.1, "gain": 0.5, "margin": 0.05},
        threshold=THRESHOLD,
    )
    ctl.reset(grip=0.6)
    falling = run(ctl, [None] * 51)  # 1 s without slip
    assert falling[-1].action == "relax"
    assert falling[-1].grip == pytest.approx(0.5)
    onset = ctl.step(1.02, 3.0)
    assert onset.action == "tighten"
    assert onset.grip == pytest.approx(0.5 + 0.05 + 0.5 * 2.0 * 0.02)
    after = ctl.step(1.04, 3.0)
    assert after.grip == pytest.approx(onset.grip + 0.5 * 2.0 * 0.02)  # margin once per slip
