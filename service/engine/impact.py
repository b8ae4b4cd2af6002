"""What a change of the knowledge base changes: decisions before and after, side by side.

:func:`decision_diff` compares two snapshots under one strategy. A small knowledge base is
compared over its whole decision table (every motion, task and sensor set: ``scope`` "all");
a large one over the scenarios asked (the robots' and the planners' questions: ``scope``
"asked"), since its table would take one clingo run per motion context.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from slipkb.ontology.errors import SlipkbError
from slipkb.ontology.model import Decision
from slipkb.service.engine.compile import DecisionKey
from slipkb.service.engine.snapshot import Question, Snapshot

#: (detector, controller) of one decision; None where nothing fits or the context is gone.
Choice = tuple[str | None, str | None] | None


@dataclass(frozen=True)
class DecisionChange:
    """One scenario whose detector or controller changes."""

    motion: str
    task: str
    sensors: tuple[str, ...]
    before: Choice
    after: Choice

    def to_json(self) -> dict[str, object]:
        return {
            "motion": self.motion,
            "task": self.task,
            "sensors": list(self.sensors),
            "before": choice_json(self.before),
            "after": choice_json(self.after),
        }


@dataclass(frozen=True)
class DecisionDiff:
    """The scenarios whose decision changes under ``strategy``, out of ``compared``."""

    strategy: str
    scope: str  # "all" (the whole table) or "asked" (the questions given)
    compared: int
    changes: tuple[DecisionChange, ...]

    def to_json(self) -> dict[str, object]:
        return {
            "strategy": self.strategy,
            "scope": self.scope,
            "compared": self.compared,
            "changed": [c.to_json() for c in self.changes],
        }


def decision_diff(
    old: Snapshot, new: Snapshot, strategy: str, questions: Iterable[Question] = ()
) -> DecisionDiff:
    """The decisions that differ between ``old`` and ``new`` under ``strategy``."""
    if old.limits.small(old.kb) and new.limits.small(new.kb):
        before = _table(old, strategy)
        after = _table(new, strategy)
        scope = "all"
    else:
        asked = list(questions)
        before = _asked(old, strategy, asked)
        after = _asked(new, strategy, asked)
        scope = "asked"
    keys = sorted(before.keys() | after.keys(), key=lambda k: (k[0], k[1], sorted(k[2])))
    changes = tuple(
        DecisionChange(k[0], k[1], tuple(sorted(k[2])), before.get(k), after.get(k))
        for k in keys
        if before.get(k) != after.get(k)
    )
    return DecisionDiff(strategy, scope, len(keys), changes)


def choice(decision: Decision | None) -> Choice:
    return None if decision is None else (decision.detector, decision.controller)


def _table(snapshot: Snapshot, strategy: str) -> dict[DecisionKey, Choice]:
    try:
        table = snapshot.table(strategy)
    except SlipkbError:
        return {}  # the strategy does not exist in this knowledge base: every answer is gone
    return {key: choice(d) for key, d in table.decisions.items()}


def _asked(
    snapshot: Snapshot, strategy: str, questions: Sequence[Question]
) -> dict[DecisionKey, Choice]:
    out: dict[DecisionKey, Choice] = {}
    for motion, task, sensors in questions:
        try:
            d = snapshot.decide(motion, task, sensors, strategy)
        except SlipkbError:
            continue  # a context this knowledge base does not have
        out[(d.motion, d.task, d.sensors)] = choice(d)
    return out


def choice_json(c: Choice) -> dict[str, str | None] | None:
    return None if c is None else {"detector": c[0], "controller": c[1]}
