"""The paper's question: commanded contexts, measured rankings, and the adaptive columns set
against every fixed detector the task admits (issue 12)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from cli_runner import slipkb
from slipkb.detectors.evaluation import compare
from slipkb.detectors.evaluation import rankings as rk
from slipkb.detectors.evaluation.evaluate import (
    ADAPTIVE,
    ADAPTIVE_KB,
    ADAPTIVE_KB_MONITOR,
    ADAPTIVE_MONITOR,
    Evaluation,
    Harness,
    TrialInfo,
    check_apart,
)
from slipkb.detectors.sim.simulator import simulate_trial, trial_specs
from slipkb.ontology.errors import SignalError
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.engine.validate import check_kb
from slipkb.service.kb.paths import DETECTOR_RANKINGS, copy_with, kb_paths


def _trials(seed: int, actions: tuple[str, ...] | None = None) -> list[tuple[TrialInfo, object]]:
    specs = trial_specs(1, seed) if actions is None else trial_specs(1, seed, actions=actions)
    return [
        (TrialInfo(s.action, s.object, s.grasp, s.trial, f"simulated:{s.name}", s.seed),
         simulate_trial(s))
        for s in specs
    ]


@pytest.fixture(scope="module")
def training(snapshot: Snapshot) -> Evaluation:
    """The fixed detectors on one trial per cell of seed 11 (42 trials)."""
    return Harness(snapshot, adaptive=False).evaluate(_trials(11))  # type: ignore[arg-type]


def test_a_commanded_base_motion_selects_the_base_detector_from_the_command_on(
    snapshot: Snapshot,
) -> None:
    result = Harness(snapshot).evaluate(_trials(3, ("move_base",)))  # type: ignore[arg-type]
    on_base, on_hold = result.decisions["move_base"], result.decisions["hold"]
    assert on_base != on_hold
    for r in result.trials:
        assert r.activated[ADAPTIVE] == (on_hold, on_base, on_hold), r.info
    # With the command the whole labelled segment is move_base; the monitor alone misses its
    # start (it needs the base fast enough for its dwell).
    fused, alone = result.accuracy(fused=True), result.accuracy()
    assert fused["move_base"] == 1.0 > alone["move_base"]
    # The force detector chosen for hold fires while the base accelerates from rest, so the
    # column without commands keeps false positives that the commanded one does not.
    assert result.counts("move_base", ADAPTIVE)[0] < result.counts("move_base", ADAPTIVE_MONITOR)[0]


def test_measured_rankings_follow_the_counts_by_the_stated_rule(
    snapshot: Snapshot, training: Evaluation
) -> None:
    counts = rk.measure(training)
    assert set(counts) == {"grasp", "hold", "move_base", "release"}  # move_arm: no trials
    hold = counts["hold"]["force_slip_detector"]
    assert (hold.negative_trials, hold.positive_trials) == (12, 12)  # rotate x2, slip x2
    ranked = rk.measured_rankings(snapshot.kb, counts, "test set")
    for context, by in counts.items():
        mine = sorted((r for r in ranked if r.context == context), key=lambda r: r.rank)
        expected = sorted(
            by, key=lambda d: (by[d].errors, by[d].false_positives, -by[d].true_positives, d)
        )
        assert [r.subject for r in mine] == expected
        for r in mine:
            c = by[r.subject]
            assert (r.false_positives, r.negative_trials, r.true_positives, r.positive_trials) == (
                c.false_positives, c.negative_trials, c.true_positives, c.positive_trials)
    # What was not measured is kept as the knowledge base has it.
    kept = {(r.subject, r.rank) for r in ranked if r.context == "move_arm"}
    assert kept == {(r.subject, r.rank) for r in snapshot.kb.detector_rankings
                    if r.context == "move_arm"}


def test_rankings_out_round_trip_validates_loads_and_decides_by_the_counts(
    tmp_path: Path, snapshot: Snapshot, training: Evaluation
) -> None:
    counts = rk.measure(training)
    ranked = rk.measured_rankings(snapshot.kb, counts, "slipkb evaluate on 42 simulated trials")
    text = rk.rankings_turtle(ranked, measured=counts, namespace="https://slipkb.org/cob3#",
                              about="42 simulated trials")
    folder = copy_with(kb_paths(None), tmp_path / "kb", {DETECTOR_RANKINGS: text.encode()})
    report = check_kb(folder.ontology_dir.parent)
    assert report.problems == ()
    measured = load_snapshot(folder.ontology_dir.parent)
    back = {(r.context, r.subject): r for r in measured.kb.detector_rankings}
    for r in ranked:
        assert back[(r.context, r.subject)].rank == r.rank
        assert back[(r.context, r.subject)].false_positives == r.false_positives
    # The ranked strategy now picks, per motion, the best-ranked detector the task admits.
    for context in counts:
        best_first = rk.order(counts[context])
        admissible = [d for d in best_first
                      if snapshot.decide(context, "carry", None, f"fixed:{d}").detector == d]
        assert measured.decide(context, "carry").detector == admissible[0]
    assert measured.kb_hash != snapshot.kb_hash


def test_training_and_test_sets_never_share_a_seed_or_a_trial() -> None:
    a = [info for info, _ in _trials(1, ("grasp",))]
    b = [info for info, _ in _trials(2, ("grasp",))]
    check_apart(a, b)
    with pytest.raises(SignalError, match="share the trial"):
        check_apart(a, b + a[:1])
    recorded = [TrialInfo("grasp", source="/data/x.bag")]
    with pytest.raises(SignalError, match=r"share the trial /data/x\.bag"):
        check_apart(recorded, recorded)


def test_evaluate_refuses_a_training_seed_equal_to_the_test_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    done = slipkb(capsys, "evaluate", "--trials", "1", "--seed", "3", "--train-seed", "3",
                  "--out", str(tmp_path), "--no-progress")
    assert done.returncode == 2
    assert "share the trial" in done.stderr and "--train-seed" in done.stderr
    assert "Traceback" not in done.stderr


def test_evaluate_writes_rankings_that_a_second_run_reuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, ttl = tmp_path / "first", tmp_path / "measured.ttl"
    first = slipkb(capsys, "evaluate", "--trials", "1", "--seed", "4", "--out", str(out),
                   "--rankings-out", str(ttl), "--no-progress")
    assert first.returncode == 0, first.stderr
    assert "Adaptive against the best fixed detector" in first.stdout
    assert re.search(r"Adaptive: \d+ of 7 rows meet the target", first.stdout)
    assert "knowledge base" in first.stdout and "measured" in first.stdout
    data = json.loads((out / "evaluation.json").read_text())
    assert data["columns"][3:] == [ADAPTIVE, ADAPTIVE_MONITOR, ADAPTIVE_KB, ADAPTIVE_KB_MONITOR]
    assert data["measurement"]["training"]["seed"] == 5
    assert data["rankings"]["measured"] and data["rankings"]["knowledge_base"]
    assert {row["column"] for row in data["comparison"]} == set(data["columns"][3:])
    text = ttl.read_text()
    assert "MEASURED" in text and "slip:falsePositives" in text
    again = slipkb(capsys, "evaluate", "--trials", "1", "--seed", "4", "--out",
                   str(tmp_path / "second"), "--rankings", str(ttl), "--no-progress")
    assert again.returncode == 0, again.stderr
    second = json.loads((tmp_path / "second" / "evaluation.json").read_text())
    assert second["table1_false_positives"] == data["table1_false_positives"]
    assert second["measurement"]["kb_hash"] == data["measurement"]["kb_hash"]
    assert (out / "adaptive_vs_fixed.png").stat().st_size > 10_000


def test_a_rankings_file_that_is_not_turtle_is_refused_where_it_is_wrong(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.ttl"
    bad.write_text("@prefix kb: <https://slipkb.org/cob3#> .\nkb:x a .\n")
    done = slipkb(capsys, "evaluate", "--trials", "1", "--out", str(tmp_path / "o"),
                  "--rankings", str(bad), "--no-progress")
    assert done.returncode == 2
    assert f"{bad}:2" in done.stderr and "Turtle syntax error" in done.stderr
    assert "slipkb-measured-" not in done.stderr  # the user's file, not the scratch copy
    assert "Traceback" not in done.stderr


def test_the_comparison_takes_the_best_admissible_fixed_detector_per_row(
    snapshot: Snapshot, training: Evaluation
) -> None:
    result = Harness(snapshot, task="carry").evaluate(_trials(6))  # type: ignore[arg-type]
    assert result.admissible == ("Tactile", "Force")  # carry's controller takes no event
    rows = compare.compare(result)
    for row in rows:
        fixed = {c: result.counts(row.action, c)[0] for c in result.admissible}
        best = max(fixed.values()) if row.kind == "true positives" else min(fixed.values())
        assert row.best == best and fixed[row.best_column] == best
        limit = (row.count >= compare.TP_SHARE * best if row.kind == "true positives"
                 else row.count <= best + compare.FP_SLACK)
        assert row.met == limit
    text = compare.format_comparison(result)
    assert "best fixed" in text and "rows meet the target" in text
