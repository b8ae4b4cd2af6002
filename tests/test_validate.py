"""``validate`` on the shipped knowledge base and on broken copies: each mistake found and
located."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_runner import slipkb
from kb_fixtures import append, copy_kb, edit
from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.service.engine.validate import check_kb, validate
from slipkb.service.kb.paths import content_hash, kb_paths

ABOX = "care_o_bot3.ttl"
RANKINGS = "detector_rankings.ttl"  # the detector rankings per motion context


def line_of(path: Path, text: str) -> int:
    """1-based line where ``text`` starts in ``path``."""
    content = path.read_text(encoding="utf-8")
    index = content.index(text)
    return content.count("\n", 0, index) + 1


def problems_of(kb: Path, check: str) -> list[Problem]:
    found = validate(kb, reasoner=False)
    assert found, "the broken knowledge base passed validation"
    return [p for p in found if p.check == check]


@pytest.fixture
def kb(tmp_path: Path) -> Path:
    return copy_kb(tmp_path)


def test_shipped_knowledge_base_is_valid(kb: Path) -> None:
    assert validate(kb, reasoner=False) == []


def test_turtle_syntax_error_has_file_and_line(kb: Path) -> None:
    abox = kb / "ontology" / ABOX
    edit(abox, "cob:hold a slip:MotionContext ;", "cob:hold a slip:MotionContext ;; ] ;")
    found = problems_of(kb, "turtle")
    assert len(found) == 1
    assert found[0].file == str(abox)
    assert found[0].line == line_of(abox, "cob:hold a slip:MotionContext")
    with pytest.raises(KnowledgeBaseError):
        load_snapshot(kb)


def test_wrench_port_feeding_pressure_matrix_port(kb: Path) -> None:
    abox = kb / "ontology" / ABOX
    # the combined detector's tactile connection now starts at the wrench sensor
    edit(abox,
         "          slip:fromComponent cob:tactile_sensor ; slip:fromPort cob:tactile_sensor_out ;",
         "          slip:fromComponent cob:wrench_sensor ; slip:fromPort cob:wrench_sensor_out ;")
    found = problems_of(kb, "port_type")
    assert found, validate(kb, reasoner=False)
    assert any("(wrench)" in p.message and "(pressure_matrix)" in p.message for p in found)
    assert all(p.file == str(abox) for p in found)
    assert found[0].line == line_of(abox, "cob:combined_slip_detector a slip:SlipDetector")


def test_ranking_for_unknown_context(kb: Path) -> None:
    rankings = kb / "ontology" / RANKINGS
    edit(rankings, "slip:forContext cob:move_arm ;", "slip:forContext cob:juggle ;")
    found = problems_of(kb, "unknown_context")
    assert len(found) == 1
    assert "juggle" in found[0].message
    assert "valid: grasp, hold, move_arm, move_base, release" in found[0].message
    assert (found[0].file, found[0].line) == (
        str(rankings), line_of(rankings, "cob:ranking_combined_slip_detector_move_arm a"))


def test_a_motion_nothing_is_ranked_for_is_one_located_root_cause(kb: Path) -> None:
    """Every move_arm ranking removed: one message at move_arm's line, not one per strategy
    and (move_arm, task) pair."""
    abox, rankings = kb / "ontology" / ABOX, kb / "ontology" / RANKINGS
    text = rankings.read_text(encoding="utf-8")
    # move_arm's rankings come last in the file.
    rankings.write_text(text[: text.index("cob:ranking_combined_slip_detector_move_arm a")],
                        encoding="utf-8")
    found = problems_of(kb, "coverage")
    assert [p.message for p in found] == [
        "no detector is ranked for motion context move_arm, so no strategy can select a "
        "detector for it in any task context; rank a detector for it (a slip:ContextRanking "
        "with slip:forContext move_arm)"
    ]
    assert (found[0].file, found[0].line) == (
        str(abox), line_of(abox, "cob:move_arm a slip:MotionContext"))


def test_duplicate_ranks(kb: Path) -> None:
    rankings = kb / "ontology" / RANKINGS
    edit(rankings, "slip:forContext cob:grasp ;\n    slip:rank 2 ;",
         "slip:forContext cob:grasp ;\n    slip:rank 1 ;")
    found = problems_of(kb, "duplicate_rank")
    assert len(found) == 1
    assert "combined_slip_detector and force_slip_detector both have rank 1 for grasp" in (
        found[0].message)
    assert (found[0].file, found[0].line) == (
        str(rankings), line_of(rankings, "cob:ranking_force_slip_detector_grasp a"))


def test_cycle_in_a_graph(kb: Path) -> None:
    abox = kb / "ontology" / ABOX
    edit(abox,
         "          slip:toComponent cob:slip_fusion ; slip:toPort cob:slip_fusion_tactile_in ] ;",
         "          slip:toComponent cob:slip_fusion ; slip:toPort cob:slip_fusion_tactile_in ] ,\n"
         "        [ a slip:Connection ;\n"
         "          slip:fromComponent cob:slip_fusion ; slip:fromPort cob:slip_fusion_out ;\n"
         "          slip:toComponent cob:tactile_flow ; slip:toPort cob:tactile_flow_in ] ;")
    found = problems_of(kb, "cycle")
    assert found
    assert all(p.subject == "combined_slip_detector" for p in found)
    assert found[0].line == line_of(abox, "cob:combined_slip_detector a slip:SlipDetector")


def test_asp_syntax_error_in_a_strategy_has_file_and_line(
    kb: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ranked = kb / "rules" / "ranked.lp"
    append(ranked, "broken(X :- tie(X).\n")
    found = problems_of(kb, "asp_syntax")
    assert len(found) == 1
    assert (found[0].file, found[0].line) == (str(ranked), line_of(ranked, "broken(X"))
    assert "syntax error" in found[0].message
    run = slipkb(capsys, "validate", "--no-reasoner", "--kb", str(kb))
    assert run.returncode == 1
    assert f"{ranked}:{found[0].line}: [asp_syntax]" in run.stdout
    assert "Traceback" not in run.stderr


def test_script_block_is_refused(kb: Path) -> None:
    fixed = kb / "rules" / "fixed.lp"
    append(fixed, "#script (python)\nimport os\nos.system('touch /tmp/slipkb_pwned')\n#end.\n")
    found = problems_of(kb, "asp_script")
    assert [(p.file, p.line) for p in found] == [(str(fixed), line_of(fixed, "#script"))]
    with pytest.raises(KnowledgeBaseError):
        load_snapshot(kb)


def test_include_of_etc_is_refused(kb: Path) -> None:
    ranked = kb / "rules" / "ranked.lp"
    append(ranked, '#include "/etc/passwd".\n')
    found = problems_of(kb, "asp_include")
    assert len(found) == 1
    assert (found[0].file, found[0].line) == (str(ranked), line_of(ranked, '#include "/etc'))


def test_missing_strategy_file_is_reported(kb: Path) -> None:
    (kb / "rules" / "fixed.lp").unlink()
    found = problems_of(kb, "strategies")  # at its entry in strategies.toml
    assert len(found) == 1
    assert "strategy fixed names file fixed.lp, which is not in the rules folder" in (
        found[0].message)
    assert found[0].file == str(kb / "rules" / "strategies.toml") and found[0].line


def test_a_folder_named_like_a_turtle_file_does_not_crash_validate(kb: Path) -> None:
    before = content_hash(kb_paths(kb))
    (kb / "ontology" / "drafts.ttl").mkdir()
    (kb / "rules" / "old.lp").mkdir()
    assert content_hash(kb_paths(kb)) == before  # folders are not part of the knowledge base
    report = check_kb(kb)
    assert report.problems == ()  # a folder is walked as a folder, not read as a file
