"""How much the engine may spend: the rules' time budget, whole tables, cached decisions."""

from __future__ import annotations

from dataclasses import dataclass, field

from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import DEFAULT_TIMEOUT
from slipkb.service.engine.facts import detector_sensors
from slipkb.service.kb.files import FileLimits


@dataclass(frozen=True)
class EngineLimits:
    """The engine's budgets (``slipkb serve`` options and ``SLIPKB_*`` settings).

    Attributes:
        rules_timeout: Wall-clock seconds one clingo run may take (grounding and solving).
        full_table: Up to this many (scenario, detector) pairs, a strategy's whole decision
            table is compiled in one run when the strategy is first used, so every query is a
            lookup (the paper's knowledge base has 240); above it, scenarios are answered
            when first asked.
        cache_size: Decisions kept per strategy when answered on demand (oldest use evicted).
        files: How large a knowledge-base file and how many files are read.
    """

    rules_timeout: float = DEFAULT_TIMEOUT
    full_table: int = 20_000
    cache_size: int = 65_536
    files: FileLimits = field(default_factory=FileLimits)

    def small(self, kb: KnowledgeBase) -> bool:
        """Whether ``kb``'s whole table is compiled rather than answered on demand."""
        return table_pairs(kb) <= self.full_table


def table_scenarios(kb: KnowledgeBase) -> int:
    """Motions x tasks x subsets of the robot's detector sensors."""
    return len(kb.motion_contexts) * len(kb.task_contexts) * 2 ** len(detector_sensors(kb))


def table_pairs(kb: KnowledgeBase) -> int:
    """(scenario, detector) pairs of the whole table: what compiling it costs."""
    return table_scenarios(kb) * max(1, len(kb.detectors))
