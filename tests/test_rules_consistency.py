"""consistency.lp and coverage.lp: each check finds its problem in a hand-built knowledge base.

Structure once (:func:`structure_problems`, and the contexts' link to run time,
:func:`link_problems`), a strategy's promises with its whole table, and every coverage hole at
its root cause (:func:`root_causes`), as ``slipkb validate`` runs them.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from kb_fixtures import paper_kb
from slipkb.ontology.errors import Problem
from slipkb.ontology.model import Connection, KnowledgeBase, Ranking, TaskContext
from slipkb.service.engine.asp import RuleSet, read_rules
from slipkb.service.engine.checks import root_causes, structure_problems
from slipkb.service.engine.compile import compile_table
from slipkb.service.engine.facts import kb_fact_parts
from slipkb.service.engine.links import link_problems
from slipkb.service.engine.strategies import StrategySpec, packaged_strategies
from slipkb.service.kb.paths import kb_paths

STRATEGIES = packaged_strategies().strategies


@pytest.fixture(scope="module")
def rules() -> RuleSet:
    return read_rules(kb_paths(None).rules_dir)


def problems(kb: KnowledgeBase, rules: RuleSet, strategy: str = "ranked") -> list[Problem]:
    spec = StrategySpec(STRATEGIES[strategy])
    parts, _ = kb_fact_parts(kb)
    result = compile_table(kb, rules, spec, kb_hash="test")
    # paper_kb has no conceptual space: its motions are not the question here
    kb = replace(kb, motion_contexts=tuple(
        replace(m, commanded=True) for m in kb.motion_contexts))
    return [
        *structure_problems(kb, rules, parts),
        *link_problems(kb),
        *root_causes(kb, strategy, result.uncovered),
        *result.problems,
    ]


def checks(found: list[Problem]) -> set[str]:
    return {p.check for p in found}


@pytest.mark.parametrize("strategy", list(STRATEGIES))
def test_paper_kb_has_no_problem(rules: RuleSet, strategy: str) -> None:
    assert problems(paper_kb(), rules, strategy) == []


def _with_combined_connections(kb: KnowledgeBase, *extra: Connection) -> KnowledgeBase:
    combined = kb.detector("combined_slip_detector")
    changed = replace(combined, connections=(*combined.connections, *extra))
    return replace(kb, detectors=tuple(changed if d.name == combined.name else d
                                       for d in kb.detectors))


def test_wrench_port_feeding_pressure_matrix_port_is_a_port_type_problem(rules: RuleSet) -> None:
    kb = _with_combined_connections(
        paper_kb(), Connection("wrench_sensor", "wrench_out", "tactile_slip", "pressure_in")
    )
    found = [p for p in problems(kb, rules) if p.check == "port_type"]
    assert len(found) == 1
    assert "wrench_sensor.wrench_out (wrench) -> tactile_slip.pressure_in (pressure_matrix)" in (
        found[0].message
    )
    assert found[0].subject == "combined_slip_detector"


def test_specialised_type_may_feed_its_super_type(rules: RuleSet) -> None:
    # signed_slip_signal specialises continuous_slip_signal: tighten_on_slip may consume it.
    kb = paper_kb()
    assert "port_type" not in checks(problems(kb, rules))
    table = compile_table(kb, rules, StrategySpec(STRATEGIES["ranked"]), kb_hash="t").table
    decision = table.lookup("grasp", "pick", table.sensors)
    assert decision is not None and decision.detector == "force_slip_detector"


def test_cycle_is_found(rules: RuleSet) -> None:
    kb = _with_combined_connections(
        paper_kb(), Connection("combined_slip", "event_out", "force_slip", "wrench_in")
    )
    found = problems(kb, rules)
    cycles = [p for p in found if p.check == "cycle"]
    assert {p.subject for p in cycles} == {"combined_slip_detector"}
    assert any("force_slip" in p.message for p in cycles)


def test_sensor_with_an_input_is_not_a_root(rules: RuleSet) -> None:
    kb = _with_combined_connections(
        paper_kb(), Connection("force_slip", "slip_out", "wrench_sensor", "wrench_out")
    )
    assert "sensor_not_root" in checks(problems(kb, rules))


def test_ranking_for_unknown_context_lists_the_valid_ones(rules: RuleSet) -> None:
    kb = paper_kb()
    kb = replace(kb, detector_rankings=(*kb.detector_rankings,
                                        Ranking("force_slip_detector", "juggle", 4)))
    found = [p for p in problems(kb, rules) if p.check == "unknown_context"]
    assert len(found) == 1
    assert "juggle" in found[0].message
    assert "valid: grasp, hold, move_arm, move_base, release" in found[0].message


def test_ranking_for_unknown_detector(rules: RuleSet) -> None:
    kb = paper_kb()
    kb = replace(kb, detector_rankings=(*kb.detector_rankings,
                                        Ranking("vision_slip_detector", "grasp", 4)))
    assert "unknown_detector" in checks(problems(kb, rules))


def test_duplicate_ranks_for_one_context(rules: RuleSet) -> None:
    kb = paper_kb()
    rankings = tuple(
        replace(r, rank=1) if (r.subject, r.context) == ("force_slip_detector", "grasp") else r
        for r in kb.detector_rankings
    )
    found = [p for p in problems(replace(kb, detector_rankings=rankings), rules)
             if p.check == "duplicate_rank"]
    assert len(found) == 1
    assert "combined_slip_detector and force_slip_detector both have rank 1 for grasp" in (
        found[0].message
    )


def test_a_motion_without_ranked_detectors_is_one_root_cause(rules: RuleSet) -> None:
    kb = paper_kb()
    kb = replace(kb, detector_rankings=tuple(r for r in kb.detector_rankings
                                             if r.context != "move_arm"))
    # the same one message whatever the strategy (every strategy reads the rankings)
    for strategy in STRATEGIES:
        found = [p for p in problems(kb, rules, strategy) if p.check == "coverage"]
        assert [p.message for p in found] == [
            "no detector is ranked for motion context move_arm, so no strategy can select a "
            "detector for it in any task context; rank a detector for it (a "
            "slip:ContextRanking with slip:forContext move_arm)"
        ]


def test_a_task_without_ranked_controllers_is_one_root_cause(rules: RuleSet) -> None:
    """A new task with no controller ranked for it: one message, not one per motion."""
    kb = paper_kb()
    kb = replace(kb, task_contexts=(*kb.task_contexts, TaskContext("wipe", 5, 5)))
    found = [p for p in problems(kb, rules) if p.check == "coverage"]
    assert [p.message for p in found] == [
        "no controller is ranked for task wipe, so no strategy can select a detector and "
        "controller for it in any motion context; rank a controller for it (a "
        "slip:ContextRanking with slip:forContext wipe)"
    ]
    assert found[0].subject == "wipe"


def test_holes_without_a_shared_cause_are_reported_as_their_pairs(rules: RuleSet) -> None:
    """Only the tactile detector is ranked for move_arm: no directional signal there, so the
    two tasks whose controllers need one (hand_over, place) lack a detector in move_arm."""
    kb = paper_kb()
    kb = replace(kb, detector_rankings=tuple(
        r for r in kb.detector_rankings
        if not (r.context == "move_arm" and r.subject != "tactile_slip_detector")
    ))
    found = [p for p in problems(kb, rules) if p.check == "coverage"]
    assert sorted(p.message for p in found) == [
        f"strategy ranked has no admissible detector for motion move_arm and task {task} "
        "with all sensors present"
        for task in ("hand_over", "place")
    ]


def test_controller_nothing_can_feed(rules: RuleSet) -> None:
    kb = paper_kb()
    controllers = tuple(replace(c, input_type="pressure_matrix")
                        if c.name == "place_controller" else c for c in kb.controllers)
    found = problems(replace(kb, controllers=controllers), rules)
    assert [p.subject for p in found if p.check == "unfed"] == ["place_controller"]
    # place loses its only controller, so every place pair is uncovered: that is this one
    # cause, not a coverage message more (nor one per pair)
    assert "coverage" not in checks(found)
