"""The knowledge-base verbs of the ``slipkb`` command (validate, test, decide, table,
strategies): in this process through ``main``, and once as the installed command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_runner import slipkb
from kb_fixtures import append, copy_kb


def test_decide_json_answers_combined_and_hand_over(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "decide", "--motion", "move_base", "--task", "hand_over", "--json")
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["detector"] == "combined_slip_detector"
    assert data["controller"] == "hand_over_controller"
    assert data["strategy"] == "ranked" and len(data["kb_hash"]) == 12
    losers = [c for c in data["explanation"]["candidates"] if not c["selected"]]
    assert losers and all(c["reason"] for c in losers)


def test_decide_human_output_has_reason_and_candidates(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "decide", "--motion", "hold", "--task", "hand_over", "--sensors",
                 "wrench_sensor")
    assert run.returncode == 0, run.stderr
    assert "detector:   force_slip_detector" in run.stdout
    assert "needs tactile_sensor, which is not available" in run.stdout


def test_unknown_context_lists_the_valid_ones(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "decide", "--motion", "fly", "--task", "hand_over")
    assert run.returncode == 2
    assert "unknown motion context 'fly'; valid: grasp, hold, move_arm, move_base, release" in (
        run.stderr)
    assert "Traceback" not in run.stderr


def test_unknown_strategy_lists_the_valid_ones(capsys: pytest.CaptureFixture[str]) -> None:
    for verb in (["decide", "--motion", "hold", "--task", "pick"], ["table"]):
        run = slipkb(capsys, *verb, "--strategy", "cheapest")
        assert run.returncode == 2
        assert ("unknown strategy 'cheapest'; valid: controller_first, expected_cost, fixed, "
                "ranked") in run.stderr


def test_table_strategies_test_and_validate(capsys: pytest.CaptureFixture[str]) -> None:
    table = slipkb(capsys, "table", "--strategy", "expected_cost")
    assert table.returncode == 0, table.stderr
    assert "80 decisions" in table.stdout
    assert len(table.stdout.splitlines()) == 82
    strategies = slipkb(capsys, "strategies")
    assert [line.split(" ")[0].rstrip(":") for line in strategies.stdout.splitlines()] == [
        "ranked", "expected_cost", "fixed", "controller_first"]
    tests = slipkb(capsys, "test")
    assert tests.returncode == 0, tests.stdout
    assert " 0 failed" in tests.stdout
    validate = slipkb(capsys, "validate", "--no-reasoner")
    assert validate.returncode == 0, validate.stdout
    assert validate.stdout.startswith("OK ")


def test_kb_dir_without_rules_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "ontology").mkdir()
    run = slipkb(capsys, "decide", "--motion", "hold", "--task", "pick", "--kb", str(tmp_path))
    assert run.returncode == 2
    assert "has no rules/ folder" in run.stderr


@pytest.mark.reasoner
def test_validate_with_hermit_reports_owl_consistency(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "validate")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "OWL: consistent (HermiT," in run.stdout


@pytest.mark.parametrize(("cmd", "spec"), [("decide", "fixed:"), ("table", "fixed:Bad-1")])
def test_a_bad_fixed_argument_lists_the_detectors(
    capsys: pytest.CaptureFixture[str], cmd: str, spec: str
) -> None:
    from slipkb.clients.cli import main

    context = ["--motion", "hold", "--task", "place"] if cmd == "decide" else []
    assert main([cmd, *context, "--strategy", spec]) == 2
    err = capsys.readouterr().err
    assert "valid: combined_slip_detector, force_slip_detector, tactile_slip_detector" in err


def test_decide_refuses_kb_together_with_url(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipkb.clients.cli import main

    argv = ["decide", "--motion", "hold", "--task", "place", "--kb", str(tmp_path)]
    assert main([*argv, "--url", "http://127.0.0.1:9"]) == 2
    assert "--kb and --url" in capsys.readouterr().err


def test_the_installed_command_exits_1_and_locates_a_broken_rule(tmp_path: Path) -> None:
    """The one run as a process: the console script, its exit status and its output."""
    kb = copy_kb(tmp_path)
    ranked = kb / "rules" / "ranked.lp"
    append(ranked, "broken(X :- tie(X).\n")
    line = ranked.read_text(encoding="utf-8").splitlines().index("broken(X :- tie(X).") + 1
    command = Path(sys.executable).with_name("slipkb")
    run = subprocess.run([str(command), "validate", "--no-reasoner", "--kb", str(kb)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 1, run.stdout + run.stderr
    assert f"{ranked}:{line}: [asp_syntax]" in run.stdout
    assert "1 problem(s) found" in run.stderr
    assert "Traceback" not in run.stderr
