"""The decision cases of rules/cases.toml, one pytest case each (``slipkb test`` runs the same)."""

from __future__ import annotations

from pathlib import Path

import pytest
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.engine.cases import CASES_FILE, DecisionCase, load_cases, run_case
from slipkb.service.engine.snapshot import Snapshot
from slipkb.service.kb.paths import kb_paths

CASES = load_cases(kb_paths(None).rules_dir / CASES_FILE)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(snapshot: Snapshot, case: DecisionCase) -> None:
    result = run_case(snapshot, case)
    assert result.passed, f"{case.file}:{case.line}: {result.message}"


def test_cases_cover_every_strategy(snapshot: Snapshot) -> None:
    assert {c.strategy.partition(":")[0] for c in CASES} == set(snapshot.strategies)


def test_a_wrong_expectation_fails_with_the_reason(snapshot: Snapshot) -> None:
    case = DecisionCase("wrong", "ranked", "move_base", "carry", None,
                        "combined_slip_detector", "hand_over_controller")
    result = run_case(snapshot, case)
    assert not result.passed
    assert "got tactile_slip_detector + tighten_on_slip_controller" in result.message


def test_malformed_case_is_reported_with_file_line_and_name(tmp_path: Path) -> None:
    path = tmp_path / CASES_FILE
    path.write_text(
        '[[case]]\nname = "ok_case"\nmotion = "hold"\ntask = "pick"\n'
        'detector = "none"\ncontroller = "none"\n\n'
        '[[case]]\nname = "broken_case"\nmotion = "hold"\ndetector = "none"\n'
        'controller = "none"\ncolour = "red"\n',
        encoding="utf-8",
    )
    with pytest.raises(KnowledgeBaseError) as info:
        load_cases(path)
    messages = [str(p) for p in info.value.problems]
    assert any(f"{path}:9:" in m and "missing task" in m for m in messages), messages
    assert any("unknown keys colour" in m for m in messages), messages


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ('[case]\nname = "a"\nmotion = "hold"\n', 1),
        ('# one case\ncase = "hold"\n', 2),
    ],
)
def test_cases_without_case_tables_are_refused_not_passed(
    tmp_path: Path, text: str, line: int
) -> None:
    path = tmp_path / "cases.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(KnowledgeBaseError) as caught:
        load_cases(path)
    (problem,) = caught.value.problems
    assert problem.check == "cases"
    assert "[[case]]" in problem.message
    assert (problem.file, problem.line) == (str(path), line)
