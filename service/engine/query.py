"""Decisions on demand: one strategy answering the scenarios it is asked about.

A fleet's knowledge base has too many scenarios (motions x tasks x sensor subsets) to compile
at every start, so a scenario is answered the first time it is asked. Every question gets a
fresh clingo ``Control`` holding the strategy's rules (parsed once), the facts every context
shares, and only the rankings of the motions and tasks asked about
(:class:`~slipkb.service.engine.facts.FactParts`); facts of predicates the rules never mention
are left out. The answer is the one the whole table would give: the strategies' rules read a
scenario's own motion's and task's rankings and nothing of the other contexts, and a test
checks the equality scenario by scenario for every strategy.

The designs measured on this 2-core machine, on a generated knowledge base of 100 detectors,
50 motions and 30 tasks (ranked strategy, one scenario per question):

* one grounding of every motion with the scenario as ``#external`` atoms: about 10 ms per
  question, because every solve propagates over all motions;
* a fresh program of the asked motion's and task's facts, parsed from text: about 10 ms, most
  of it parsing 65 KB of facts;
* the same with only the predicates the rules mention, parsed once into clingo's AST and added
  to each ``Control`` (this module): about 3 ms.

:class:`DecisionCache` keeps the answers, bounded; a cached question is a dict lookup.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import replace

import clingo
from slipkb.ontology.errors import KnowledgeBaseError, Problem, RuleError
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.service.engine.asp import (
    DEFAULT_TIMEOUT,
    AspResult,
    ParsedProgram,
    RuleSet,
    Statements,
    parse_facts,
    parse_program,
    solve_parsed,
)
from slipkb.service.engine.compile import (
    Answer,
    DecisionKey,
    decision_of,
    read_answers,
)
from slipkb.service.engine.explain import Term
from slipkb.service.engine.facts import FactParts, Scenario, scenario_facts
from slipkb.service.engine.strategies import StrategySpec


class ScenarioSolver:
    """One strategy over one knowledge base, answering any scenarios on demand.

    Args:
        kb: The knowledge base.
        program: The strategy's rules, parsed (:func:`~slipkb.service.engine.asp.parse_program`).
        spec: The strategy (and its argument).
        kb_hash: The content hash every decision carries.
        facts: The knowledge base's facts in parts.
        timeout: The rules' time budget for one question, in seconds.
    """

    def __init__(
        self,
        kb: KnowledgeBase,
        program: ParsedProgram,
        spec: StrategySpec,
        *,
        kb_hash: str,
        facts: FactParts,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> None:
        self.spec = spec
        self.kb_hash = kb_hash
        self.timeout = timeout
        self._program = program
        self._keep = program.predicates
        self._static = parse_facts(_only(facts.static, self._keep))
        # Every context's rankings parsed now (tens of milliseconds for a fleet), so that no
        # question pays for parsing them.
        self._parsed: dict[tuple[str, str], Statements] = {
            **{("motion", m): parse_facts(_only(text, self._keep))
               for m, text in facts.by_motion.items()},
            **{("task", t): parse_facts(_only(text, self._keep))
               for t, text in facts.by_task.items()},
        }
        self._outputs = {d.name: d.output_type for d in kb.detectors}
        self._inputs = {c.name: c.input_type for c in kb.controllers}
        # A single question is scenario 1: its possible selections, to look up in the model.
        self._probe = tuple(
            [clingo.Function("select_detector", [clingo.Number(1), clingo.Function(d)])
             for d in self._outputs]
            + [clingo.Function("select_controller", [clingo.Number(1), clingo.Function(c)])
               for c in self._inputs]
        )

    @classmethod
    def for_strategy(
        cls,
        kb: KnowledgeBase,
        rules: RuleSet,
        spec: StrategySpec,
        *,
        kb_hash: str,
        facts: FactParts,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> ScenarioSolver:
        """Parse ``spec``'s rules file (with its includes) from ``rules`` and build a solver."""
        program = parse_program(rules, (spec.strategy.file,))
        return cls(kb, program, spec, kb_hash=kb_hash, facts=facts, timeout=timeout)

    def solve(
        self, scenarios: Sequence[Scenario], *, extra: str = "", explanations: bool = True
    ) -> tuple[dict[int, Answer], list[Term]]:
        """The strategy's answer for each scenario (by id) and the ``problem/3`` atoms, in one
        clingo run over the scenarios' motions' and tasks' facts (and ``extra``, as text).

        Raises:
            RuleError: clingo refused, found no answer set, or the budget ran out (the
                message names the strategy, the number of scenarios and the budget).
        """
        symbols = self._run(scenarios, extra).symbols
        answers, atoms = read_answers(symbols, explanations=explanations)
        return {s.id: answers[s.id] for s in scenarios}, atoms

    def decisions(self, scenarios: Sequence[Scenario]) -> list[Decision]:
        """The decision of each scenario, in the order given (explanations built when read).

        Raises:
            KnowledgeBaseError: the strategy selects more than one detector or controller
                for a scenario (``coverage.lp`` checks this over a small table up front; a
                large one is checked here, as each scenario is asked).
            RuleError: as :meth:`solve`.
        """
        if len(scenarios) == 1:
            # One question (the common case): its selections looked up in the answer set,
            # the rest of it read only if its explanation is.
            s = replace(scenarios[0], id=1)
            result = self._run([s], "", probe=self._probe)
            answer = Answer()
            for atom in result.present:
                if atom.name == "select_detector":
                    answer.selected_detectors.append(atom.arguments[1].name)
                else:
                    answer.selected_controllers.append(atom.arguments[1].name)
            self._refuse_ambiguous([(s, answer)])
            symbols = result.symbols
            return [decision_of(self.spec, self.kb_hash, s, answer, self._outputs,
                                self._inputs, symbols)]
        answers, _atoms = self.solve(scenarios)
        self._refuse_ambiguous([(s, answers[s.id]) for s in scenarios])
        return [
            decision_of(self.spec, self.kb_hash, s, answers[s.id], self._outputs, self._inputs)
            for s in scenarios
        ]

    def _run(
        self, scenarios: Sequence[Scenario], extra: str, probe: Sequence[clingo.Symbol] = ()
    ) -> AspResult:
        parts = [self._static]
        parts.extend(self._part("motion", m) for m in sorted({s.motion for s in scenarios}))
        parts.extend(self._part("task", t) for t in sorted({s.task for s in scenarios}))
        try:
            result = solve_parsed(
                self._program,
                parts,
                scenario_facts(scenarios) + extra,
                arguments=self.spec.clingo_arguments(),
                timeout=self.timeout,
                probe=probe,
            )
        except RuleError as exc:
            raise over_budget(exc, self.spec, len(scenarios), self.timeout) from exc
        return result

    def _refuse_ambiguous(self, answered: Sequence[tuple[Scenario, Answer]]) -> None:
        ambiguous = [
            Problem(
                "ambiguous",
                f"strategy {self.spec.name} selects {len(a.selected_detectors)} detector(s) and "
                f"{len(a.selected_controllers)} controller(s) for {s.motion}/{s.task} with "
                f"sensors {', '.join(sorted(s.sensors)) or '(none)'}; exactly one is allowed",
                subject=s.motion,
            )
            for s, a in answered
            if len(a.selected_detectors) > 1 or len(a.selected_controllers) > 1
        ]
        if ambiguous:
            raise KnowledgeBaseError(ambiguous)

    def _part(self, kind: str, name: str) -> Statements:
        """A motion's or a task's rankings (none: a context nothing is ranked for)."""
        return self._parsed.get((kind, name), ())


class DecisionCache:
    """A bounded map from ``(motion, task, sensors)`` to a decision, oldest use evicted first.

    Safe to share between threads (the service's event loop and the reload thread).
    """

    def __init__(self, size: int) -> None:
        self.size = max(1, size)
        self._items: OrderedDict[DecisionKey, Decision] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: DecisionKey) -> Decision | None:
        with self._lock:
            found = self._items.get(key)
            if found is not None:
                self._items.move_to_end(key)
            return found

    def put_all(self, items: Iterable[tuple[DecisionKey, Decision]]) -> None:
        with self._lock:
            for key, decision in items:
                self._items[key] = decision
                self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def __len__(self) -> int:
        return len(self._items)


def over_budget(exc: RuleError, spec: StrategySpec, scenarios: int, budget: float) -> RuleError:
    """``exc`` with its time-budget problems said in terms a knowledge engineer can act on."""
    problems = [
        Problem(
            "asp_timeout",
            f"strategy {spec.name}: {scenarios} scenario(s) took longer than the rules' time "
            f"budget of {budget:g} s ({p.message}); give the rules more time with "
            "`slipkb serve --rules-timeout S` (or SLIPKB_RULES_TIMEOUT), or simplify them",
            file=p.file,
            line=p.line,
        )
        if p.check == "asp_timeout"
        else p
        for p in exc.problems
    ]
    return RuleError(problems)


def _only(text: str, predicates: frozenset[str]) -> str:
    """The facts of ``text`` (one per line) whose predicate is in ``predicates``."""
    return "".join(
        line + "\n"
        for line in text.splitlines()
        if line and line.partition("(")[0].rstrip(".") in predicates
    )
