"""A loaded and checked knowledge base that answers decisions: an immutable snapshot.

:func:`load_snapshot` runs the pipeline of :mod:`slipkb.service.engine.validate` (Turtle,
SHACL, extraction, rules, the structure and the strategies asked for) and refuses a knowledge
base with any problem. A :class:`Snapshot` never changes what it answers: live edits build a
new one and swap it in whole.

How a decision is answered depends on the size of the knowledge base
(:class:`~slipkb.service.engine.limits.EngineLimits`):

* **small** (the paper's): a strategy's whole table is compiled in one clingo run the first
  time the strategy is used (the default strategy's at load), and every query is a dict lookup;
* **large** (a fleet's): a scenario is answered the first time it is asked
  (:class:`~slipkb.service.engine.query.ScenarioSolver`, a few milliseconds) and kept in a
  bounded cache keyed by scenario, per strategy, in this snapshot (so per knowledge-base hash);
  :meth:`Snapshot.prepare` answers the scenarios the connected robots are in before a reload or
  a strategy swap goes live, so the swap itself is lookups.

Either way a strategy other than the ones checked at load is prepared and checked (its
coverage, :mod:`slipkb.service.engine.checks`) the first time it is used, and refused with the
problems if it fails. Explanations are built when a decision's explanation is first read.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from types import MappingProxyType

from slipkb.ontology.errors import (
    BadName,
    KnowledgeBaseError,
    UnknownNameError,
    UnknownNamesError,
)
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.service.engine import disk_cache
from slipkb.service.engine.asp import RuleSet, read_rules
from slipkb.service.engine.checks import check_strategy
from slipkb.service.engine.compile import DecisionKey, DecisionTable, compile_table
from slipkb.service.engine.facts import FactParts, Scenario, detector_sensors, kb_fact_parts
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.query import DecisionCache, ScenarioSolver
from slipkb.service.engine.strategies import StrategySet, StrategySpec, read_strategies
from slipkb.service.kb.paths import KbPaths, content_hash, kb_paths

#: A question as the hub holds it: motion, task and the sensors reported (None: all).
Question = tuple[str, str, Sequence[str] | None]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One knowledge base, checked, answering decisions (compared and hashed by identity).

    The implementation of :class:`~slipkb.ontology.model.Decider`, and the one owner of the
    check of a query's names (:meth:`check_names`).

    Attributes:
        kb: What the ontology says.
        kb_hash: Content hash of the ontology and rules files (12 hex characters).
        kb_revision: Revision number in the knowledge base's history, once accepted.
        catalog: The strategies this knowledge base declares (``rules/strategies.toml``);
            :attr:`strategies` their names, :attr:`default_strategy` the one :meth:`decide`
            uses when given none.
        paths: Where the knowledge base was read from.
        rules: The checked rules.
        facts: The knowledge base's facts, in parts.
        limits: The engine's budgets.
        timings: Seconds per stage of loading (``load``, ``shacl``, ``compile:ranked``, ...).
    """

    kb: KnowledgeBase
    kb_hash: str
    catalog: StrategySet
    paths: KbPaths
    rules: RuleSet
    facts: FactParts
    limits: EngineLimits = field(default_factory=EngineLimits)
    timings: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: The revision of the history this snapshot was accepted as (None: not under revision
    #: control, or a candidate not accepted yet); given once, by :meth:`at_revision`.
    kb_revision: int | None = None
    # Per strategy spec, prepared on first use; a cache of answers, not state.
    _answers: dict[str, _StrategyAnswers] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _motions: frozenset[str] = field(init=False, repr=False)
    _tasks: frozenset[str] = field(init=False, repr=False)
    _sensors: frozenset[str] = field(init=False, repr=False)
    _detector_sensors: frozenset[str] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_motions", frozenset(m.name for m in self.kb.motion_contexts))
        object.__setattr__(self, "_tasks", frozenset(t.name for t in self.kb.task_contexts))
        object.__setattr__(self, "_sensors", frozenset(s.name for s in self.kb.sensors))
        object.__setattr__(self, "_detector_sensors", frozenset(detector_sensors(self.kb)))

    @property
    def strategies(self) -> tuple[str, ...]:
        """The names of the strategies this knowledge base declares."""
        return self.catalog.names

    @property
    def default_strategy(self) -> str:
        """The strategy :meth:`decide` uses when given none."""
        return self.catalog.default

    def parse_spec(self, name: str) -> StrategySpec:
        """``name`` (``ranked``, ``fixed:force_slip_detector``) as one of this knowledge
        base's strategies, its argument checked against its detectors or controllers.

        Raises:
            UnknownNameError: unknown strategy or argument (lists the valid ones).
        """
        return self.catalog.parse_spec(
            name, (d.name for d in self.kb.detectors), (c.name for c in self.kb.controllers)
        )

    @property
    def tables(self) -> Mapping[str, DecisionTable]:
        """The whole tables compiled so far, by strategy spec (small knowledge bases)."""
        return MappingProxyType(
            {name: a.table for name, a in self._answers.items() if a.table is not None}
        )

    def table(self, strategy: str | None = None) -> DecisionTable:
        """The whole decision table of ``strategy`` (for a large knowledge base, computed now:
        one clingo run per motion context, which may take its time).

        Raises:
            UnknownNameError: unknown strategy or detector (lists the valid ones).
            KnowledgeBaseError: the strategy fails its checks.
        """
        return self._for(strategy).whole_table()

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision:
        """The decision for a context: a lookup, or answered now and kept.

        A valid query asked before costs a lookup: the names are checked only when it misses
        (and for sensors, one subset test), through :meth:`check_names`.

        Args:
            motion: Motion context name.
            task: Task context name.
            sensors: Sensors delivering data; None means all of the robot's detector sensors.
                Sensors no detector uses (``joint_state_sensor``) are ignored.
            strategy: Strategy spec; None for :attr:`default_strategy`.

        Raises:
            UnknownNamesError: unknown motion, task or sensors, every one located by field;
                reported before a bad strategy, as ``POST /v1/decide`` always did.
            UnknownNameError: unknown strategy or detector of a spec (lists the valid ones).
            KnowledgeBaseError: the strategy, first used now, fails its checks.
            RuleError: the rules ran out of their time budget on this scenario.
        """
        try:
            answers = self._for(strategy)
        except UnknownNameError:
            self.check_names(motion, task, sensors)  # the query's own names come first
            raise
        if sensors is None:
            available = self._detector_sensors
        else:
            given = frozenset(sensors)
            if not given <= self._sensors:
                self.check_names(motion, task, _listed(sensors, given))
            available = given & self._detector_sensors
        key = (motion, task, available)
        found = answers.lookup(key)
        if found is not None:
            return found
        self.check_names(motion, task)  # the sensors passed the test above
        return answers.answer([key])[0]

    def prepare(self, questions: Iterable[Question], strategy: str | None = None) -> None:
        """Check ``strategy`` if it is new, and answer ``questions`` now (their names are not
        checked: those that name nothing of this knowledge base are left out).

        Called before a new knowledge base or strategy goes live, off the event loop, so
        that switching every robot to it is lookups.

        Raises:
            UnknownNameError: unknown strategy or detector of a spec.
            KnowledgeBaseError: the strategy fails its checks.
        """
        answers = self._for(strategy)
        keys = []
        for motion, task, sensors in questions:
            if motion not in self._motions or task not in self._tasks:
                continue
            given = self._detector_sensors if sensors is None else frozenset(sensors)
            if given <= self._sensors:
                keys.append((motion, task, given & self._detector_sensors))
        answers.answer(keys)

    def check_names(
        self,
        motion: str | None = None,
        task: str | None = None,
        sensors: Iterable[str] | None = None,
    ) -> None:
        """Check a query's names against the knowledge base; None skips a field.

        The one name check of slipkb: :meth:`decide` makes it on a miss, the hub where there
        is nothing to decide yet (a robot whose task or motion is not known).

        Raises:
            UnknownNamesError: every name the knowledge base does not have, located by field
                (``motion``, ``task``, ``sensors.N`` with N the index as given) with the
                valid names.
        """
        bad: list[BadName] = []
        if motion is not None and motion not in self._motions:
            bad.append(BadName("motion", "motion context", motion, tuple(sorted(self._motions))))
        if task is not None and task not in self._tasks:
            bad.append(BadName("task", "task context", task, tuple(sorted(self._tasks))))
        for i, name in enumerate(sensors or ()):
            if name not in self._sensors:
                bad.append(BadName(f"sensors.{i}", "sensor", name, tuple(sorted(self._sensors))))
        if bad:
            raise UnknownNamesError(bad)

    def at_revision(self, number: int) -> Snapshot:
        """Name the revision this snapshot went live as (once: the store numbered it after
        the snapshot passed the gate, and what it answers does not depend on the number)."""
        if self.kb_revision is not None and self.kb_revision != number:
            raise ValueError(f"snapshot is revision {self.kb_revision} already, not {number}")
        object.__setattr__(self, "kb_revision", number)
        return self

    def motions(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.kb.motion_contexts)

    def tasks(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.kb.task_contexts)

    def adopt(self, name: str, table: DecisionTable | None) -> None:
        """Take a strategy already checked at load (and its whole table, if compiled then);
        a large knowledge base gets its solver now, so no question pays for building it."""
        spec = self.parse_spec(name)
        answers = _StrategyAnswers(self, spec, table)
        if table is None and not self.limits.small(self.kb):
            answers.solver()
        with self._lock:
            self._answers[spec.name] = answers

    def _for(self, strategy: str | None) -> _StrategyAnswers:
        name = strategy or self.default_strategy
        found = self._answers.get(name)
        if found is not None:
            return found
        spec = self.parse_spec(name)
        with self._lock:
            found = self._answers.get(spec.name)
            if found is None:
                found = _StrategyAnswers.checked(self, spec)
                self._answers[spec.name] = found
            if name != spec.name:
                self._answers[name] = found
            return found


class _StrategyAnswers:
    """One strategy's answers in one snapshot: a whole table, or a solver and a cache."""

    def __init__(self, snapshot: Snapshot, spec: StrategySpec, table: DecisionTable | None):
        self._snapshot = snapshot
        self.spec = spec
        self._table = table
        #: A small knowledge base checked earlier (the disk cache) compiles its table on first use.
        self._compile = table is None and snapshot.limits.small(snapshot.kb)
        self._cache = DecisionCache(snapshot.limits.cache_size)
        self._solver: ScenarioSolver | None = None
        self._lock = threading.Lock()

    @property
    def table(self) -> DecisionTable | None:
        """The whole table of a small knowledge base (None for a large one)."""
        if self._compile:
            with self._lock:
                if self._compile:
                    s = self._snapshot
                    self._table = compile_table(
                        s.kb, s.rules, self.spec, kb_hash=s.kb_hash, facts=s.facts.text,
                        timeout=s.limits.rules_timeout,
                    ).table
                    self._compile = False
        return self._table

    @classmethod
    def checked(cls, snapshot: Snapshot, spec: StrategySpec) -> _StrategyAnswers:
        """Prepare ``spec`` for first use: its checks, and its whole table when small.

        Raises:
            KnowledgeBaseError: the strategy fails its checks (problems located where known).
        """
        s = snapshot
        check = check_strategy(
            s.kb, s.rules, spec, kb_hash=s.kb_hash, facts=s.facts, limits=s.limits
        )
        if check.problems:
            raise KnowledgeBaseError(check.problems)
        answers = cls(snapshot, spec, check.compiled.table if check.compiled else None)
        if check.compiled is None:
            answers.solver()  # no question pays for building it
        return answers

    def lookup(self, key: DecisionKey) -> Decision | None:
        table = self.table
        if table is not None:
            return table.decisions.get(key)
        return self._cache.get(key)

    def answer(self, keys: Sequence[DecisionKey]) -> list[Decision]:
        """The decisions of ``keys``, solving those not known yet in one run per motion."""
        out: dict[DecisionKey, Decision] = {}
        missing: list[DecisionKey] = []
        for key in keys:
            found = self.lookup(key)
            if found is not None:
                out[key] = found
            elif key not in missing:
                missing.append(key)
        full = self._snapshot._detector_sensors
        by_motion: dict[str, list[DecisionKey]] = {}
        for key in missing:
            by_motion.setdefault(key[0], []).append(key)
        for group in by_motion.values():
            scenarios = [
                Scenario(i + 1, m, t, sensors, sensors == full)
                for i, (m, t, sensors) in enumerate(group)
            ]
            decisions = self.solver().decisions(scenarios)
            pairs = list(zip(group, decisions, strict=True))
            self._cache.put_all(pairs)
            out.update(pairs)
        return [out[key] for key in keys]

    def whole_table(self) -> DecisionTable:
        table = self.table
        if table is not None:
            return table
        kb = self._snapshot.kb
        sensors = sorted(self._snapshot._detector_sensors)
        subsets = [
            frozenset(c) for n in range(len(sensors), -1, -1) for c in combinations(sensors, n)
        ]
        keys = [(m.name, t.name, s) for m in kb.motion_contexts for t in kb.task_contexts
                for s in subsets]
        decisions = dict(zip(keys, self.answer(keys), strict=True))
        return DecisionTable(
            self.spec.name, self._snapshot.kb_hash, frozenset(sensors),
            MappingProxyType(decisions),
        )

    def solver(self) -> ScenarioSolver:
        if self._solver is None:
            with self._lock:
                if self._solver is None:
                    s = self._snapshot
                    self._solver = ScenarioSolver.for_strategy(
                        s.kb, s.rules, self.spec, kb_hash=s.kb_hash, facts=s.facts,
                        timeout=s.limits.rules_timeout,
                    )
        return self._solver


def _listed(sensors: Iterable[str], given: frozenset[str]) -> Iterable[str]:
    """The sensors as given, for indices in errors (sorted when the caller gave no order)."""
    return sensors if isinstance(sensors, Sequence) else sorted(given)


def load_snapshot(
    kb_dir: Path | str | None = None,
    *,
    reasoner: bool = False,
    strategies: Iterable[str] | None = None,
    limits: EngineLimits | None = None,
    cache: bool = True,
    every_strategy: bool = False,
) -> Snapshot:
    """Load and check a knowledge base, ready to answer.

    Args:
        kb_dir: Folder with ``ontology/`` and ``rules/``; None for the packaged knowledge base.
        reasoner: Also require OWL consistency from HermiT (slow: starts a JVM). The disk
            cache is not read then (it does not say whether HermiT passed a knowledge base),
            but what passed is kept there: the sandbox's gate runs HermiT and this process
            then takes the result from the cache instead of loading it again itself.
        strategies: The strategy specs checked (and, when small, compiled) now; default: the
            knowledge base's default strategy. Others are checked when first used.
        limits: The engine's budgets.
        cache: Take an unchanged knowledge base that passed the gate before from the disk
            cache (:mod:`slipkb.service.engine.disk_cache`), and keep this one there.
        every_strategy: Also check every strategy the knowledge base declares (the gate's
            child does, so a later strategy swap takes it as checked).

    Raises:
        KnowledgeBaseError: with every located problem found (RuleError for rules problems).
        UnknownNameError: a strategy spec that does not exist.
    """
    limits = limits or EngineLimits()
    paths = kb_paths(kb_dir)
    # The strategies are the knowledge base's own: read (a small TOML file) before anything
    # else, so an unknown name is refused before the slow stages. A NAME:ARG argument is
    # checked against the detectors once they are read (adopt).
    catalog = read_strategies(paths.rules_dir, limits.files)
    names = list(strategies) if strategies is not None else [catalog.default]
    if every_strategy:
        names = list(dict.fromkeys([*names, *catalog.names]))
    specs = {name: catalog.parse_spec(name) for name in names}
    if cache and not reasoner:
        kb_hash = content_hash(paths, limits.files)
        cached = disk_cache.read(kb_hash)
        if cached is not None:
            return _from_cache(cached, kb_hash, paths, limits, catalog)
    from slipkb.service.engine.validate import check_kb  # rdflib, pySHACL: only when needed

    report = check_kb(kb_dir, reasoner=reasoner, strategies=specs, limits=limits)
    if report.problems:
        raise KnowledgeBaseError(report.problems)
    if report.kb is None or report.rules is None or report.paths is None or report.facts is None:
        raise KnowledgeBaseError([])  # unreachable: a stage that did not run reported why
    snapshot = Snapshot(
        kb=report.kb,
        kb_hash=report.kb_hash,
        catalog=catalog,
        paths=report.paths,
        rules=report.rules,
        facts=report.facts,
        limits=report.limits,
        timings=report.timings,
    )
    for name in report.checked:
        compiled = report.compiled.get(name)
        snapshot.adopt(name, compiled.table if compiled is not None else None)
    if cache:
        disk_cache.write(report.kb_hash, report.kb, report.checked)
    return snapshot


def _from_cache(
    cached: disk_cache.Cached, kb_hash: str, paths: KbPaths, limits: EngineLimits,
    catalog: StrategySet,
) -> Snapshot:
    """A snapshot of a knowledge base that passed the gate before, unchanged since."""
    started = time.perf_counter()
    facts, problems = kb_fact_parts(cached.kb)
    rules = read_rules(paths.rules_dir, limits.files)
    if problems:  # pragma: no cover - it passed the gate with the same content
        raise KnowledgeBaseError(problems)
    snapshot = Snapshot(
        kb=cached.kb,
        kb_hash=kb_hash,
        catalog=catalog,
        paths=paths,
        rules=rules,
        facts=facts,
        limits=limits,
        timings=MappingProxyType({"cache": time.perf_counter() - started}),
    )
    for name in cached.checked:
        snapshot.adopt(name, None)
    return snapshot
