"""A :class:`KnowledgeBase` as clingo facts (the predicates ``rules/interface.lp`` declares).

Every name becomes an ASP constant, so it must look like one: a lower-case letter followed by
letters, digits or underscores (the IRI local names of the ontology do). A name that does not is
reported as a :class:`Problem` rather than quoted, so one thing keeps one name everywhere.
ASP has no reals: rates are exported as integers per mille (``Ranking.fp_permille``), the one
place where they are converted.

The facts come in parts (:class:`FactParts`): what holds in every context, and the rankings of
each motion context and of each task context. A query about one context needs only its own
motion's and task's part (:mod:`slipkb.service.engine.query`), which is what keeps a query's
program small however many contexts the knowledge base has.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.ontology.model import KnowledgeBase

_CONSTANT = re.compile(r"[a-z][A-Za-z0-9_]*")
_RESERVED = frozenset({"not"})


@dataclass(frozen=True)
class Scenario:
    """One context the decision table covers: an id for ASP plus what it stands for."""

    id: int
    motion: str
    task: str
    sensors: frozenset[str]
    all_sensors: bool


def is_constant(name: str) -> bool:
    """Whether ``name`` can be written as an ASP constant as it is."""
    return bool(_CONSTANT.fullmatch(name)) and name not in _RESERVED


@dataclass(frozen=True)
class FactParts:
    """A knowledge base's facts, split by the context they are about.

    Attributes:
        static: Everything that does not depend on a context: types, sensors, components,
            detectors and their graphs, controllers, the contexts themselves and task costs.
        by_motion: Per motion context, the detectors' ranks and measured rates for it.
        by_task: Per task context, the controllers' ranks for it.
    """

    static: str
    by_motion: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    by_task: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def text(self) -> str:
        """Every fact: the program of a whole decision table."""
        return self.static + "".join(self.by_motion.values()) + "".join(self.by_task.values())


class _Writer:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.problems: list[Problem] = []
        self._bad: set[str] = set()
        self.by_motion: dict[str, list[str]] = {}
        self.by_task: dict[str, list[str]] = {}

    def name(self, value: str, what: str) -> str:
        if not is_constant(value) and value not in self._bad:
            self._bad.add(value)
            self.problems.append(
                Problem(
                    "asp_name",
                    f"{what} name {value!r} is not a valid ASP constant; use a local name that "
                    "starts with a lower-case letter and has only letters, digits and '_'",
                    subject=value,
                )
            )
        return value

    def fact(self, predicate: str, *args: str | int) -> None:
        self.lines.append(f"{predicate}({','.join(str(a) for a in args)}).")

    def about(
        self, part: dict[str, list[str]], context: str, predicate: str, *args: str | int
    ) -> None:
        """A fact that only the queries about ``context`` read."""
        part.setdefault(context, []).append(f"{predicate}({','.join(str(a) for a in args)}).")


def kb_facts(kb: KnowledgeBase) -> str:
    """The knowledge base as facts.

    Raises:
        KnowledgeBaseError: a name is not a valid ASP constant (one Problem per name).
    """
    parts, problems = kb_fact_parts(kb)
    if problems:
        raise KnowledgeBaseError(problems)
    return parts.text


def kb_facts_checked(kb: KnowledgeBase) -> tuple[str, list[Problem]]:
    """The knowledge base as facts, plus a Problem for every name ASP cannot take as is."""
    parts, problems = kb_fact_parts(kb)
    return parts.text, problems


def kb_fact_parts(kb: KnowledgeBase) -> tuple[FactParts, list[Problem]]:
    """The knowledge base's facts in parts, plus a Problem for every name ASP cannot take."""
    w = _Writer()
    n = w.name
    for t in kb.data_types:
        w.fact("data_type", n(t.name, "data type"))
        for parent in t.parents:
            w.fact("specialises", t.name, n(parent, "data type"))
        if t.directional:
            w.fact("directional", t.name)
    for s in kb.sensors:
        w.fact("sensor", n(s.name, "sensor"))
    for robot in kb.robots:
        for s_name in robot.sensors:
            w.fact("robot_sensor", n(s_name, "sensor"))
    for c in kb.components:
        w.fact("component", n(c.name, "component"), c.kind)
        for p in c.ports:
            w.fact("port", c.name, n(p.name, "port"), p.direction, n(p.data_type, "data type"))
    for d in kb.detectors:
        w.fact("detector", n(d.name, "detector"))
        w.fact("produces", d.name, n(d.output_type, "data type"))
        w.fact("output", d.name, n(d.output_component, "component"), n(d.output_port, "port"))
        for x in d.components:
            w.fact("graph_node", d.name, n(x, "component"))
        for s_name in sorted(d.sensors):
            w.fact("needs_sensor", d.name, n(s_name, "sensor"))
        for e in d.connections:
            w.fact(
                "connection",
                d.name,
                n(e.source, "component"),
                n(e.source_port, "port"),
                n(e.target, "component"),
                n(e.target_port, "port"),
            )
    for ctl in kb.controllers:
        w.fact("controller", n(ctl.name, "controller"))
        w.fact("consumes", ctl.name, n(ctl.input_type, "data type"))
    for m in kb.motion_contexts:
        w.fact("motion", n(m.name, "motion context"))
    for task in kb.task_contexts:
        w.fact("task", n(task.name, "task context"))
        w.fact("miss_cost", task.name, int(task.miss_cost))
        w.fact("false_alarm_cost", task.name, int(task.false_alarm_cost))
    for r in kb.detector_rankings:
        subject, context = n(r.subject, "detector"), n(r.context, "motion context")
        w.about(w.by_motion, context, "detector_rank", subject, context, int(r.rank))
        if r.fp_permille is not None:
            w.about(w.by_motion, context, "detector_fp", subject, context, r.fp_permille)
        if r.tp_permille is not None:
            w.about(w.by_motion, context, "detector_tp", subject, context, r.tp_permille)
    for r in kb.controller_rankings:
        subject, context = n(r.subject, "controller"), n(r.context, "task context")
        w.about(w.by_task, context, "controller_rank", subject, context, int(r.rank))
    parts = FactParts(
        static="\n".join(w.lines) + "\n",
        by_motion=MappingProxyType({k: "\n".join(v) + "\n" for k, v in w.by_motion.items()}),
        by_task=MappingProxyType({k: "\n".join(v) + "\n" for k, v in w.by_task.items()}),
    )
    return parts, w.problems


def scenario_facts(scenarios: Iterable[Scenario]) -> str:
    """The contexts to decide, as ``scenario/1``, ``scenario_motion/2``, ... facts."""
    lines: list[str] = []
    for s in scenarios:
        lines.append(f"scenario({s.id}). scenario_motion({s.id},{s.motion}). "
                     f"scenario_task({s.id},{s.task}).")
        lines.extend(f"available({s.id},{name})." for name in sorted(s.sensors))
        if s.all_sensors:
            lines.append(f"all_sensors({s.id}).")
    return "\n".join(lines) + "\n"


def detector_sensors(kb: KnowledgeBase) -> tuple[str, ...]:
    """The robot's sensors that are roots of some detector (what a scenario may lack).

    With no robot in the knowledge base, every sensor a detector needs counts as the robot's.
    """
    needed = {s for d in kb.detectors for s in d.sensors}
    if kb.robots:
        owned = {s for robot in kb.robots for s in robot.sensors}
        needed &= owned
    return tuple(sorted(needed))


def names(items: Sequence[object]) -> list[str]:
    """The ``name`` of each item (for error messages that list what is valid)."""
    return [str(getattr(item, "name", item)) for item in items]
