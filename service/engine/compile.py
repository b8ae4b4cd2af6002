"""Compile a strategy's whole decision table in one clingo run (for small knowledge bases).

The context space is finite: every motion context x task context x subset of the robot's
detector sensors. For a small knowledge base all of it is handed to clingo as scenarios at
once, together with the strategy and ``coverage.lp`` (one selection per scenario, coverage);
the answer set is read back into a :class:`DecisionTable`, so a query is a dict lookup. A large
one is answered scenario by scenario instead (:mod:`slipkb.service.engine.query`), with the
same rules and the same reading of the answers (:func:`read_answers`, :func:`decision_of`).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations
from types import MappingProxyType

import clingo
from slipkb.ontology.errors import Problem, RuleError
from slipkb.ontology.model import Candidate, Decision, Explanation, KnowledgeBase
from slipkb.service.engine.asp import DEFAULT_TIMEOUT, RuleSet, solve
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
#: The structural checks, run once over the facts (:mod:`slipkb.service.engine.checks`).
CONSISTENCY_FILE = "consistency.lp"
#: What a strategy promises (one selection per scenario, coverage), run with the strategy.
COVERAGE_FILE = "coverage.lp"
#: A (motion, task) pair a complete strategy leaves without a detector (``no_detector``) or
#: without a controller for its detector (``no_controller``), with all sensors present.
Uncovered = tuple[str, str, str]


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
    """A compiled table, what ``coverage.lp`` found with it, and the time taken.

    Attributes:
        table: The decisions.
        problems: Located problems (a scenario with more than one selection, ...).
        uncovered: The pairs a complete strategy leaves without a selection (turned into
            problems with their root cause by :func:`slipkb.service.engine.checks.root_causes`).
        seconds: The whole compile.
        clingo_seconds: Of which clingo.
        reason_kinds: The ``rejected/3`` reasons the table holds, as (name, arity), for the
            check against ``interface.lp`` (:mod:`slipkb.service.engine.interface`).
    """

    table: DecisionTable
    problems: tuple[Problem, ...]
    uncovered: tuple[Uncovered, ...]
    seconds: float
    clingo_seconds: float
    reason_kinds: frozenset[tuple[str, int]] = frozenset()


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
        locate: Finds the file and line of an individual, to locate ``coverage.lp``'s
            problems in the Turtle files.

    Raises:
        KnowledgeBaseError: a name is not a valid ASP constant.
        RuleError: clingo refused the rules or ran out of time (the message names the
            strategy, the number of scenarios and the budget).
    """
    from slipkb.service.engine.query import over_budget  # query builds on this module

    started = time.perf_counter()
    scen = scenarios(kb)
    text = (facts if facts is not None else kb_facts(kb)) + scenario_facts(scen)
    if spec.strategy.complete:
        text += "require_coverage.\n"
    budget = DEFAULT_TIMEOUT if timeout is None else timeout
    try:
        result = solve(
            rules,
            (spec.strategy.file, COVERAGE_FILE),
            text,
            arguments=spec.clingo_arguments(),
            timeout=budget,
        )
    except RuleError as exc:
        raise over_budget(exc, spec, len(scen), budget) from exc
    answers, atoms = read_answers(result.symbols)
    problems, uncovered = problems_of(atoms, kb, spec.name, locate)
    outputs = {d.name: d.output_type for d in kb.detectors}
    inputs = {c.name: c.input_type for c in kb.controllers}
    decisions = {
        (s.motion, s.task, s.sensors): decision_of(
            spec, kb_hash, s, answers[s.id], outputs, inputs
        )
        for s in scen
    }
    table = DecisionTable(
        spec.name, kb_hash, frozenset(detector_sensors(kb)), MappingProxyType(decisions)
    )
    texts = {r for a in answers.values() for rs in a.reasons.values() for r in rs}
    kinds = {_kind(r) for r in texts}
    return CompileResult(
        table, problems, uncovered, time.perf_counter() - started, result.seconds,
        frozenset(kinds),
    )


def _kind(reason: str) -> tuple[str, int]:
    term = parse_term(reason)
    if isinstance(term, tuple):
        return term[0], len(term[1])
    return str(term), 0


@dataclass
class Answer:
    """What a strategy said about one scenario: its selections, scores and reasons (as text)."""

    selected_detectors: list[str] = field(default_factory=list)
    selected_controllers: list[str] = field(default_factory=list)
    scores: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, list[str]] = field(default_factory=lambda: defaultdict(list))

    @property
    def detector(self) -> str | None:
        # More than one is the ``ambiguous`` problem (consistency.lp, or the query's check).
        return self.selected_detectors[-1] if self.selected_detectors else None

    @property
    def controller(self) -> str | None:
        return self.selected_controllers[-1] if self.selected_controllers else None


def read_answers(
    symbols: Iterable[clingo.Symbol], *, explanations: bool = True
) -> tuple[dict[int, Answer], list[Term]]:
    """The strategy's answer for each scenario id, and the ``problem/3`` atoms, from symbols.

    Args:
        symbols: The shown symbols of the answer set.
        explanations: Also read ``score/3`` and ``rejected/3`` (the bulk of the symbols: a
            check that needs only the selections and problems skips them unconverted).
    """
    answers: dict[int, Answer] = defaultdict(Answer)
    atoms: list[Term] = []
    # The output predicates have fixed shapes (Id and Name are a number and a constant), so
    # clingo's text of each atom is split directly; only Reason terms and problems are parsed.
    for sym in symbols:
        if not explanations and sym.name in ("score", "rejected"):
            continue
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
            answers[int(sid)].selected_detectors.append(name)
        elif head == "select_controller":
            sid, name = rest[:-1].split(",")
            answers[int(sid)].selected_controllers.append(name)
    return answers, atoms


def problems_of(
    atoms: Iterable[Term], kb: KnowledgeBase, strategy: str, locate: Locator | None
) -> tuple[tuple[Problem, ...], tuple[Uncovered, ...]]:
    """``problem/3`` atoms as located Problems, with the coverage findings set apart."""
    valid = valid_names(kb)
    found: set[Problem] = set()
    uncovered: set[Uncovered] = set()
    for atom in atoms:
        if (
            isinstance(atom, tuple)
            and atom[0] == "problem"
            and len(atom[1]) == 3
            and atom[1][0] == "coverage"
        ):
            pair, what = atom[1][1], atom[1][2]
            if isinstance(pair, tuple) and len(pair[1]) == 2:
                uncovered.add((str(pair[1][0]), str(pair[1][1]), str(what)))
                continue
        problem, hints = problem_from_atom(atom, strategy=strategy, valid=valid)
        found.add(located(problem, hints, locate))
    problems = tuple(sorted(found, key=lambda p: (p.check, p.subject or "", p.message)))
    return problems, tuple(sorted(uncovered))


def valid_names(kb: KnowledgeBase) -> dict[str, list[str]]:
    """Valid names by kind, for messages about unknown ones."""
    return {
        "motion": [m.name for m in kb.motion_contexts],
        "task": [t.name for t in kb.task_contexts],
        "detector": [d.name for d in kb.detectors],
        "controller": [c.name for c in kb.controllers],
    }


def located(problem: Problem, hints: Sequence[str], locate: Locator | None) -> Problem:
    """``problem`` at the file and line of the first of ``hints`` that ``locate`` finds."""
    if locate is None:
        return problem
    for hint in hints:
        where = locate(hint)
        if where is not None:
            return replace(problem, file=where[0], line=where[1])
    return problem


def decision_of(
    spec: StrategySpec,
    kb_hash: str,
    s: Scenario,
    answer: Answer,
    outputs: Mapping[str, str],
    inputs: Mapping[str, str],
    symbols: Sequence[clingo.Symbol] | None = None,
) -> Decision:
    """The decision for scenario ``s``; its explanation is built when read, from ``answer``
    or, when given, from the answer set's ``symbols`` (then ``answer`` holds the selections
    only: reading the scores and reasons is most of the cost of reading an answer)."""
    return Decision(
        motion=s.motion,
        task=s.task,
        sensors=s.sensors,
        detector=answer.detector,
        controller=answer.controller,
        strategy=spec.name,
        kb_hash=kb_hash,
        explain=_Explainer(spec, s, answer if symbols is None else tuple(symbols), outputs, inputs),
    )


class _Explainer:
    """Builds a decision's explanation once, then lets go of what it was built from."""

    __slots__ = ("_args",)

    def __init__(self, *args: object) -> None:
        self._args: tuple[object, ...] | None = args

    def __call__(self) -> Explanation:
        args, self._args = self._args, None
        if args is None:  # pragma: no cover - Decision.explanation calls it once
            raise RuntimeError("explanation already built")
        spec, s, answer, outputs, inputs = args
        if isinstance(answer, tuple):  # an answer set's symbols, read now
            answer = read_answers(answer)[0][s.id]  # type: ignore[attr-defined]
        return _explanation(spec, s, answer, outputs, inputs)  # type: ignore[arg-type]


def _explanation(
    spec: StrategySpec,
    s: Scenario,
    answer: Answer,
    outputs: Mapping[str, str],
    inputs: Mapping[str, str],
) -> Explanation:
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
                    wording=spec.strategy.wording,
                    motion=s.motion,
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
        wording=spec.strategy.wording,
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
    return Explanation(tuple(candidates), summary)
