"""The consistency checks, at every size: structure once, each strategy's promises, root causes.

* **Structure** (``rules/consistency.lp``: port types, graph shapes, rankings) does not depend
  on a strategy or a scenario: it runs once, over the facts alone.
* **A strategy's promises** (``rules/coverage.lp``: one selection per scenario; for a complete
  strategy, a selection for every (motion, task) pair with all sensors present) run with the
  strategy: over the whole decision table when the knowledge base is small (the table is
  compiled anyway), otherwise over the scenarios with all sensors present, one program per
  motion context (:class:`~slipkb.service.engine.query.ScenarioSolver`); the other sensor
  subsets of a large knowledge base are checked when a query asks for them, and a query whose
  answer has two selections is refused then.
* **Root causes.** A hole in the coverage usually has one cause shared by many pairs and by
  every strategy: a task with no ranked controller, a motion with no ranked detector, detectors
  the robot's sensors cannot run (:mod:`slipkb.service.engine.links`, reported once by
  ``slipkb validate``), or a ranked name that is unknown, ``unfed`` or ``unconsumable``
  (``consistency.lp``). :func:`root_causes` leaves the holes these explain out, reports a cause
  left for one strategy (a task whose controllers consume what no detector ranked for any
  motion produces, a motion whose detectors feed no task) once at the context's line, and only
  the remaining pairs one by one.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

from slipkb.ontology.errors import Problem
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import DEFAULT_TIMEOUT, RuleSet, parse_program, solve
from slipkb.service.engine.compile import (
    CONSISTENCY_FILE,
    COVERAGE_FILE,
    CompileResult,
    Locator,
    Uncovered,
    compile_table,
    located,
    problems_of,
)
from slipkb.service.engine.explain import parse_term
from slipkb.service.engine.facts import FactParts, Scenario, detector_sensors
from slipkb.service.engine.limits import EngineLimits, table_scenarios
from slipkb.service.engine.links import explained
from slipkb.service.engine.query import ScenarioSolver
from slipkb.service.engine.strategies import StrategySpec


@dataclass(frozen=True)
class StrategyCheck:
    """What checking one strategy found: problems (root causes first), the scenarios checked,
    and for a small knowledge base the whole table compiled on the way."""

    problems: tuple[Problem, ...]
    scenarios: int
    compiled: CompileResult | None = None


def check_strategy(
    kb: KnowledgeBase,
    rules: RuleSet,
    spec: StrategySpec,
    *,
    kb_hash: str,
    facts: FactParts,
    limits: EngineLimits,
    locate: Locator | None = None,
) -> StrategyCheck:
    """``coverage.lp`` with ``spec``: over the whole table when ``kb`` is small (the table is
    kept), else over the scenarios with all sensors (:func:`check_strategy_by_motion`).

    Raises:
        RuleError: clingo refused the rules or ran out of the budget.
    """
    if not limits.small(kb):
        return check_strategy_by_motion(
            kb, rules, spec, kb_hash=kb_hash, facts=facts, locate=locate,
            timeout=limits.rules_timeout,
        )
    result = compile_table(
        kb, rules, spec, kb_hash=kb_hash, facts=facts.text, timeout=limits.rules_timeout,
        locate=locate,
    )
    problems = (*root_causes(kb, spec.name, result.uncovered, locate), *result.problems)
    return StrategyCheck(problems, table_scenarios(kb), result)


def structure_problems(
    kb: KnowledgeBase,
    rules: RuleSet,
    facts: FactParts,
    *,
    locate: Locator | None = None,
    timeout: float = DEFAULT_TIMEOUT,
) -> tuple[Problem, ...]:
    """``consistency.lp`` over the facts: every structural problem, located.

    Raises:
        RuleError: clingo refused the file or ran out of the budget.
    """
    result = solve(rules, (CONSISTENCY_FILE,), facts.text, timeout=timeout)
    atoms = [parse_term(str(sym)) for sym in result.symbols if sym.match("problem", 3)]
    problems, _uncovered = problems_of(atoms, kb, "", locate)
    return problems


def check_strategy_by_motion(
    kb: KnowledgeBase,
    rules: RuleSet,
    spec: StrategySpec,
    *,
    kb_hash: str,
    facts: FactParts,
    locate: Locator | None = None,
    timeout: float = DEFAULT_TIMEOUT,
) -> StrategyCheck:
    """``coverage.lp`` with ``spec`` over every scenario with all sensors, a motion at a time.

    Raises:
        RuleError: clingo refused the rules or ran out of the budget (per motion).
    """
    program = parse_program(rules, (spec.strategy.file, COVERAGE_FILE))
    solver = ScenarioSolver(kb, program, spec, kb_hash=kb_hash, facts=facts, timeout=timeout)
    full = frozenset(detector_sensors(kb))
    found: list[Problem] = []
    uncovered: list[Uncovered] = []
    checked = 0
    extra = "require_coverage.\n" if spec.strategy.complete else ""
    for motion in kb.motion_contexts:
        group = [
            Scenario(i + 1, motion.name, task.name, full, True)
            for i, task in enumerate(kb.task_contexts)
        ]
        if not group:
            continue
        # Selections and problems only; RuleError names the budget.
        _answers, atoms = solver.solve(group, extra=extra, explanations=False)
        problems, holes = problems_of(atoms, kb, spec.name, locate)
        found.extend(problems)
        uncovered.extend(holes)
        checked += len(group)
    causes = root_causes(kb, spec.name, uncovered, locate)
    return StrategyCheck(tuple([*causes, *_unique(found)]), checked)


def root_causes(
    kb: KnowledgeBase,
    strategy: str,
    uncovered: Iterable[Uncovered],
    locate: Locator | None = None,
) -> list[Problem]:
    """Coverage holes as problems: each shared cause once, the remaining pairs one by one.

    Holes in a context :func:`~slipkb.service.engine.links.explained` accounts for are left
    out: their cause is reported once, whatever the strategy, by the links and structure checks.

    Args:
        kb: The knowledge base.
        strategy: The strategy that left the holes (named in the messages).
        uncovered: ``(motion, task, no_detector | no_controller)`` of every hole.
        locate: Finds the file and line of a context.
    """
    holes = sorted(set(uncovered))
    if not holes:
        return []
    known = explained(kb)
    holes = [h for h in holes if h[0] not in known.motions and h[1] not in known.tasks]
    motions = [m.name for m in kb.motion_contexts if m.name not in known.motions]
    tasks = [t.name for t in kb.task_contexts if t.name not in known.tasks]
    by_task: dict[str, set[str]] = defaultdict(set)
    by_motion: dict[str, set[str]] = defaultdict(set)
    for motion, task, _what in holes:
        by_task[task].add(motion)
        by_motion[motion].add(task)
    problems: list[Problem] = []
    explained_tasks: set[str] = set()
    explained_motions: set[str] = set()
    for task in tasks:
        if task not in by_task:
            continue
        if by_task[task] == set(motions) and len(motions) > 1:
            consumes = sorted(
                {c.input_type for c in kb.controllers
                 for r in kb.controller_rankings if r.subject == c.name and r.context == task}
            )
            problems.append(_at_subject(Problem(
                "coverage",
                f"strategy {strategy} has no admissible detector for task {task} in any motion "
                f"context: no detector ranked for a motion and usable with the robot's sensors "
                f"produces what its controllers consume ({', '.join(consumes) or 'nothing'})",
                subject=task,
            ), locate))
            explained_tasks.add(task)
    for motion in motions:
        left = by_motion.get(motion, set()) - explained_tasks
        if not left:
            continue
        if left == set(tasks) - explained_tasks and len(tasks) > 1:
            problems.append(_at_subject(Problem(
                "coverage",
                f"strategy {strategy} has no admissible detector for motion {motion} in any task "
                f"context: the detectors ranked for it need sensors the robot lacks or produce "
                f"what no task's controllers consume",
                subject=motion,
            ), locate))
            explained_motions.add(motion)
    for motion, task, what in holes:
        if task in explained_tasks or motion in explained_motions:
            continue
        kind = "detector" if what == "no_detector" else "controller"
        problem = Problem(
            "coverage",
            f"strategy {strategy} has no admissible {kind} for motion {motion} and task "
            f"{task} with all sensors present",
            subject=motion,
        )
        problems.append(located(problem, (motion, task), locate))
    return problems


def _at_subject(problem: Problem, locate: Locator | None) -> Problem:
    return located(problem, (problem.subject or "",), locate)


def _unique(problems: Iterable[Problem]) -> list[Problem]:
    return sorted(set(problems), key=lambda p: (p.check, p.subject or "", p.message))
