"""Motion monitor (§3.2): nearest prototype, domain weights, confidence, dwell, joint names."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import pytest
from slipkb.detectors.algorithms.motion import MotionMonitor, dwell_filter
from slipkb.detectors.algorithms.params import MotionSpace, motion_space
from slipkb.detectors.algorithms.streams import JointStream
from slipkb.ontology.errors import SignalError
from slipkb.ontology.model import ConceptualSpace, Domain, Prototype


def space(arm_weight: float = 1.0) -> ConceptualSpace:
    return ConceptualSpace(
        name="test_space",
        domains=(
            Domain("arm", ("a1", "a2"), arm_weight),
            Domain("base", ("bx",), 1.0),
        ),
        prototypes=(
            Prototype("hold", "hold", MappingProxyType({})),
            Prototype("reach", "move_arm", MappingProxyType({"a1": 1.0})),
            Prototype("retract", "move_arm", MappingProxyType({"a1": -1.0})),
            Prototype("forward", "move_base", MappingProxyType({"bx": 2.0})),
        ),
    )


def test_motion_space_from_the_knowledge_base_form() -> None:
    ms = motion_space(space(arm_weight=4.0))
    assert ms.dimensions == ("a1", "a2", "bx")
    np.testing.assert_array_equal(ms.weights, [4.0, 4.0, 1.0])
    np.testing.assert_array_equal(ms.prototypes, [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 2]])
    assert ms.concepts == ("hold", "move_arm", "move_base")


def test_nearest_prototype_and_its_concept() -> None:
    mon = MotionMonitor(motion_space(space()), min_dwell=0.0)
    near = mon.nearest(np.array([[0.9, 0.0, 0.1], [-0.8, 0.1, 0.0], [0.0, 0.0, 1.9], [0, 0, 0]]))
    assert [mon.space.prototype_names[i] for i in near.prototype] == [
        "reach",
        "retract",
        "forward",
        "hold",
    ]
    assert [mon.concepts[i] for i in near.concept] == ["move_arm", "move_arm", "move_base", "hold"]


def test_domain_weights_change_the_winner() -> None:
    x = np.array([[0.6, 0.0, 1.2]])  # between reach (arm) and forward (base)
    plain = MotionMonitor(motion_space(space(1.0)))
    heavy_arm = MotionMonitor(motion_space(space(9.0)))
    # plain: d(reach) = sqrt(0.16 + 1.44) = 1.265, d(forward) = sqrt(0.36 + 0.64) = 1.0
    assert plain.concepts[plain.nearest(x).concept[0]] == "move_base"
    # arm weight 9: d(reach) = sqrt(9 * 0.16 + 1.44) = 1.697, d(forward) = sqrt(9*0.36+0.64)
    # = 1.970: the arm deviation now costs more, reach wins
    assert heavy_arm.concepts[heavy_arm.nearest(x).concept[0]] == "move_arm"


def test_confidence_is_the_margin_to_the_runner_up_concept() -> None:
    mon = MotionMonitor(motion_space(space()))
    # x = (0.5, 0, 0): reach at 0.5, hold at 0.5 -> a tie between concepts: 0
    # x = (0.75, 0, 0): reach 0.25, hold 0.75 (retract, same concept, is no rival) -> 1 - 1/3
    # x = (1, 0, 0): on the prototype -> 1
    near = mon.nearest(np.array([[0.5, 0, 0], [0.75, 0, 0], [1.0, 0, 0]]))
    np.testing.assert_allclose(near.confidence, [0.0, 2 / 3, 1.0], atol=1e-9)
    assert np.all((near.confidence >= 0) & (near.confidence <= 1))
    est = mon.update(0.0, [0.75, 0.0, 0.0])
    assert est.confidence == pytest.approx(2 / 3)
    assert (est.concept, est.raw, est.prototype) == ("move_arm", "move_arm", "reach")


def test_dwell_suppresses_flicker() -> None:
    t = np.arange(12) * 0.05  # 20 Hz
    raw = np.array([0, 0, 1, 0, 0, 1, 1, 1, 1, 1, 2, 0])
    # min_dwell 0.15 s: the single-sample 1 at 0.10 is suppressed; the run of 1 from 0.25 is
    # reported from 0.40 (0.15 s after it started); the single 2 and the final 0 are not.
    out = dwell_filter(t, raw, 0.15)
    np.testing.assert_array_equal(out, [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(dwell_filter(t, raw, 0.0), raw)


def test_stream_equals_batch_and_reports_changes() -> None:
    rng = np.random.default_rng(4)
    ms = motion_space(space(2.0))
    names = ("extra", "bx", "a2", "a1")  # other order, one extra joint
    n = 400
    centres = ms.prototypes[rng.integers(0, 4, n // 20).repeat(20)]
    vel = centres + rng.normal(0, 0.45, centres.shape)  # noisy: flicker near borders
    cols = np.column_stack([rng.normal(size=n), vel[:, 2], vel[:, 1], vel[:, 0]])
    joints = JointStream(np.arange(n) * 0.01, names, np.zeros_like(cols), cols)
    mon = MotionMonitor(ms, min_dwell=0.05)
    trace = mon.classify(joints)
    assert (trace.raw != trace.reported).any()  # the dwell did suppress something
    estimates = [mon.update(float(joints.t[i]), cols[i], names) for i in range(n)]
    assert [e.concept for e in estimates] == trace.names()
    assert [e.raw for e in estimates] == [trace.concepts[i] for i in trace.raw]
    np.testing.assert_allclose([e.confidence for e in estimates], trace.confidence, atol=1e-9)
    changes = [(e.t, e.concept) for e in estimates if e.changed]
    assert changes == trace.changes()
    assert mon.context == trace.names()[-1]


def test_missing_joints_are_named_extra_joints_ignored() -> None:
    mon = MotionMonitor(motion_space(space()))
    with pytest.raises(SignalError, match=r"\['a2'\]"):
        mon.update(0.0, [0.0, 0.0], names=("a1", "bx"))
    est = mon.update(0.0, [5.0, 1.0, 0.0, 0.0], names=("gripper", "a1", "a2", "bx"))
    assert est.concept == "move_arm"


def test_the_shipped_conceptual_space_classifies_its_own_prototypes() -> None:
    from slipkb.service.engine.snapshot import load_snapshot

    kb = load_snapshot().kb
    assert kb.conceptual_space is not None
    ms = motion_space(kb.conceptual_space)
    assert len(ms.dimensions) == 17 and len(ms.prototype_names) == 8
    mon = MotionMonitor(ms)
    near = mon.nearest(ms.prototypes)
    assert [ms.prototype_concepts[i] for i in near.prototype] == list(ms.prototype_concepts)
    np.testing.assert_allclose(near.confidence, 1.0)


def test_bad_space_is_refused() -> None:
    with pytest.raises(ValueError, match="weight"):
        MotionSpace(("a",), np.array([0.0]), np.zeros((1, 1)), ("p",), ("hold",))
    bad = ConceptualSpace(
        "s", (Domain("arm", ("a1",)),), (Prototype("p", "hold", MappingProxyType({"zz": 1})),)
    )
    with pytest.raises(ValueError, match=r"prototype p: dimensions \['zz'\]"):
        motion_space(bad)
