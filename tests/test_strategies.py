"""Strategies as data: ``rules/strategies.toml`` read and checked, every declared strategy
checked against ``rules/interface.lp``, explanations in each strategy's own words, and a
strategy added with an ``.lp`` file and a table (``controller_first``), listed, swapped at run
time through the real service and explained in its words."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_runner import slipkb
from kb_fixtures import append, copy_kb, edit
from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.engine.strategies import STRATEGIES_FILE, packaged_strategies, read_strategies
from slipkb.service.engine.validate import check_kb

RANKED_ENTRY = 'name = "ranked"\nfile = "ranked.lp"'


def line_of(path: Path, text: str) -> int:
    content = path.read_text(encoding="utf-8")
    return content.count("\n", 0, content.index(text)) + 1


def toml_problems(kb: Path) -> list[Problem]:
    with pytest.raises(KnowledgeBaseError) as caught:
        read_strategies(kb / "rules")
    return list(caught.value.problems)


def problems(kb: Path, check: str | None = None) -> list[Problem]:
    found = check_kb(kb, strategies=None).problems
    assert found, "the broken knowledge base passed its checks"
    return [p for p in found if check is None or p.check == check]


@pytest.fixture
def kb(tmp_path: Path) -> Path:
    return copy_kb(tmp_path)


# --- the file ------------------------------------------------------------------------------------


def test_packaged_strategies_are_declared_in_order_with_their_words() -> None:
    catalog = packaged_strategies()
    assert catalog.names == ("ranked", "expected_cost", "fixed", "controller_first")
    assert catalog.default == "ranked"
    fixed = catalog.get("fixed")
    assert fixed.parameter is not None and fixed.parameter.const == "fixed_detector"
    assert catalog.get("expected_cost").needs_counts
    assert catalog.get("expected_cost").arguments == ("--opt-strategy=usc", "--opt-mode=opt")
    assert "unmeasured" in catalog.get("expected_cost").wording.reasons
    assert "not_fed" in catalog.get("controller_first").wording.reasons
    assert "not_fed" not in catalog.get("ranked").wording.reasons


def test_missing_field_is_located_at_its_entry(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    edit(path, 'winner = "{detector} is the configured detector"\n', "")
    [found] = toml_problems(kb)
    assert found.file == str(path)
    assert found.line == line_of(path, 'name = "fixed"') - 1  # its [[strategy]] line
    assert "strategy fixed: missing field 'winner'" in found.message
    assert "required: name, file, description, score, complete, winner" in found.message


def test_wrong_type_unknown_field_and_bad_template_are_located(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    edit(path, 'complete = false', 'complete = "no"\ncolour = "red"')
    edit(path, '(rank {score} for {motion}) is the best-ranked admissible detector whose',
         '(rank {rank} for {motion}) is the best-ranked admissible detector whose')
    found = {p.message.split(":")[1].strip(): p for p in toml_problems(kb)}
    complete = next(p for p in found.values() if "'complete' must be true or false" in p.message)
    assert complete.line == line_of(path, 'complete = "no"')
    colour = next(p for p in found.values() if "unknown field 'colour'" in p.message)
    assert colour.line == line_of(path, 'colour = "red"')
    assert "valid: name, file" in colour.message
    then = next(p for p in found.values() if "{rank}" in p.message)
    assert then.line == line_of(path, "(rank {rank} for {motion})")
    assert "strategy controller_first: then uses {rank}; valid fields:" in then.message


def test_bad_parameter_kind_and_undeclared_default(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    edit(path, 'kind = "detector" }', 'kind = "sensor" }')
    edit(path, 'default = "ranked"', 'default = "best"')
    found = toml_problems(kb)
    [parameter] = [p for p in found if "parameter" in p.message]
    assert parameter.line == line_of(path, "parameter = {")
    assert "kind = 'detector' | 'controller'" in parameter.message
    edit(path, 'kind = "sensor" }', 'kind = "detector" }')
    [default] = toml_problems(kb)
    assert default.line == 1 + line_of(path, 'default = "best"') - 1
    assert "default strategy 'best' is not declared (declared: ranked, expected_cost" in (
        default.message)


def test_not_toml_and_missing_file(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    append(path, "\n[[strategy]\n")
    [found] = toml_problems(kb)
    assert found.file == str(path) and found.line is not None
    assert "not valid TOML" in found.message
    path.unlink()
    [missing] = toml_problems(kb)
    assert "no strategies.toml in the rules folder" in missing.message
    with pytest.raises(KnowledgeBaseError, match=r"no strategies\.toml"):
        load_snapshot(kb, cache=False)


# --- the interface ------------------------------------------------------------------------------


def declare(kb: Path, name: str, body: str, *, complete: bool = False) -> Path:
    """Add ``rules/NAME.lp`` and its entry; returns the .lp file."""
    lp = kb / "rules" / f"{name}.lp"
    lp.write_text(body, encoding="utf-8")
    append(kb / "rules" / STRATEGIES_FILE, f'''
[[strategy]]
name = "{name}"
file = "{name}.lp"
description = "a test strategy"
score = "rank"
complete = {str(complete).lower()}
winner = "{{detector}} wins"
''')
    return lp


RANKED_LIKE = '''#include "admissible.lp".
best_rank(Id,R) :- admissible(Id,_,_), R = #min{ R1 : admissible(Id,_,R1) }.
tie(Id,D) :- admissible(Id,D,R), best_rank(Id,R).
tie_before(Id,D) :- tie(Id,D), tie(Id,D2), D2 < D.
select_detector(Id,D) :- tie(Id,D), not tie_before(Id,D).
'''


def test_a_strategy_that_yields_score_2_is_located_at_the_rule(kb: Path) -> None:
    lp = declare(kb, "two_scores", RANKED_LIKE + "score(Id,D) :- select_detector(Id,D).\n")
    [found] = [p for p in problems(kb, "interface") if "two_scores" in p.message]
    assert (found.file, found.line) == (str(lp), line_of(lp, "score(Id,D) :-"))
    assert "strategy two_scores yields score/2; interface.lp declares score/3" in found.message


def test_an_undeclared_reason_is_located_and_lists_the_declared(kb: Path) -> None:
    lp = declare(kb, "slow", RANKED_LIKE
                 + "rejected(Id,D,too_slow(D)) :- admissible(Id,D,_), not select_detector(Id,D).\n")
    [found] = [p for p in problems(kb, "interface") if "slow" in p.message]
    assert (found.file, found.line) == (str(lp), line_of(lp, "rejected(Id,D,too_slow"))
    assert "yields rejected reason too_slow/1, which interface.lp does not declare" in found.message
    assert "declared: cannot_consume/2, missing_sensor/1" in found.message


def test_a_declared_reason_without_wording_is_located_at_the_entry(kb: Path) -> None:
    declare(kb, "quiet", RANKED_LIKE
            + "rejected(Id,D,unmeasured(M)) :- admissible(Id,D,_), scenario_motion(Id,M), "
            "not select_detector(Id,D).\n")
    path = kb / "rules" / STRATEGIES_FILE
    [found] = problems(kb, "strategies")
    assert (found.file, found.line) == (str(path), line_of(path, 'name = "quiet"') - 1)
    assert "strategy quiet yields rejected reason unmeasured/1 but" in found.message
    assert 'add unmeasured = "..." to its [strategy.reasons]' in found.message


def test_a_strategy_without_select_detector(kb: Path) -> None:
    lp = declare(kb, "empty", '#include "admissible.lp".\n')
    [found] = [p for p in problems(kb, "interface") if "empty" in p.message]
    assert found.file == str(lp)
    assert "strategy empty never defines select_detector/2" in found.message


def test_a_strategy_claiming_complete_that_misses_scenarios(kb: Path) -> None:
    declare(kb, "grasp_only", RANKED_LIKE.replace(
        "select_detector(Id,D) :- tie(Id,D)",
        "select_detector(Id,D) :- scenario_motion(Id,grasp), tie(Id,D)",
    ), complete=True)
    found = [p for p in problems(kb, "coverage") if "grasp_only" in p.message]
    assert found
    assert any("strategy grasp_only has no admissible detector for motion hold" in p.message
               for p in found), [p.message for p in found]
    assert all(p.file and p.file.endswith(".ttl") and p.line for p in found)


def test_an_undeclared_lp_file_is_reported_at_that_file(kb: Path) -> None:
    stray = kb / "rules" / "my_strategy.lp"
    stray.write_text(RANKED_LIKE, encoding="utf-8")
    [found] = problems(kb, "strategies")
    assert (found.file, found.line) == (str(stray), 1)
    assert "my_strategy.lp is neither a strategy declared in strategies.toml nor" in found.message
    assert 'declare it ([[strategy]] name = "my_strategy", file = "my_strategy.lp"' in found.message


def test_a_declared_file_that_does_not_exist_is_located_at_its_entry(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    (kb / "rules" / "controller_first.lp").unlink()
    [found] = problems(kb, "strategies")
    assert (found.file, found.line) == (str(path), line_of(path, 'name = "controller_first"') - 1)
    assert "strategy controller_first names file controller_first.lp, which is not in" in (
        found.message)


def test_a_declared_file_that_does_not_parse(kb: Path) -> None:
    lp = kb / "rules" / "controller_first.lp"
    append(lp, "select_detector(Id,D) :- .\n")
    found = problems(kb, "asp_syntax")
    assert found and found[0].file == str(lp)


def test_counts_a_strategy_needs_are_named_as_warnings() -> None:
    report = check_kb(None, strategies=None)
    assert report.problems == ()
    missing = [w for w in report.warnings if w.check == "counts"]
    # The shipped Care-O-bot knowledge base has no measurement for move_arm (assumed ranks).
    assert {w.subject for w in missing} == {
        "combined_slip_detector", "tactile_slip_detector", "force_slip_detector"}
    assert all("move_arm" in w.message and w.file and w.line for w in missing)
    assert "strategy expected_cost needs measured counts, but the ranking of" in missing[0].message


def test_validate_prints_the_warnings_after_ok(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "validate", "--no-reasoner")
    assert run.returncode == 0, run.stdout
    assert run.stdout.startswith("OK ")
    assert "warning: " in run.stdout and "[counts] strategy expected_cost needs" in run.stdout


# --- the new strategy, and the words ------------------------------------------------------------


def test_controller_first_is_listed_with_its_description(
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = slipkb(capsys, "strategies")
    assert run.returncode == 0
    line = next(x for x in run.stdout.splitlines() if x.startswith("controller_first"))
    assert "controller first: the best-ranked controller for the task" in line


def test_explanations_are_in_each_strategys_words(snapshot: Snapshot) -> None:
    first = snapshot.decide("hold", "hand_over", ["wrench_sensor"], "controller_first")
    assert first.explanation.summary.startswith(
        "hand_over_controller (rank 1) is the best-ranked hand_over controller that an "
        "admissible detector can feed; force_slip_detector (rank ")
    fixed = snapshot.decide("hold", "hand_over", strategy="fixed")
    assert "best-ranked admissible detector" not in fixed.explanation.summary
    assert fixed.explanation.summary.startswith("combined_slip_detector is the configured")
    cost = snapshot.decide("hold", "pick", strategy="expected_cost")
    assert "rank" not in cost.explanation.summary.partition(";")[0]
    losers = [c.reason for c in cost.explanation.candidates if c.kind == "detector" and c.reason]
    assert any("expected cost" in r and "higher than" in r for r in losers), losers


def test_a_renamed_winner_template_changes_only_that_strategys_words(kb: Path) -> None:
    edit(kb / "rules" / STRATEGIES_FILE,
         'winner = "{detector} is the best-ranked admissible detector for {motion} (rank {score})"',
         'winner = "{detector} goes first in {motion} ({score_label} {score})"')
    snap = load_snapshot(kb, cache=False)
    assert snap.decide("grasp", "place").explanation.summary.startswith(
        "combined_slip_detector goes first in grasp (rank 1); place_controller")
    assert "configured" in snap.decide("grasp", "place", strategy="fixed").explanation.summary


def test_controller_first_differs_from_ranked_where_the_best_controller_wants_another_type(
    kb: Path,
) -> None:
    # move_base with tactile ranked first: ranked runs tactile (its unsigned signal feeds only
    # tighten_on_slip, rank 2 for hand_over); controller_first takes hand_over_controller
    # (rank 1) and then the best detector that feeds it, combined.
    rankings = kb / "ontology" / "detector_rankings.ttl"
    for detector, old, new in (("combined", 1, 2), ("tactile", 2, 1)):
        edit(rankings, f"cob:ranking_{detector}_slip_detector_move_base a slip:ContextRanking ;\n"
             f"    slip:rankedComponent cob:{detector}_slip_detector ;\n"
             f"    slip:forContext cob:move_base ;\n    slip:rank {old} ;",
             f"cob:ranking_{detector}_slip_detector_move_base a slip:ContextRanking ;\n"
             f"    slip:rankedComponent cob:{detector}_slip_detector ;\n"
             f"    slip:forContext cob:move_base ;\n    slip:rank {new} ;")
    snap = load_snapshot(kb, strategies=["ranked", "controller_first"], cache=False)
    ranked = snap.decide("move_base", "hand_over")
    assert (ranked.detector, ranked.controller) == (
        "tactile_slip_detector", "tighten_on_slip_controller")
    first = snap.decide("move_base", "hand_over", strategy="controller_first")
    assert (first.detector, first.controller) == ("combined_slip_detector", "hand_over_controller")
    assert first.explanation.summary == (
        "hand_over_controller (rank 1) is the best-ranked hand_over controller that an "
        "admissible detector can feed; combined_slip_detector (rank 2 for move_base) is the "
        "best-ranked admissible detector whose directional_slip_event it consumes")
    reasons = {c.name: c.reason for c in first.explanation.candidates}
    assert reasons["tactile_slip_detector"] == (
        "its output unsigned_slip_signal cannot be consumed by hand_over_controller, the "
        "controller chosen first")


# --- through the real service -------------------------------------------------------------------


def test_controller_first_is_swapped_in_at_run_time_and_explained_over_http(
    snapshot: Snapshot,
) -> None:
    from fastapi.testclient import TestClient
    from slipkb.service.http.app import create_app
    from slipkb.service.http.settings import Settings

    with TestClient(create_app(Settings(), loader=lambda _: snapshot)) as c:
        listed = c.get("/v1/strategies").json()
        assert "controller_first" in listed["strategies"] and listed["default"] == "ranked"
        enum = c.get("/openapi.json").json()["components"]["schemas"]["StrategyRequest"][
            "properties"]["strategy"]["enum"]
        assert "controller_first" in enum and "fixed:force_slip_detector" in enum
        assert "controller_first:force_slip_detector" not in enum  # it takes no argument
        change = c.put("/v1/strategy", json={"strategy": "controller_first"}).json()
        assert (change["previous"], change["strategy"]) == ("ranked", "controller_first")
        decided = c.post("/v1/decide", json={"motion": "grasp", "task": "place"}).json()
        assert decided["strategy"] == "controller_first"
        assert decided["explanation"]["summary"].startswith(
            "place_controller (rank 1) is the best-ranked place controller that an admissible "
            "detector can feed; combined_slip_detector (rank 1 for grasp)")
        refused = c.put("/v1/strategy", json={"strategy": "controller_first:force_slip_detector"})
        assert refused.status_code == 422
        assert c.get("/v1/strategies").json()["current"] == "controller_first"


def test_a_strategy_added_as_files_goes_live_with_a_reload(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from slipkb.service.http.app import create_app
    from slipkb.service.http.settings import Settings

    kb = copy_kb(tmp_path)
    with TestClient(create_app(Settings(kb_dir=kb, owl_check=False))) as c:
        assert "tactile_last" not in c.get("/v1/strategies").json()["strategies"]
        declare(kb, "tactile_last", RANKED_LIKE.replace(
            "select_detector(Id,D) :- tie(Id,D), not tie_before(Id,D).",
            "select_detector(Id,D) :- tie(Id,D), not tie_before(Id,D).\n"
            "score(Id,D,R) :- motion_rank(Id,D,R).\n"
            "rejected(Id,D,worse(W,RW)) :- admissible(Id,D,_), select_detector(Id,W), D != W,\n"
            "    admissible(Id,W,RW).",
        ))
        reload = c.post("/v1/kb/reload")
        assert reload.status_code == 200, reload.text
        assert "tactile_last" in c.get("/v1/strategies").json()["strategies"]
        assert c.put("/v1/strategy", json={"strategy": "tactile_last"}).status_code == 200
        decided = c.post("/v1/decide", json={"motion": "grasp", "task": "place"}).json()
        assert decided["strategy"] == "tactile_last"
        assert decided["explanation"]["summary"].startswith("combined_slip_detector wins; ")


def test_a_strategy_that_never_selects_is_one_problem_not_every_pair(kb: Path) -> None:
    lp = kb / "rules" / "ranked.lp"
    edit(lp, "select_detector(Id,D) :- tie(Id,D), not tie_before(Id,D).",
         "chosen(Id,D) :- tie(Id,D), not tie_before(Id,D).")
    [found] = problems(kb)
    assert (found.check, found.file, found.line) == ("interface", str(lp), 1)
    assert "strategy ranked never defines select_detector/2" in found.message


def test_a_misspelt_file_is_one_problem_at_the_entry_with_did_you_mean(kb: Path) -> None:
    path = kb / "rules" / STRATEGIES_FILE
    edit(path, 'file = "controller_first.lp"', 'file = "controller-first.lp"')
    [found] = problems(kb)
    assert (found.file, found.line) == (str(path), line_of(path, 'name = "controller_first"') - 1)
    assert "names file controller-first.lp, which is not in the rules folder (did you mean " \
        "controller_first.lp?" in found.message
