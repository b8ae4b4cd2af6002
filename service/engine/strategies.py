"""The selection strategies: an explicit ``name -> Strategy`` registry.

A strategy is an ASP program ``rules/<name>.lp`` that reads the facts declared in
``rules/interface.lp`` and yields ``select_detector/2``, ``select_controller/2``, ``score/3``
and ``rejected/3``. Everything clingo needs to run one (its options and constants) is stated
here, in one place. A strategy *spec* is a registered name, optionally with an argument:
``fixed:force_slip_detector`` runs ``fixed`` with another configured detector.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from slipkb.ontology.errors import UnknownNameError
from slipkb.service.engine.facts import is_constant


@dataclass(frozen=True)
class Strategy:
    """One registered strategy.

    Attributes:
        name: Registry key, also the rules file stem and the name in decisions.
        file: The rules file, inside the rules folder.
        arguments: clingo options the program needs.
        score_label: What ``score/3`` means for detectors, in words ("rank", "expected cost").
        complete: Whether it promises a selection for every (motion, task) pair with all
            sensors present (consistency.lp reports the pairs without one).
        parameter: The ``#const`` a spec argument overrides, if the strategy takes one.
        description: One line for ``slipkb strategies``.
    """

    name: str
    file: str
    arguments: tuple[str, ...]
    score_label: str
    complete: bool
    parameter: str | None
    description: str


STRATEGIES: Mapping[str, Strategy] = MappingProxyType(
    {
        "ranked": Strategy(
            name="ranked",
            file="ranked.lp",
            arguments=(),
            score_label="rank",
            complete=True,
            parameter=None,
            description="the paper's rules: best-ranked admissible detector for the motion, "
            "best-ranked consuming controller for the task",
        ),
        "expected_cost": Strategy(
            name="expected_cost",
            file="expected_cost.lp",
            # #minimize over the whole table converges reliably only core-guided.
            arguments=("--opt-strategy=usc", "--opt-mode=opt"),
            score_label="expected cost",
            complete=True,
            parameter=None,
            description="clingo optimisation: least miss_cost*(1000-tp) + false_alarm_cost*fp "
            "(per mille rates) for the task",
        ),
        "fixed": Strategy(
            name="fixed",
            file="fixed.lp",
            arguments=(),
            score_label="rank",
            complete=False,
            parameter="fixed_detector",
            description="one configured detector always (the paper's baselines); "
            "fixed:NAME picks the detector, default combined_slip_detector",
        ),
    }
)

DEFAULT_STRATEGY = "ranked"


@dataclass(frozen=True)
class StrategySpec:
    """A strategy with its argument, as a caller names it (``fixed:force_slip_detector``)."""

    strategy: Strategy
    argument: str | None = None

    @property
    def name(self) -> str:
        """The spec as written in decisions: ``ranked`` or ``fixed:force_slip_detector``."""
        if self.argument is None:
            return self.strategy.name
        return f"{self.strategy.name}:{self.argument}"

    def clingo_arguments(self) -> tuple[str, ...]:
        extra: tuple[str, ...] = ()
        if self.argument is not None and self.strategy.parameter is not None:
            extra = ("-c", f"{self.strategy.parameter}={self.argument}")
        return (*self.strategy.arguments, *extra)


def get_strategy(name: str) -> Strategy:
    """The registered strategy ``name``.

    Raises:
        UnknownNameError: not registered (the message lists the registered names).
    """
    try:
        return STRATEGIES[name]
    except KeyError:
        raise UnknownNameError("strategy", name, STRATEGIES) from None


def parse_spec(spec: str, detectors: Iterable[str] | None = None) -> StrategySpec:
    """Parse ``NAME`` or ``NAME:ARGUMENT``.

    Args:
        spec: What the caller wrote.
        detectors: The knowledge base's detector names, to check a ``fixed:NAME`` argument.

    Raises:
        UnknownNameError: unknown strategy, a strategy that takes no argument given one, or
            an argument that is not a detector of the knowledge base.
    """
    name, sep, argument = spec.strip().partition(":")
    strategy = get_strategy(name)
    if not sep:
        return StrategySpec(strategy)
    if strategy.parameter is None:
        raise UnknownNameError(
            f"strategy ({name} takes no argument)",
            spec,
            [s.name if s.parameter is None else f"{s.name}:DETECTOR" for s in STRATEGIES.values()],
        )
    valid = sorted(detectors) if detectors is not None else None
    if not is_constant(argument) or (valid is not None and argument not in valid):
        raise UnknownNameError(f"detector for strategy {name}", argument, valid or [])
    return StrategySpec(strategy, argument)
