"""Compiling decision tables: coverage of the context space, explanations, snapshot lookups."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, replace
from itertools import combinations
from pathlib import Path

import pytest
from kb_fixtures import append, copy_kb, paper_kb
from slipkb.ontology.errors import UnknownNameError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import read_rules
from slipkb.service.engine.compile import compile_table, scenarios
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.engine.strategies import StrategySpec, packaged_strategies
from slipkb.service.kb.paths import kb_paths

STRATEGIES = packaged_strategies().strategies

FULL = frozenset({"wrench_sensor", "tactile_sensor"})


def test_every_context_of_the_robot_is_compiled(snapshot: Snapshot) -> None:
    kb = snapshot.kb
    subsets = {frozenset(c) for n in range(3) for c in combinations(sorted(FULL), n)}
    expected = {(m.name, t.name, s) for m in kb.motion_contexts for t in kb.task_contexts
                for s in subsets}
    for name in snapshot.strategies:
        table = snapshot.table(name)
        assert set(table.decisions) == expected
        assert all(d.strategy == name and d.kb_hash == snapshot.kb_hash for d in table)


def test_move_base_hand_over_needs_direction_and_explains_losers(snapshot: Snapshot) -> None:
    decision = snapshot.decide("move_base", "hand_over")
    assert (decision.detector, decision.controller) == (
        "combined_slip_detector", "hand_over_controller")
    by_name = {c.name: c for c in decision.explanation.candidates}
    assert by_name["tactile_slip_detector"].reason == (
        "rank 2, worse than rank 1 of combined_slip_detector")
    assert by_name["force_slip_detector"].score == 3
    assert "cannot consume directional_slip_event" in by_name["tighten_on_slip_controller"].reason
    assert "has no rank for task context hand_over" in by_name["place_controller"].reason
    assert all(c.reason for c in decision.explanation.losers())
    assert decision.explanation.summary.startswith("combined_slip_detector is the best-ranked")
    data = decision.to_json()
    assert {"detector", "controller", "explanation", "kb_hash", "strategy"} <= set(data)


def test_missing_sensor_is_the_stated_reason(snapshot: Snapshot) -> None:
    decision = snapshot.decide("hold", "hand_over", ["wrench_sensor"])
    combined = next(c for c in decision.explanation.candidates
                    if c.name == "combined_slip_detector")
    assert combined.reason == "needs tactile_sensor, which is not available"
    assert decision.detector == "force_slip_detector"


def _reference_cost(kb: KnowledgeBase, motion: str, task: str, sensors: frozenset[str]) -> dict:
    """expected_cost recomputed in Python: admissible detectors and their costs."""
    t = next(t for t in kb.task_contexts if t.name == task)
    consumers = {c.name for c in kb.controllers
                 if any(r.subject == c.name and r.context == task for r in kb.controller_rankings)}
    parents = {d.name: set(d.parents) for d in kb.data_types}

    def feeds(a: str, b: str) -> bool:
        return a == b or any(feeds(p, b) for p in parents.get(a, ()))

    costs = {}
    for r in kb.detector_rankings:
        if r.context != motion:
            continue
        d = kb.detector(r.subject)
        if not d.sensors <= sensors:
            continue
        if not any(feeds(d.output_type, kb.controller(c).input_type) for c in consumers):
            continue
        tp = r.tp_permille if r.tp_permille is not None else 0
        fp = r.fp_permille if r.fp_permille is not None else 1000
        costs[d.name] = (t.miss_cost * (1000 - tp) + t.false_alarm_cost * fp, r.rank, d.name)
    return costs


def test_expected_cost_optimum_matches_a_python_recomputation(snapshot: Snapshot) -> None:
    table = snapshot.table("expected_cost")
    checked = 0
    for decision in table:
        costs = _reference_cost(snapshot.kb, decision.motion, decision.task, decision.sensors)
        if not costs:
            assert decision.detector is None
            continue
        best = min(costs.values())
        assert decision.detector == best[2], (decision.motion, decision.task, decision.sensors)
        chosen = next(c for c in decision.explanation.candidates if c.selected)
        assert chosen.score == best[0]
        checked += 1
    assert checked > 40


def test_hand_built_and_turtle_knowledge_bases_agree_on_ranked() -> None:
    rules = read_rules(kb_paths(None).rules_dir)
    table = compile_table(paper_kb(), rules, StrategySpec(STRATEGIES["ranked"]),
                          kb_hash="x").table
    assert table.lookup("move_base", "hand_over", FULL).detector == "combined_slip_detector"
    assert table.lookup("move_base", "carry", FULL).detector == "tactile_slip_detector"


def test_unknown_names_list_the_valid_ones(snapshot: Snapshot) -> None:
    with pytest.raises(UnknownNameError, match="valid: grasp, hold, move_arm, move_base, release"):
        snapshot.decide("move_bas", "hand_over")
    with pytest.raises(UnknownNameError, match="valid: carry, hand_over, pick, place"):
        snapshot.decide("hold", "handover")
    with pytest.raises(UnknownNameError, match="unknown sensor 'camera'"):
        snapshot.decide("hold", "pick", ["camera"])
    with pytest.raises(
        UnknownNameError, match="valid: controller_first, expected_cost, fixed, ranked"
    ):
        snapshot.decide("hold", "pick", strategy="best")
    with pytest.raises(UnknownNameError, match="valid: combined_slip_detector"):
        snapshot.decide("hold", "pick", strategy="fixed:camera_detector")
    with pytest.raises(UnknownNameError):
        packaged_strategies().parse_spec("ranked:force_slip_detector")


def test_sensors_none_means_all_and_non_detector_sensors_are_ignored(snapshot: Snapshot) -> None:
    assert snapshot.decide("hold", "pick") is snapshot.decide("hold", "pick", sorted(FULL))
    with_joints = snapshot.decide("hold", "pick", [*FULL, "joint_state_sensor"])
    assert with_joints is snapshot.decide("hold", "pick")


def test_fixed_spec_overrides_the_configured_detector(snapshot: Snapshot) -> None:
    default = snapshot.decide("move_base", "carry", strategy="fixed")
    assert default.detector is None and "combined_slip_detector" in default.explanation.summary
    force = snapshot.decide("move_base", "carry", strategy="fixed:force_slip_detector")
    assert force.detector == "force_slip_detector"
    assert force.strategy == "fixed:force_slip_detector"
    assert snapshot.table("fixed:force_slip_detector") is snapshot.table(
        "fixed:force_slip_detector")


def test_snapshot_is_frozen(snapshot: Snapshot) -> None:
    with pytest.raises(FrozenInstanceError):
        snapshot.kb_hash = "other"  # type: ignore[misc]
    with pytest.raises(TypeError):
        snapshot.tables["ranked"] = snapshot.tables["fixed"]  # type: ignore[index]


def test_kb_hash_changes_with_the_rules_text(tmp_path: Path, snapshot: Snapshot) -> None:
    kb_dir = copy_kb(tmp_path)
    assert load_snapshot(kb_dir).kb_hash == snapshot.kb_hash
    append(kb_dir / "rules" / "ranked.lp", "% a comment changes the content hash\n")
    assert load_snapshot(kb_dir).kb_hash != snapshot.kb_hash


def test_scenarios_without_robot_use_every_detector_sensor() -> None:
    kb = replace(paper_kb(), robots=())
    assert len(scenarios(kb)) == 5 * 4 * 4


def test_names_that_are_not_asp_constants_are_problems() -> None:
    from slipkb.ontology.errors import KnowledgeBaseError
    from slipkb.service.engine.facts import kb_facts

    kb = paper_kb()
    bad = replace(kb.detector("force_slip_detector"), name="Force-Detector")
    kb = replace(kb, detectors=(bad, *kb.detectors[1:]))
    with pytest.raises(KnowledgeBaseError) as info:
        kb_facts(kb)
    (problem,) = info.value.problems
    assert problem.check == "asp_name" and problem.subject == "Force-Detector"
    assert "not a valid ASP constant" in problem.message


def test_kb_paths_default_and_bad_folder(tmp_path: Path) -> None:
    from slipkb.ontology.errors import KnowledgeBaseError

    default = kb_paths(None)
    assert (default.rules_dir / "interface.lp").is_file()
    assert any(default.ontology_dir.glob("*.ttl"))
    with pytest.raises(KnowledgeBaseError, match="has no ontology/ and no rules/ folder"):
        kb_paths(tmp_path)
