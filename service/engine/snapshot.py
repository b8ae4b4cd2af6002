"""A loaded, checked and compiled knowledge base: an immutable snapshot.

:func:`load_snapshot` runs the whole pipeline of :mod:`slipkb.service.engine.validate` (Turtle,
SHACL, extraction, rules, every strategy compiled with the consistency checks) and refuses a
knowledge base with any problem. A :class:`Snapshot` never changes: live edits build a new one
and swap it in whole. Answering a query is a dict lookup in a compiled :class:`DecisionTable`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from slipkb.ontology.errors import (
    BadName,
    KnowledgeBaseError,
    UnknownNameError,
    UnknownNamesError,
)
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.service.engine.asp import RuleSet
from slipkb.service.engine.compile import DecisionTable, compile_table
from slipkb.service.engine.strategies import DEFAULT_STRATEGY, STRATEGIES, parse_spec
from slipkb.service.engine.validate import check_kb
from slipkb.service.kb.paths import KbPaths


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One knowledge base, checked and compiled (compared and hashed by identity).

    The implementation of :class:`~slipkb.ontology.model.Decider`, and the one owner of the
    check of a query's names (:meth:`check_names`).

    Attributes:
        kb: What the ontology says.
        kb_hash: Content hash of the ontology and rules files (12 hex characters).
        strategies: The registered strategy names, each compiled.
        default_strategy: The strategy :meth:`decide` uses when given none (``ranked``).
        tables: The compiled decision table of each registered strategy.
        paths: Where the knowledge base was read from.
        timings: Seconds per stage of loading (``load``, ``shacl``, ``compile:ranked``, ...).
    """

    kb: KnowledgeBase
    kb_hash: str
    strategies: tuple[str, ...]
    default_strategy: str
    tables: Mapping[str, DecisionTable]
    paths: KbPaths
    rules: RuleSet
    facts: str
    timings: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    # Tables of argument specs (fixed:NAME), compiled on first use; a cache, not state.
    _extra: dict[str, DecisionTable] = field(default_factory=dict, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    _motions: frozenset[str] = field(init=False, repr=False, compare=False)
    _tasks: frozenset[str] = field(init=False, repr=False, compare=False)
    _sensors: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_motions", frozenset(m.name for m in self.kb.motion_contexts))
        object.__setattr__(self, "_tasks", frozenset(t.name for t in self.kb.task_contexts))
        object.__setattr__(self, "_sensors", frozenset(s.name for s in self.kb.sensors))

    def table(self, strategy: str | None = None) -> DecisionTable:
        """The decision table of ``strategy`` (a registered name or ``fixed:DETECTOR``).

        Raises:
            UnknownNameError: unknown strategy or detector (lists the valid ones).
        """
        name = strategy or self.default_strategy
        found = self.tables.get(name) or self._extra.get(name)
        if found is not None:
            return found
        spec = parse_spec(name, (d.name for d in self.kb.detectors))
        if spec.name in self.tables:
            return self.tables[spec.name]
        with self._lock:
            if spec.name not in self._extra:
                result = compile_table(
                    self.kb, self.rules, spec, kb_hash=self.kb_hash, facts=self.facts
                )
                self._extra[spec.name] = result.table
            return self._extra[spec.name]

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision:
        """The decision for a context: a dict lookup in the compiled table.

        A valid query costs the lookup and nothing more: the names are checked only when the
        lookup misses (and for sensors, one subset test), through :meth:`check_names`.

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
        """
        try:
            table = self.table(strategy)
        except UnknownNameError:
            self.check_names(motion, task, sensors)  # the query's own names come first
            raise
        if sensors is None:
            available = table.sensors
        else:
            given = frozenset(sensors)
            if not given <= self._sensors:
                self.check_names(motion, task, _listed(sensors, given))
            available = given & table.sensors
        decision = table.decisions.get((motion, task, available))
        if decision is not None:
            return decision
        self.check_names(motion, task)  # the sensors passed the test above
        raise KeyError((motion, task, sorted(available)))  # a table always covers every key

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

    def motions(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.kb.motion_contexts)

    def tasks(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.kb.task_contexts)


def _listed(sensors: Iterable[str], given: frozenset[str]) -> Iterable[str]:
    """The sensors as given, for indices in errors (sorted when the caller gave no order)."""
    return sensors if isinstance(sensors, Sequence) else sorted(given)


def load_snapshot(kb_dir: Path | str | None = None, *, reasoner: bool = False) -> Snapshot:
    """Load, check and compile a knowledge base.

    Args:
        kb_dir: Folder with ``ontology/`` and ``rules/``; None for the packaged knowledge base.
        reasoner: Also require OWL consistency from HermiT (slow: starts a JVM).

    Raises:
        KnowledgeBaseError: with every located problem found (RuleError for rules problems).
    """
    report = check_kb(kb_dir, reasoner=reasoner)
    if report.problems:
        raise KnowledgeBaseError(report.problems)
    if report.kb is None or report.rules is None or report.paths is None or report.facts is None:
        raise KnowledgeBaseError([])  # unreachable: a stage that did not run reported why
    tables = {name: result.table for name, result in report.compiled.items()}
    return Snapshot(
        kb=report.kb,
        kb_hash=report.kb_hash,
        strategies=tuple(STRATEGIES),
        default_strategy=DEFAULT_STRATEGY,
        tables=MappingProxyType(tables),
        paths=report.paths,
        rules=report.rules,
        facts=report.facts,
        timings=report.timings,
    )
