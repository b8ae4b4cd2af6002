"""Compile a strategy's whole decision table in one clingo run.

The context space is finite: every motion context x task context x subset of the robot's
detector sensors. All of it is handed to clingo as scenarios at once, together with the
strategy and ``consistency.lp``; the answer set is read back into a :class:`DecisionTable`, so
a query is a dict lookup.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from itertools import combinations
from types import MappingProxyType

from slipkb.ontology.errors import Problem
from slipkb.ontology.model import Candidate, Decision, Explanation, KnowledgeBase
from slipkb.service.engine.asp import RuleSet, solve
from slipkb.service.engine.explain import (
    Term,
    parse_term,
    problem_from_atom,
    reason_text,
    summary_text,
)
from slipkb.service.engine.facts import Scenario, detector_sensors, kb_facts, scenario_facts
from slipkb.service.engine.strategies import StrategySpec

DecisionKey = tuple[str, str, frozenset[str]]
#: ``LoadedGraph.locate``: the (file, line) where an individual is defined, if known.
Locator = Callable[[str], "tuple[str, int] | None"]
CONSISTENCY_FILE = "consistency.lp"


@dataclass(frozen=True)
class DecisionTable:
    """Every decision of one strategy, keyed by ``(motion, task, frozenset(sensors))``.

    ``sensors`` in a key are the available detector sensors of the robot (a subset of
    :attr:`sensors`). Iterating yields the decisions in motion, task, sensor-set order.
    """

    strategy: str
    kb_hash: str
    sensors: frozenset[str]
    decisions: Mapping[DecisionKey, Decision] = field(default_factory=lambda: MappingProxyType({}))

    def lookup(self, motion: str, task: str, sensors: frozenset[str]) -> Decision | None:
        return self.decisions.get((motion, task, sensors))

    def __iter__(self) -> Iterator[Decision]:
        return iter(self.decisions.values())

    def __len__(self) -> int:
        return len(self.decisions)


@dataclass(frozen=True)
class CompileResult:
    """A compiled table, the problems ``consistency.lp`` found with it, and the time taken."""

    table: DecisionTable
    problems: tuple[Problem, ...]
    seconds: float
    clingo_seconds: float


def scenarios(kb: KnowledgeBase) -> list[Scenario]:
    """Every (motion, task, available sensor subset) of the knowledge base, numbered from 1."""
    sensors = detector_sensors(kb)
    subsets = [
        frozenset(c) for size in range(len(sensors), -1, -1) for c in combinations(sensors, size)
    ]
    full = frozenset(sensors)
    out: list[Scenario] = []
    for motion in kb.motion_contexts:
        for task in kb.task_contexts:
            for subset in subsets:
                out.append(Scenario(len(out) + 1, motion.name, task.name, subset, subset == full))
    return out


def compile_table(
    kb: KnowledgeBase,
    rules: RuleSet,
    spec: StrategySpec,
    *,
    kb_hash: str,
    facts: str | None = None,
    timeout: float | None = None,
    locate: Locator | None = None,
) -> CompileResult:
    """Run ``spec`` over every scenario of ``kb`` and read back the table.

    Args:
        kb: The knowledge base.
        rules: The checked rules folder.
        spec: The strategy (and its argument).
        kb_hash: The content hash of the knowledge base, carried by every decision.
        facts: ``kb_facts(kb)`` if the caller already has it.
        timeout: Wall-clock budget for clingo (default :data:`asp.DEFAULT_TIMEOUT`).
        locate: Finds the file and line of an individual, to locate ``consistency.lp``'s
            problems in the Turtle files.

    Raises:
        KnowledgeBaseError: a name is not a valid ASP constant.
        RuleError: clingo refused the rules or ran out of time.
    """
    started = time.perf_counter()
    scen = scenarios(kb)
    text = (facts if facts is not None else kb_facts(kb)) + scenario_facts(scen)
    if spec.strategy.complete:
        text += "require_coverage.\n"
    kwargs = {} if timeout is None else {"timeout": timeout}
    result = solve(
        rules,
        (spec.strategy.file, CONSISTENCY_FILE),
        text,
        arguments=spec.clingo_arguments(),
        **kwargs,
    )
    table, problems = _read(kb, spec, kb_hash, scen, result.symbols, locate)
    return CompileResult(table, problems, time.perf_counter() - started, result.seconds)


@dataclass
class _Answer:
    detector: str | None = None
    controller: str | None = None
    scores: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, list[str]] = field(default_factory=lambda: defaultdict(list))
    extra_detectors: int = 0


def _read(
    kb: KnowledgeBase,
    spec: StrategySpec,
    kb_hash: str,
    scen: list[Scenario],
    symbols: tuple[object, ...],
    locate: Locator | None,
) -> tuple[DecisionTable, tuple[Problem, ...]]:
    answers: dict[int, _Answer] = defaultdict(_Answer)
    atoms: list[Term] = []
    # The output predicates have fixed shapes (Id and Name are a number and a constant), so
    # clingo's text of each atom is split directly; only Reason terms and problems are parsed.
    for sym in symbols:
        text = str(sym)
        head, _, rest = text.partition("(")
        if head == "problem":
            atoms.append(parse_term(text))
        elif head == "rejected":
            sid, name, reason = rest[:-1].split(",", 2)
            answers[int(sid)].reasons[name].append(reason)
        elif head == "score":
            sid, name, value = rest[:-1].split(",")
            answers[int(sid)].scores[name] = int(value)
        elif head == "select_detector":
            sid, name = rest[:-1].split(",")
            answers[int(sid)].detector = name
        elif head == "select_controller":
            sid, name = rest[:-1].split(",")
            answers[int(sid)].controller = name

    valid = {
        "motion": [m.name for m in kb.motion_contexts],
        "task": [t.name for t in kb.task_contexts],
        "detector": [d.name for d in kb.detectors],
        "controller": [c.name for c in kb.controllers],
    }
    found: set[Problem] = set()
    for atom in atoms:
        problem, hints = problem_from_atom(atom, strategy=spec.name, valid=valid)
        found.add(_located(problem, hints, locate))
    problems = tuple(sorted(found, key=lambda p: (p.check, p.subject or "", p.message)))
    outputs = {d.name: d.output_type for d in kb.detectors}
    inputs = {c.name: c.input_type for c in kb.controllers}
    decisions: dict[DecisionKey, Decision] = {}
    for s in scen:
        decisions[(s.motion, s.task, s.sensors)] = _decision(
            spec, kb_hash, s, answers[s.id], outputs, inputs
        )
    table = DecisionTable(
        spec.name, kb_hash, frozenset(detector_sensors(kb)), MappingProxyType(decisions)
    )
    return table, problems


def _located(problem: Problem, hints: tuple[str, ...], locate: Locator | None) -> Problem:
    if locate is None:
        return problem
    for hint in hints:
        where = locate(hint)
        if where is not None:
            return replace(problem, file=where[0], line=where[1])
    return problem


def _decision(
    spec: StrategySpec,
    kb_hash: str,
    s: Scenario,
    answer: _Answer,
    outputs: Mapping[str, str],
    inputs: Mapping[str, str],
) -> Decision:
    label = spec.strategy.score_label
    candidates: list[Candidate] = []
    for kind, names, chosen in (
        ("detector", outputs, answer.detector),
        ("controller", inputs, answer.controller),
    ):
        group: list[Candidate] = []
        for name in names:
            score = answer.scores.get(name)
            reasons = [
                reason_text(
                    term,
                    kind=kind,
                    score=score,
                    score_label=label,
                    task=s.task,
                    consumes=inputs.get(name),
                )
                for term in sorted(answer.reasons.get(name, ()))
            ]
            selected = name == chosen
            if not selected and not reasons:
                reasons = ["not selected"]
            group.append(
                Candidate(kind, name, score, selected, "" if selected else "; ".join(reasons))  # type: ignore[arg-type]
            )
        group.sort(key=lambda c: (not c.selected, c.score is None, c.score or 0, c.name))
        candidates.extend(group)
    losers = [(c.name, c.reason) for c in candidates if c.kind == "detector" and not c.selected]
    summary = summary_text(
        strategy=spec.name,
        score_label=label,
        motion=s.motion,
        task=s.task,
        sensors=s.sensors,
        detector=answer.detector,
        detector_score=answer.scores.get(answer.detector) if answer.detector else None,
        detector_output=outputs.get(answer.detector) if answer.detector else None,
        controller=answer.controller,
        controller_rank=answer.scores.get(answer.controller) if answer.controller else None,
        loser_reasons=losers,
    )
    return Decision(
        motion=s.motion,
        task=s.task,
        sensors=s.sensors,
        detector=answer.detector,
        controller=answer.controller,
        explanation=Explanation(tuple(candidates), summary),
        strategy=spec.name,
        kb_hash=kb_hash,
    )
