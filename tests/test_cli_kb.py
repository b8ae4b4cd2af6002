"""The knowledge-base verbs of the real ``slipkb`` command, run as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def slipkb(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "slipkb.clients", *args],
        capture_output=True, text=True, timeout=120, check=False,
    )


def test_decide_json_answers_combined_and_hand_over() -> None:
    run = slipkb("decide", "--motion", "move_base", "--task", "hand_over", "--json")
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["detector"] == "combined_slip_detector"
    assert data["controller"] == "hand_over_controller"
    assert data["strategy"] == "ranked" and len(data["kb_hash"]) == 12
    losers = [c for c in data["explanation"]["candidates"] if not c["selected"]]
    assert losers and all(c["reason"] for c in losers)


def test_decide_human_output_has_reason_and_candidates() -> None:
    run = slipkb("decide", "--motion", "hold", "--task", "hand_over", "--sensors", "wrench_sensor")
    assert run.returncode == 0, run.stderr
    assert "detector:   force_slip_detector" in run.stdout
    assert "needs tactile_sensor, which is not available" in run.stdout


def test_unknown_context_lists_the_valid_ones() -> None:
    run = slipkb("decide", "--motion", "fly", "--task", "hand_over")
    assert run.returncode == 2
    assert "unknown motion context 'fly'; valid: grasp, hold, move_arm, move_base, release" in (
        run.stderr)
    assert "Traceback" not in run.stderr


def test_unknown_strategy_lists_the_valid_ones() -> None:
    for verb in (["decide", "--motion", "hold", "--task", "pick"], ["table"]):
        run = slipkb(*verb, "--strategy", "cheapest")
        assert run.returncode == 2
        assert "unknown strategy 'cheapest'; valid: expected_cost, fixed, ranked" in run.stderr


def test_table_strategies_test_and_validate() -> None:
    table = slipkb("table", "--strategy", "expected_cost")
    assert table.returncode == 0, table.stderr
    assert "80 decisions" in table.stdout
    assert len(table.stdout.splitlines()) == 82
    strategies = slipkb("strategies")
    assert [line.split(" ")[0].rstrip(":") for line in strategies.stdout.splitlines()] == [
        "ranked", "expected_cost", "fixed"]
    tests = slipkb("test")
    assert tests.returncode == 0, tests.stdout
    assert " 0 failed" in tests.stdout
    validate = slipkb("validate", "--no-reasoner")
    assert validate.returncode == 0, validate.stdout
    assert validate.stdout.startswith("OK ")


def test_kb_dir_without_rules_is_a_clear_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "ontology").mkdir()
    run = slipkb("decide", "--motion", "hold", "--task", "pick", "--kb", str(tmp_path))
    assert run.returncode == 2
    assert "has no rules/ folder" in run.stderr


@pytest.mark.reasoner
def test_validate_with_hermit_reports_owl_consistency() -> None:
    run = slipkb("validate")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "OWL: consistent (HermiT," in run.stdout
