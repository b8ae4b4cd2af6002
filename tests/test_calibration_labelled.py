"""Calibration from labelled data: the sweep, the recommendation, its plot and its KB file."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_runner import slipkb
from slipkb.clients.cli.detect import load_kb
from slipkb.detectors.algorithms import batch
from slipkb.detectors.calibration.sweep import (
    NO_SLIP,
    SLIP,
    LabelledCalibration,
    Target,
    calibrate_labelled,
)
from slipkb.detectors.io.csvfile import Window
from slipkb.detectors.sim.simulator import ACTIONS, SLIP_ACTIONS, simulate_trial, trial_specs
from slipkb.ontology.errors import ParameterError
from uci_windows import uci_file, uci_to_csv

SLIPS = list(SLIP_ACTIONS)
NO_SLIPS = [a for a in ACTIONS if a not in SLIP_ACTIONS]
#: The failure classes of each UCI file (README of the data).
UCI_FAILURES = {"lp1.data": "collision,fr_collision,obstruction",
                "lp4.data": "collision,obstruction"}


def simulated(seed: int, trials: int) -> list[Window]:
    return [Window(None, None, simulate_trial(s)) for s in trial_specs(trials, seed)]


@pytest.fixture(scope="module")
def training() -> list[Window]:
    """The default experiment (7 actions x 3 objects x 2 grasps x 10 trials), seed 0."""
    return simulated(0, 10)


@pytest.fixture(scope="module")
def held_out() -> list[Window]:
    """The same experiment, independently seeded (seed 1)."""
    return simulated(1, 10)


def rates_at(detector: str, threshold: float, windows: list[Window]) -> tuple[float, float]:
    """(fraction of no-slip action segments, fraction of slip segments) in which the detector
    run at ``threshold`` is in a slip state: the evaluation's rule, computed here directly."""
    params = batch.with_thresholds(batch.parameters(detector, load_kb(None)), threshold=threshold)
    fired = {SLIP: [], NO_SLIP: []}  # type: dict[str, list[bool]]
    for w in windows:
        rec = w.recording
        assert rec.labels is not None
        trace = batch.run(detector, rec, params)
        for i, name in enumerate(rec.labels.names):
            if name not in ACTIONS:
                continue
            start = rec.labels.t[i]
            end = rec.labels.t[i + 1] if i + 1 < len(rec.labels.t) else math.inf
            inside = (trace.t >= start) & (trace.t < end)
            fired[SLIP if name in SLIPS else NO_SLIP].append(bool(trace.states[inside].any()))
    return float(np.mean(fired[NO_SLIP])), float(np.mean(fired[SLIP]))


@pytest.mark.parametrize(("detector", "target"), [("force", "0.1"), ("tactile", "0.05")])
def test_the_recommendation_meets_the_target_on_an_independent_set(
    training: list[Window], held_out: list[Window], detector: str, target: str
) -> None:
    params = batch.parameters(detector, load_kb(None))
    result = calibrate_labelled(detector, training, params, slip_labels=SLIPS,
                                no_slip_labels=NO_SLIPS, target=Target.parse(target))
    rate = float(target)
    # On the data it came from: the sweep's own figures, and a re-run of the detector agree.
    assert result.rate(result.chosen) <= rate
    fa_train, caught_train = rates_at(detector, result.recommended, training)
    assert fa_train == pytest.approx(result.chosen.alarmed_segments / result.no_slips)
    assert caught_train == pytest.approx(result.chosen.slips_caught / result.slips)
    assert caught_train > 0.15
    # Not at the edge of the no-slip data: at least the guard above it.
    assert result.margin_below is not None and result.margin_below >= 1.25
    # On a second, independently seeded set.
    fa_new, caught_new = rates_at(detector, result.recommended, held_out)
    assert fa_new <= rate, (result.recommended, fa_new)
    assert caught_new > 0.15


def test_per_minute_targets_count_events_in_no_slip_time(training: list[Window]) -> None:
    params = batch.parameters("force", load_kb(None))
    result = calibrate_labelled("force", training[::5], params, slip_labels=SLIPS,
                                no_slip_labels=NO_SLIPS, target=Target.parse("3/min"))
    assert result.target == Target(3.0, "per_minute")
    assert result.no_slip_minutes > 0
    assert result.chosen.false_alarms / result.no_slip_minutes <= 3.0
    # The shipped 1.5 N alarms on most no-slip segments of this simulation.
    assert result.at_shipped is not None
    assert result.at_shipped.false_alarms / result.no_slip_minutes > 3.0
    assert result.recommended > result.shipped


def test_only_no_slip_data_keeps_the_noise_floor_rule_and_says_so(
    training: list[Window],
) -> None:
    params = batch.parameters("tactile", load_kb(None))
    result = calibrate_labelled("tactile", training[:30], params, slip_labels=[],
                                no_slip_labels=["grasp"], target=Target.parse("0"))
    assert result.rule.startswith("only no-slip data: the noise-floor rule")
    floor = max(s.peak for s in result.segments)
    assert result.recommended >= floor * 10.0
    assert result.chosen.alarmed_segments == 0


@pytest.mark.parametrize(
    ("text", "expected"),
    [("0.05", Target(0.05, "fraction")), ("5%", Target(0.05, "fraction")),
     ("0", Target(0.0, "fraction")), ("2/min", Target(2.0, "per_minute"))],
)
def test_targets_parse(text: str, expected: Target) -> None:
    assert Target.parse(text) == expected


@pytest.mark.parametrize("text", ["", "abc", "-1", "1.5", "nan", "2/h", "inf/min"])
def test_bad_targets_say_what_is_valid(text: str) -> None:
    with pytest.raises(ParameterError, match=r"fraction|at most 1"):
        Target.parse(text)


def test_label_mistakes_are_refused_with_the_datas_labels(training: list[Window]) -> None:
    params = batch.parameters("force", load_kb(None))
    some = training[:20]
    with pytest.raises(ParameterError, match=r"\['slipdown'\] do not occur in the data; its "
                       r"labels are: grasp, hold"):
        calibrate_labelled("force", some, params, slip_labels=["slipdown"],
                           no_slip_labels=["grasp"], target=Target.parse("0"))
    with pytest.raises(ParameterError, match=r"given as slip and as no-slip"):
        calibrate_labelled("force", some, params, slip_labels=["grasp"],
                           no_slip_labels=["grasp"], target=Target.parse("0"))
    combined = batch.parameters("combined", load_kb(None))
    with pytest.raises(ParameterError, match=r"sweeps one threshold"):
        calibrate_labelled("combined", some, combined, slip_labels=[], no_slip_labels=["grasp"],
                           target=Target.parse("0"))


# --- the command: output, plot, knowledge-base file ---------------------------------------------


def sim_csv(tmp_path: Path, windows: list[Window]) -> Path:
    """Simulated trials as one windowed CSV file (the layout of docs/recordings.md)."""
    from slipkb.detectors.io.csvfile import write_csv

    rows, header = [], ""
    for i, w in enumerate(windows):
        single = tmp_path / "one.csv"
        write_csv(w.recording, single)
        lines = single.read_text().splitlines()
        header = "window," + lines[0]
        rows += [f"trial{i},{line}" for line in lines[1:]]
    path = tmp_path / "trials.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def calibrate_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    done = slipkb(capsys, "calibrate", *argv, "--json")
    assert done.returncode == 0, done.stderr
    out: dict[str, Any] = json.loads(done.stdout)
    return out


def test_the_command_plots_and_writes_a_knowledge_base_that_validates_and_loads(
    training: list[Window], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = sim_csv(tmp_path, training[::10])
    png, kb_dir = tmp_path / "tradeoff.png", tmp_path / "robot_kb"
    argv = ("--csv", str(path), "--detector", "force", "--slip-labels", ",".join(SLIPS),
            "--no-slip-labels", ",".join(NO_SLIPS), "--target-false-alarms", "10%")
    out = calibrate_json(capsys, *argv, "--plot", str(png), "--write-kb", str(kb_dir))
    floor = out["floors"][0]
    assert floor["parameter"] == "threshold" and floor["recommended"] > 0
    assert floor["false_alarm_fraction"] <= 0.1
    assert out["target"] == {"rate": 0.1, "unit": "fraction"} and out["labelled"] is True
    assert len(out["sweep"]) > 3 and out["segments"]["ignored_labels"] == {"hold": 84}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    # The knowledge base: validates as `slipkb validate` checks it, and loads the value.
    assert out["kb_written"] == str(kb_dir / "ontology" / "calibration_force_slip_detector.ttl")
    done = slipkb(capsys, "validate", "--kb", str(kb_dir))
    assert done.returncode == 0, done.stdout + done.stderr
    kb = load_kb(kb_dir)
    assert kb.detector("force_slip_detector").parameters["threshold"] == floor["recommended"]
    provenance = Path(out["kb_written"]).read_text()
    assert str(path) in provenance and "figures: caught" in provenance
    assert "target: 0.1 of no-slip segments alarmed" in provenance
    # The robot file keeps its comments: only the value's line changed.
    shipped = (Path(__file__).parents[1] / "ontology" / "care_o_bot3.ttl").read_text()
    written = (kb_dir / "ontology" / "care_o_bot3.ttl").read_text()
    changed = [a for a, b in zip(shipped.splitlines(), written.splitlines(), strict=True)
               if a != b]
    assert changed == ['        [ a slip:Parameter ; slip:parameterName "threshold" ; '
                       'slip:value 1.5 ] ,']
    # Never into an existing knowledge base.
    done = slipkb(capsys, "calibrate", *argv, "--write-kb", str(kb_dir))
    assert done.returncode == 2 and "not an empty folder" in done.stderr
    # The text form says the figures and the rule.
    done = slipkb(capsys, "calibrate", *argv)
    assert done.returncode == 0, done.stderr
    assert f"recommended threshold {floor['recommended']:g} for 0.1 of no-slip" in done.stdout
    assert "shipped 1.5:" in done.stdout and "rule: labelled:" in done.stdout


def test_several_unlabelled_windows_are_refused_with_what_to_do(
    tmp_path: Path, training: list[Window], capsys: pytest.CaptureFixture[str]
) -> None:
    path = sim_csv(tmp_path, training[:3])
    done = slipkb(capsys, "calibrate", "--csv", str(path), "--detector", "force")
    assert done.returncode == 2 and "--slip-labels and --no-slip-labels" in done.stderr


@pytest.mark.real_data
@pytest.mark.parametrize("name", ["lp1.data", "lp4.data"])
def test_uci_windows_calibrate_from_labels_where_the_floor_rule_goes_deaf(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / f"{name}.csv"
    labels = uci_to_csv(uci_file(name), path)
    common = ("--csv", str(path), "--detector", "force", "--tare-samples", "0")
    floor_rule = calibrate_json(capsys, *common, "--no-slip-labels", "normal")
    assert floor_rule["rule"].startswith("only no-slip data")
    labelled = calibrate_json(capsys, *common, "--slip-labels", UCI_FAILURES[name],
                              "--no-slip-labels", "normal", "--target-false-alarms", "0.05")
    failures = sum(1 for v in labels.values() if v != "normal")
    assert labelled["segments"] == {"slip": failures, "no_slip": len(labels) - failures,
                                    "unscored": 0, "ignored_labels": {}}
    chosen = labelled["floors"][0]
    assert chosen["false_alarm_fraction"] <= 0.05
    # The floor rule (10x the largest normal window) catches far fewer failures than the
    # threshold chosen from the labels.
    rule_threshold = floor_rule["floors"][0]["recommended"]
    at_rule = max((p for p in labelled["sweep"] if p["threshold"] >= rule_threshold),
                  key=lambda p: p["slips_caught"], default={"slips_caught": 0})
    assert chosen["slips_caught"] > 2 * at_rule["slips_caught"]
    assert chosen["slips_caught_fraction"] > 0.6
    # The windows' own check: detect at the recommendation alarms on at most 5% of normals.
    done = slipkb(capsys, "detect", *common, "--threshold", str(chosen["recommended"]), "--json")
    out = json.loads(done.stdout)
    alarmed = {e["window"] for e in out["events"]}
    normals = [w for w, label in labels.items() if label == "normal"]
    assert sum(w in alarmed for w in normals) <= 0.05 * len(normals)


def test_sweep_result_json_is_complete(training: list[Window]) -> None:
    params = batch.parameters("force", load_kb(None))
    result: LabelledCalibration = calibrate_labelled(
        "force", training[::5], params, slip_labels=SLIPS, no_slip_labels=NO_SLIPS,
        target=Target.parse("0.1"))
    out = result.to_json()
    assert out["floors"][0]["recommended"] == result.recommended
    assert [p["threshold"] for p in out["sweep"]] == sorted(p["threshold"] for p in out["sweep"])
    json.dumps(out)  # plain JSON
