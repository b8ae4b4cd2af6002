"""The evaluation harness: Tables 1-2 with the adaptive column, files, and bags = memory."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib.image
import pytest
from cli_runner import slipkb
from slipkb.detectors.evaluation.evaluate import (
    COLUMNS,
    TABLE1_ACTIONS,
    TABLE2_ACTIONS,
    Evaluation,
    Harness,
    TrialInfo,
    format_tables,
)
from slipkb.detectors.sim.simulator import simulate_trial, trial_specs
from slipkb.service.engine.snapshot import Snapshot


def _run(snapshot: Snapshot, trials: int = 1, actions: tuple[str, ...] | None = None,
         **harness: object) -> Evaluation:
    specs = trial_specs(trials, 3) if actions is None else trial_specs(trials, 3, actions=actions)
    h = Harness(snapshot, **harness)  # type: ignore[arg-type]
    return h.evaluate(
        (TrialInfo(s.action, s.object, s.grasp, s.trial, s.name), simulate_trial(s))
        for s in specs
    )


def test_one_trial_per_cell_gives_both_tables_with_the_adaptive_column(snapshot: Snapshot
                                                                       ) -> None:
    result = _run(snapshot)
    assert len(result.trials) == 42
    table1 = result.table(TABLE1_ACTIONS)
    table2 = result.table(TABLE2_ACTIONS)
    assert [r["action"] for r in table1] == ["grasp", "move_base", "release", "rotate_ccw",
                                             "rotate_cw"]
    assert [r["action"] for r in table2] == ["slip_down", "slip_up"]
    for row in table1 + table2:
        assert set(row) == {"action", *result.columns}
        for column in result.columns:
            fired, n = row[column]  # type: ignore[misc]
            assert n == 6 and 0 <= fired <= n
    text = format_tables(result)
    assert "False positives" in text and "True positives" in text and "Adaptive" in text
    assert "rotate counter-clockwise" in text and "slip downwards" in text
    # The confusion matrix counts every joint sample once.
    assert result.confusion().sum() == sum(r.confusion.sum() for r in result.trials) > 0


@pytest.mark.parametrize("detector, column", [("force_slip_detector", "Force"),
                                              ("tactile_slip_detector", "Tactile")])
def test_a_fixed_strategy_makes_adaptive_equal_that_detector(snapshot: Snapshot, detector: str,
                                                             column: str) -> None:
    result = _run(snapshot, actions=("move_base", "slip_down", "grasp"),
                  strategy=f"fixed:{detector}")
    assert set(result.decisions.values()) == {detector}
    for r in result.trials:
        assert r.fired["Adaptive"] == r.fired[column], r.info
        assert r.adaptive_detectors == (detector,)  # activated once, never switched


def test_adaptive_follows_the_monitored_context(snapshot: Snapshot) -> None:
    result = _run(snapshot, actions=("move_base",))
    selected_on_base = result.decisions["move_base"]
    selected_on_hold = result.decisions["hold"]
    assert selected_on_base != selected_on_hold  # otherwise this test shows nothing
    for r in result.trials:
        # The base moves: the monitor reports move_base and its detector is activated.
        assert selected_on_base in r.adaptive_detectors
        assert r.adaptive_detectors[0] == selected_on_hold


def test_motion_monitor_recognises_the_base_moving(snapshot: Snapshot) -> None:
    result = _run(snapshot, actions=("move_base", "rotate_cw"))
    matrix = result.confusion()
    i = {c: k for k, c in enumerate(result.contexts)}
    assert matrix[i["move_base"], i["move_base"]] > matrix[i["move_base"]].sum() / 2
    assert matrix[i["hold"], i["hold"]] > 0.95 * matrix[i["hold"]].sum()


@pytest.mark.e2e
def test_simulate_then_evaluate_bags_equals_in_memory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bags, mem_out, bag_out = tmp_path / "bags", tmp_path / "mem", tmp_path / "fromBags"
    done = slipkb(capsys, "simulate", "--out", str(bags), "--trials", "1", "--seed", "4")
    assert done.returncode == 0, done.stderr
    manifest = json.loads((bags / "manifest.json").read_text())
    assert len(manifest["files"]) == 42 and manifest["simulated"] is True
    entry = manifest["files"][0]
    assert {"file", "action", "object", "grasp", "trial", "seed"} <= set(entry)
    assert (bags / entry["file"]).is_file()

    mem = slipkb(capsys, "evaluate", "--trials", "1", "--seed", "4", "--out", str(mem_out),
                 "--no-progress")
    assert mem.returncode == 0, mem.stderr
    assert "Table 1" in mem.stdout and "Adaptive" in mem.stdout and "SIMULATED" in mem.stdout
    rec = slipkb(capsys, "evaluate", "--recordings", str(bags), "--train-seed", "5", "--out",
                 str(bag_out), "--no-progress")
    assert rec.returncode == 0, rec.stderr

    a = json.loads((mem_out / "evaluation.json").read_text())
    b = json.loads((bag_out / "evaluation.json").read_text())
    for key in ("table1_false_positives", "table2_true_positives", "motion_confusion"):
        assert a[key] == b[key], key
    assert [t["fired"] for t in a["per_trial"]] == [t["fired"] for t in b["per_trial"]]

    for out in (mem_out, bag_out):
        with (out / "table1_false_positives.csv").open() as fh:
            rows = list(csv.reader(fh))
        assert rows[0][:8] == ["action", *COLUMNS]
        assert [r[0] for r in rows[1:]] == list(TABLE1_ACTIONS)
        with (out / "table2_true_positives.csv").open() as fh:
            assert [r[0] for r in list(csv.reader(fh))[1:]] == list(TABLE2_ACTIONS)
        for png in ("fig1_slip_down.png", "counts_per_action.png", "motion_confusion.png"):
            image = matplotlib.image.imread(out / png)
            assert image.shape[0] > 100 and image.shape[1] > 100


def test_evaluate_reports_a_missing_folder_clearly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    done = slipkb(capsys, "evaluate", "--recordings", str(tmp_path / "nothing"), "--out",
                  str(tmp_path))
    assert done.returncode == 2
    assert "nothing" in done.stderr and "no such folder" in done.stderr
    assert "Traceback" not in done.stderr


def test_evaluate_reports_an_unknown_task_with_the_valid_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    done = slipkb(capsys, "evaluate", "--trials", "1", "--task", "juggle", "--out", str(tmp_path))
    assert done.returncode == 2
    assert "juggle" in done.stderr and "carry" in done.stderr
    assert "Traceback" not in done.stderr


def test_bags_without_a_manifest_take_the_action_from_their_labels(tmp_path: Path,
                                                                   snapshot: Snapshot) -> None:
    from slipkb.clients.cli.evaluate import _read_trials, _recorded_trials
    from slipkb.detectors.io.recordings import write_bag

    specs = trial_specs(1, 9, actions=("slip_up", "move_base"), objects=("paper_cup",),
                        grasps=("two_finger",))
    for spec in specs:
        write_bag(tmp_path / f"{spec.name}.bag", simulate_trial(spec))
    entries, manifest = _recorded_trials(tmp_path)
    assert manifest == {} and len(entries) == 2
    result = Harness(snapshot).evaluate(_read_trials(entries))
    assert sorted(r.info.action for r in result.trials) == ["move_base", "slip_up"]
    assert {r.info.object for r in result.trials} == {"unknown"}
    assert result.breakdown("object")["slip_up"]["unknown"]["Force"] == [
        int(next(r for r in result.trials if r.info.action == "slip_up").fired["Force"]), 1
    ]


def test_a_manifest_that_contradicts_the_labels_is_refused(tmp_path: Path) -> None:
    from slipkb.clients.cli.evaluate import _read_trials, _recorded_trials
    from slipkb.detectors.io.recordings import write_bag
    from slipkb.ontology.errors import RecordingError

    spec = trial_specs(1, 2, actions=("grasp",), objects=("paper_cup",), grasps=("two_finger",))[0]
    write_bag(tmp_path / "a.bag", simulate_trial(spec))
    entry = {**spec.to_json(), "file": "a.bag", "action": "slip_up"}
    (tmp_path / "manifest.json").write_text(json.dumps({"files": [entry]}))
    entries, _ = _recorded_trials(tmp_path)
    with pytest.raises(RecordingError, match=r"a\.bag.*manifest says action 'slip_up'.*'grasp'"):
        list(_read_trials(entries))
    (tmp_path / "manifest.json").write_text(json.dumps({"files": [{"file": "a.bag"}]}))
    with pytest.raises(RecordingError, match=r"manifest\.json.*KeyError"):
        _recorded_trials(tmp_path)
