"""A motion-monitor space learned from simulated trials of one seed, scored on another.

What is checked: the learned space (window features, per-concept prototypes) beats the shipped
one on a test seed it never saw; its Turtle validates and loads as the knowledge base's space;
the window features streamed sample by sample equal the batch ones; a test set that shares a
seed or a trial with the training set is refused.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest
from kb_fixtures import copy_kb
from slipkb.clients.cli import main
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.algorithms.streams import JointStream
from slipkb.detectors.calibration.space_learning import LearnedSpace, featured, learn_space
from slipkb.detectors.evaluation.evaluate import TRUE_CONTEXT
from slipkb.detectors.evaluation.space_score import check_specs_apart, recall, score_trials
from slipkb.detectors.sim.simulator import TrialSpec, simulate_trial, trial_specs
from slipkb.ontology.errors import SignalError
from slipkb.ontology.model import WINDOW_MAX, WINDOW_MIN, ConceptualSpace
from slipkb.service.engine.snapshot import load_snapshot

# The robot's own motions; the hold segments around each action are the rest concept's data.
ACTIONS = ("grasp", "release", "move_base")
TRAIN_SEED, TEST_SEED = 1, 3


@functools.cache
def _shipped() -> ConceptualSpace:
    space = load_snapshot().kb.conceptual_space
    assert space is not None
    return space


@functools.cache
def _learned() -> LearnedSpace:
    """Learned on one trial of each action x object x grasp of the training seed (18)."""
    train = trial_specs(1, TRAIN_SEED, actions=ACTIONS)
    return learn_space([simulate_trial(s) for s in train], TRUE_CONTEXT, _shipped())


def test_learned_space_beats_the_shipped_one_on_another_seed() -> None:
    train = trial_specs(1, TRAIN_SEED, actions=ACTIONS)
    test_specs = trial_specs(1, TEST_SEED, actions=ACTIONS)
    check_specs_apart(train, test_specs, TRAIN_SEED, TEST_SEED)
    test = [simulate_trial(s) for s in test_specs]
    learned = score_trials(_learned().space, test, TRUE_CONTEXT, 0.2)
    shipped = score_trials(_shipped(), test, TRUE_CONTEXT, 0.2)
    for context in ACTIONS:
        ours, theirs = recall(learned, context), recall(shipped, context)
        assert ours is not None and theirs is not None
        # Measured 0.70 / 0.64 / 0.87 against 0.25 / 0.49 / 0.66: a clear margin, not noise.
        assert ours > theirs + 0.1, (context, ours, theirs)
    rest = recall(learned, "hold")
    assert rest is not None and rest > 0.8
    # move_arm has no training samples: it keeps its hand-written prototype.
    assert _learned().source["move_arm"] == "hand-written"
    assert {_learned().source[c] for c in (*ACTIONS, "hold")} == {"learned"}


def test_learned_turtle_validates_and_loads_as_the_space(tmp_path: Path) -> None:
    kb_dir = copy_kb(tmp_path)
    learned = _learned()
    (kb_dir / "ontology" / "motion_space.ttl").write_text(
        learned.turtle(["learned by tests/test_space_learning.py"]), encoding="utf-8"
    )
    assert main(["validate", "--kb", str(kb_dir), "--no-reasoner"]) == 0
    loaded = load_snapshot(kb_dir).kb.conceptual_space
    assert loaded is not None
    assert loaded.dimensions == learned.space.dimensions
    assert dict(loaded.features) == dict(learned.space.features)
    assert {p.name: (p.concept, dict(p.values)) for p in loaded.prototypes} == {
        p.name: (p.concept, dict(p.values)) for p in learned.space.prototypes
    }


def test_the_learned_space_goes_into_a_knowledge_base_as_a_value() -> None:
    """What the evaluation does with it: replace the knowledge base's space, run a monitor."""
    kb = dataclasses.replace(load_snapshot().kb, conceptual_space=_learned().space)
    assert kb.conceptual_space is not None
    trial = simulate_trial(trial_specs(1, TEST_SEED, actions=("move_base",))[0])
    assert trial.joints is not None
    trace = MotionMonitor(motion_space(kb.conceptual_space), 0.2).classify(trial.joints)
    assert "move_base" in trace.names()


def test_window_features_streamed_equal_the_batch_ones() -> None:
    base = _shipped()
    space = featured(base, 0.4)
    kinds = {f.kind for f in space.features.values()}
    assert {WINDOW_MAX, WINDOW_MIN} <= kinds
    arrays = motion_space(space)
    rng = np.random.default_rng(7)
    names = ("extra", *reversed(arrays.joints))  # another order and a joint the space lacks
    n = 300
    # Irregular sample times (gaps longer than the window too) and bursts of motion.
    t = np.cumsum(rng.choice([0.005, 0.01, 0.02, 0.5], size=n, p=[0.3, 0.5, 0.18, 0.02]))
    vel = rng.normal(0, 0.3, (n, len(names))) * (rng.random((n // 30, 1)) > 0.5).repeat(30, 0)
    joints = JointStream(t, names, np.zeros_like(vel), vel)
    monitor = MotionMonitor(arrays, min_dwell=0.05)
    trace = monitor.classify(joints)
    assert len(set(trace.raw.tolist())) > 1  # the stream is not one concept throughout
    for _ in range(2):  # the second pass: time going back restarts the window history
        streamed = [monitor.update(float(t[i]), vel[i], names) for i in range(n)]
        assert [e.raw for e in streamed] == [trace.concepts[i] for i in trace.raw]
        np.testing.assert_allclose([e.confidence for e in streamed], trace.confidence,
                                   atol=1e-9)


def test_a_test_set_sharing_a_seed_or_a_trial_is_refused() -> None:
    train = trial_specs(1, TRAIN_SEED, actions=ACTIONS)
    with pytest.raises(SignalError, match="same seed 1"):
        check_specs_apart(
            train, trial_specs(1, TRAIN_SEED, actions=ACTIONS), TRAIN_SEED, TRAIN_SEED
        )
    shared = [*trial_specs(1, TEST_SEED, actions=ACTIONS), train[0]]
    with pytest.raises(SignalError, match=f"share the trial {train[0].name}"):
        check_specs_apart(train, shared, TRAIN_SEED, TEST_SEED)
    # Trials of other seeds whose per-trial seeds happen to be equal are one trial twice.
    twin = TrialSpec("slip_up", train[1].object, train[1].grasp, 0, train[1].seed)
    with pytest.raises(SignalError, match="share the simulation seed"):
        check_specs_apart(train, [twin], TRAIN_SEED, TEST_SEED)


def test_cli_prints_shipped_beside_learned_and_writes_the_space(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "learned.ttl"
    assert main(["prototypes", "learn", "--simulate", "--trials", "1", "--test-trials", "1",
                 "--validation-trials", "0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "test seed 3 (42 trials); learned on seed 1 (42 trials)" in text
    rows = {tuple(line.split()[:2]): line.split()[2:] for line in text.splitlines()
            if line.strip().startswith(("0.2s", "0.1s", "0s"))}
    assert set(rows) == {(d, s) for d in ("0.2s", "0.1s", "0s")
                         for s in ("shipped", "learned", "limit")}
    header = next(line.split() for line in text.splitlines() if line.strip().startswith("dwell"))
    grasp = header.index("grasp") - 2
    assert float(rows[("0.2s", "learned")][grasp]) > float(rows[("0.2s", "shipped")][grasp])
    assert float(rows[("0.2s", "learned")][grasp]) <= float(rows[("0.2s", "limit")][grasp])
    assert "slip:feature" in out.read_text(encoding="utf-8")


def test_cli_refuses_a_test_seed_equal_to_the_training_seed(
    capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["prototypes", "learn", "--simulate", "--seed", "2", "--test-seed", "2"]) == 2
    assert "same seed 2" in capsys.readouterr().err
