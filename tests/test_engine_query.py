"""Decisions on demand equal the whole compiled table, scenario by scenario, for every strategy.

The property is checked on the paper's knowledge base and on generated ones of several sizes
and seeds (the generator is seeded, so a failure names a reproducible knowledge base), for the
answers a query gets alone, the answers of many scenarios in one program, and what a snapshot
answers when its knowledge base counts as large.
"""

from __future__ import annotations

import random

import pytest
from slipkb.ontology.errors import KnowledgeBaseError, Problem, RuleError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import RuleSet, read_rules, rules_from_texts
from slipkb.service.engine.compile import compile_table, scenarios
from slipkb.service.engine.facts import kb_fact_parts
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.query import DecisionCache, ScenarioSolver
from slipkb.service.engine.strategies import StrategySpec, packaged_strategies
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.synthetic import generate, paper_kb

STRATEGIES = packaged_strategies().strategies


@pytest.fixture(scope="module")
def rules() -> RuleSet:
    return read_rules(kb_paths(None).rules_dir)


def _specs(kb: KnowledgeBase) -> list[StrategySpec]:
    other = kb.detectors[len(kb.detectors) // 2].name
    return [
        StrategySpec(STRATEGIES["ranked"]),
        StrategySpec(STRATEGIES["expected_cost"]),
        StrategySpec(STRATEGIES["fixed"]),
        StrategySpec(STRATEGIES["fixed"], other),
    ]


def _generated() -> list[KnowledgeBase]:
    rng = random.Random(2026)
    out = []
    for _ in range(4):
        out.append(
            generate(
                detectors=rng.randint(4, 12),
                motions=rng.randint(2, 4),
                tasks=rng.randint(2, 3),
                controllers=rng.randint(3, 5),
                optional_sensors=rng.randint(2, 3),
                seed=rng.randint(0, 10_000),
            )
        )
    return out


KBS = [paper_kb(), *_generated()]


def _seen(decision: object) -> tuple[object, ...]:
    d = decision
    return (d.detector, d.controller, d.strategy, d.kb_hash, d.explanation)  # type: ignore[attr-defined]


@pytest.mark.parametrize("kb", KBS, ids=[f"kb{i}" for i in range(len(KBS))])
def test_on_demand_answers_equal_the_whole_table(kb: KnowledgeBase, rules: RuleSet) -> None:
    parts, problems = kb_fact_parts(kb)
    assert problems == []
    every = scenarios(kb)
    for spec in _specs(kb):
        table = compile_table(kb, rules, spec, kb_hash="h").table
        solver = ScenarioSolver.for_strategy(kb, rules, spec, kb_hash="h", facts=parts)
        expected = [_seen(table.lookup(s.motion, s.task, s.sensors)) for s in every]
        alone = [_seen(solver.decisions([s])[0]) for s in every]
        together = [_seen(d) for d in solver.decisions(every)]
        assert alone == expected, spec.name
        assert together == expected, spec.name


def test_a_large_snapshot_answers_as_a_small_one(tmp_path: object) -> None:
    """The same Turtle knowledge base, loaded as small (whole tables) and as large (on demand)."""
    from pathlib import Path

    from slipkb.service.engine.snapshot import load_snapshot
    from slipkb.service.kb.writer import write_kb

    out = Path(str(tmp_path)) / "kb"
    kb = generate(detectors=8, motions=3, tasks=3, optional_sensors=3, seed=5)
    write_kb(kb, out)
    small = load_snapshot(out, cache=False, strategies=["ranked", "expected_cost"])
    large = load_snapshot(
        out, cache=False, strategies=["ranked"], limits=EngineLimits(full_table=0)
    )
    assert small.tables and not large.tables
    for s in scenarios(small.kb):
        for strategy in ("ranked", "expected_cost", "fixed"):
            a = small.decide(s.motion, s.task, sorted(s.sensors), strategy)
            b = large.decide(s.motion, s.task, sorted(s.sensors), strategy)
            assert _seen(a) == _seen(b)
    # A cached answer is the same object: the lookup, not another solve.
    first = large.decide("motion_0", "task_0")
    assert large.decide("motion_0", "task_0") is first


def test_a_strategy_first_used_later_is_checked_then(tmp_path: object) -> None:
    """Only ranked is checked at load; expected_cost, refused here, is refused on first use."""
    from pathlib import Path

    from slipkb.service.engine.snapshot import load_snapshot
    from slipkb.service.kb.writer import write_kb

    out = Path(str(tmp_path)) / "kb"
    kb = generate(detectors=6, motions=3, tasks=2, seed=9)
    write_kb(kb, out)
    # Leave expected_cost without an answer anywhere: a complete strategy that selects nothing.
    (out / "rules" / "expected_cost.lp").write_text(
        '#include "admissible.lp".\nselect_detector(Id,D) :- admissible(Id,D,_), #false.\n',
        encoding="utf-8"
    )
    for limits in (EngineLimits(), EngineLimits(full_table=0)):
        snapshot = load_snapshot(out, cache=False, limits=limits)
        assert snapshot.decide("motion_0", "task_0").strategy == "ranked"
        with pytest.raises(KnowledgeBaseError) as refused:
            snapshot.decide("motion_0", "task_0", strategy="expected_cost")
        assert all(p.check == "coverage" for p in refused.value.problems)
        assert "strategy expected_cost has no admissible detector" in str(refused.value)


def test_a_strategy_over_its_budget_names_strategy_scenarios_and_budget(
    rules: RuleSet,
) -> None:
    kb = paper_kb()
    parts, _ = kb_fact_parts(kb)
    texts = {name: f.text for name, f in rules.files.items()}
    # A rule whose grounding takes about half a second: over a budget of a tenth of one.
    texts["ranked.lp"] += "\nslow(X,Y) :- X = 1..700, Y = 1..700.\n"
    slow = rules_from_texts(texts)
    spec = StrategySpec(STRATEGIES["ranked"])
    with pytest.raises(RuleError) as whole:
        compile_table(kb, slow, spec, kb_hash="h", timeout=0.1)
    _says_the_budget(whole.value.problems, scenarios=len(scenarios(kb)))
    solver = ScenarioSolver.for_strategy(kb, slow, spec, kb_hash="h", facts=parts, timeout=0.1)
    with pytest.raises(RuleError) as one:
        solver.decisions(scenarios(kb)[:1])
    _says_the_budget(one.value.problems, scenarios=1)


def _says_the_budget(problems: tuple[Problem, ...], *, scenarios: int) -> None:
    assert [p.check for p in problems] == ["asp_timeout"]
    message = problems[0].message
    assert message.startswith(f"strategy ranked: {scenarios} scenario(s) took longer than the "
                              "rules' time budget of 0.1 s")
    assert "--rules-timeout" in message


def test_an_ambiguous_answer_is_refused_when_asked(rules: RuleSet) -> None:
    kb = paper_kb()
    parts, _ = kb_fact_parts(kb)
    texts = {name: f.text for name, f in rules.files.items()}
    texts["ranked.lp"] += "\nselect_detector(Id,D) :- admissible(Id,D,_).\n"
    loose = rules_from_texts(texts)
    solver = ScenarioSolver.for_strategy(
        kb, loose, StrategySpec(STRATEGIES["ranked"]), kb_hash="h", facts=parts
    )
    (scenario,) = [s for s in scenarios(kb) if s.motion == "hold" and s.task == "carry"][:1]
    with pytest.raises(KnowledgeBaseError) as refused:
        solver.decisions([scenario])
    assert refused.value.problems[0].check == "ambiguous"
    assert "exactly one is allowed" in refused.value.problems[0].message


def test_the_decision_cache_is_bounded_and_keeps_the_recently_used() -> None:
    cache = DecisionCache(2)
    a, b, c = (("m", "t", frozenset({str(i)})) for i in range(3))
    decision = object()
    cache.put_all([(a, decision), (b, decision)])  # type: ignore[list-item]
    assert cache.get(a) is decision  # a used: b is now the oldest
    cache.put_all([(c, decision)])  # type: ignore[list-item]
    assert cache.get(b) is None and cache.get(a) is decision and cache.get(c) is decision
    assert len(cache) == 2
