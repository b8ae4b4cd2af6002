"""The selection strategies, as the knowledge base declares them (``rules/strategies.toml``).

A strategy is an ASP program ``rules/<file>.lp`` that reads the facts declared in
``rules/interface.lp`` and yields ``select_detector/2``, ``select_controller/2``, ``score/3``
and ``rejected/3``. Everything clingo needs to run one (its options, its parameter) and how its
decisions read (its wording) is stated in ``strategies.toml``, beside the rules: a knowledge
engineer adds a strategy with an ``.lp`` file and a ``[[strategy]]`` table, and the set travels
with the knowledge base's revisions like the rules do. :func:`read_strategies` reads it (through
the bounded reader, :mod:`slipkb.service.kb.files`); a bad entry is a located problem.

A strategy *spec* is a declared name, optionally with an argument: ``fixed:force_slip_detector``
runs ``fixed`` with another detector (:meth:`StrategySet.parse_spec`).
"""

from __future__ import annotations

import os
import re
import string
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from slipkb.ontology.errors import KnowledgeBaseError, Problem, UnknownNameError
from slipkb.service.engine.facts import is_constant
from slipkb.service.kb.files import DEFAULT_LIMITS, FileLimits, read_kb_text

STRATEGIES_FILE = "strategies.toml"
#: What a parameter's argument may name.
PARAMETER_KINDS = ("detector", "controller")
#: The fields a summary template may use.
SUMMARY_FIELDS = frozenset({
    "motion", "task", "sensors", "detector", "score", "score_label", "output", "controller",
    "controller_score",
})
#: The named fields a reason template may use (besides ``{0}``, ``{1}``: the reason's arguments).
REASON_FIELDS = frozenset({"own", "label", "context_kind", "task", "motion", "consumes"})

_KEYS = {
    "name": str, "file": str, "description": str, "score": str, "complete": bool,
    "arguments": list, "parameter": dict, "needs_counts": bool, "winner": str, "then": str,
    "no_controller": str, "reasons": dict,
}
_REQUIRED = ("name", "file", "description", "score", "complete", "winner")
_TOP = ("default", "then", "no_controller", "reasons", "strategy")
_TYPE_NAMES = {str: "a string", bool: "true or false", list: "a list of strings",
               dict: "a table"}


@dataclass(frozen=True)
class Parameter:
    """The ``#const`` a spec ``NAME:ARG`` sets, and what ARG must name."""

    const: str
    kind: str  # "detector" or "controller"


@dataclass(frozen=True, eq=False)  # hashed by identity: explanations cache by it
class Wording:
    """How a strategy's decisions read: the winner, the clause after it, the reasons.

    Attributes:
        winner: The first clause of a decision's summary.
        then: The clause after it when a controller is selected.
        no_controller: The clause after it when no controller is.
        reasons: The wording of each ``rejected/3`` reason kind (``worse``, ``tie``, ...).
    """

    winner: str
    then: str
    no_controller: str
    reasons: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class Strategy:
    """One declared strategy.

    Attributes:
        name: Registry key, also the name in decisions.
        file: The rules file, inside the rules folder.
        arguments: clingo options the program needs.
        score_label: What ``score/3`` means for detectors, in words ("rank", "expected cost").
        complete: Whether it promises a selection for every (motion, task) pair with all
            sensors present (coverage.lp reports the pairs without one).
        parameter: The ``#const`` a spec argument overrides, if the strategy takes one.
        description: One line for ``slipkb strategies``.
        needs_counts: It reads the rankings' measured counts (``detector_fp/3``, ``..._tp/3``).
        wording: How its decisions read.
        line: Its line in ``strategies.toml`` (0: not read from a file).
    """

    name: str
    file: str
    arguments: tuple[str, ...]
    score_label: str
    complete: bool
    parameter: Parameter | None
    description: str
    needs_counts: bool = False
    wording: Wording = field(default_factory=lambda: Wording("{detector} is selected", "", ""))
    line: int = 0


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
            extra = ("-c", f"{self.strategy.parameter.const}={self.argument}")
        return (*self.strategy.arguments, *extra)


@dataclass(frozen=True)
class StrategySet:
    """The strategies one knowledge base declares, and its default one.

    Attributes:
        strategies: By name, in the file's order.
        default: The strategy used when a caller names none.
        file: Where they were read from (for messages).
    """

    strategies: Mapping[str, Strategy]
    default: str
    file: str = STRATEGIES_FILE

    def __iter__(self) -> Iterator[str]:
        return iter(self.strategies)

    def __len__(self) -> int:
        return len(self.strategies)

    def __contains__(self, name: object) -> bool:
        return name in self.strategies

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.strategies)

    def get(self, name: str) -> Strategy:
        """The declared strategy ``name``.

        Raises:
            UnknownNameError: not declared (the message lists the declared names).
        """
        try:
            return self.strategies[name]
        except KeyError:
            raise UnknownNameError("strategy", name, self.strategies) from None

    def parse_spec(
        self,
        spec: str,
        detectors: Iterable[str] | None = None,
        controllers: Iterable[str] | None = None,
    ) -> StrategySpec:
        """Parse ``NAME`` or ``NAME:ARGUMENT``.

        Args:
            spec: What the caller wrote.
            detectors: The knowledge base's detector names, to check a ``detector`` argument.
            controllers: Its controller names, to check a ``controller`` argument.

        Raises:
            UnknownNameError: unknown strategy, a strategy that takes no argument given one,
                or an argument that is not a name of the kind its parameter takes.
        """
        name, sep, argument = spec.strip().partition(":")
        strategy = self.get(name)
        if not sep:
            return StrategySpec(strategy)
        if strategy.parameter is None:
            raise UnknownNameError(
                f"strategy ({name} takes no argument)",
                spec,
                [s.name if s.parameter is None else f"{s.name}:{s.parameter.kind.upper()}"
                 for s in self.strategies.values()],
            )
        kind = strategy.parameter.kind
        names = detectors if kind == "detector" else controllers
        valid = sorted(names) if names is not None else None
        if not is_constant(argument) or (valid is not None and argument not in valid):
            raise UnknownNameError(f"{kind} for strategy {name}", argument, valid or [])
        return StrategySpec(strategy, argument)


def read_strategies(rules_dir: Path, limits: FileLimits = DEFAULT_LIMITS) -> StrategySet:
    """Read ``rules_dir/strategies.toml``.

    Raises:
        KnowledgeBaseError: the file is missing, not TOML, or an entry is wrong; every
            problem names the file, the line and the field, and says what is valid.
    """
    path = Path(rules_dir) / STRATEGIES_FILE
    where = str(path)
    if not os.path.lexists(path):  # anything else there is refused by the reader, by name
        raise KnowledgeBaseError([Problem(
            "strategies", f"no {STRATEGIES_FILE} in the rules folder: it declares the "
            "selection strategies ([[strategy]] name, file, description, score, complete, "
            "winner); copy slipkb's own (slipkb kb init) and edit it", file=where,
        )])
    text = read_kb_text(path, path.parent, limits)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise KnowledgeBaseError([Problem(
            "strategies", f"not valid TOML: {exc}", file=where, line=_toml_line(exc)
        )]) from exc
    return strategies_from_data(data, text, where)


def strategies_from_data(data: Mapping[str, Any], text: str, where: str) -> StrategySet:
    """The strategy set of a parsed ``strategies.toml`` (``text`` locates the problems).

    Raises:
        KnowledgeBaseError: every wrong entry, located.
    """
    problems: list[Problem] = []

    def bad(message: str, line: int | None) -> None:
        problems.append(Problem("strategies", message, file=where, line=line))

    for key in sorted(set(data) - set(_TOP)):
        bad(f"unknown top-level key {key!r}; valid: {', '.join(_TOP)}", _line_of_key(text, key))
    shared_reasons = _reasons(data.get("reasons", {}), "[reasons]", text, 0, bad)
    shared_then = _template(data, "then", "", SUMMARY_FIELDS, text, 0, bad) or ""
    shared_none = _template(data, "no_controller", "", SUMMARY_FIELDS, text, 0, bad) or ""
    raw = data.get("strategy", [])
    if not isinstance(raw, list) or not raw:
        bad("declare each strategy as a [[strategy]] table (none found)",
            _line_of_key(text, "strategy"))
        raw = []
    out: dict[str, Strategy] = {}
    for index, item in enumerate(raw):
        label = item.get("name") if isinstance(item, dict) else None
        line = _strategy_line(text, index)
        what = f"strategy {label}" if isinstance(label, str) else f"[[strategy]] #{index + 1}"
        if not isinstance(item, dict):
            bad(f"{what} is not a table", line)
            continue
        before = len(problems)
        for key in sorted(set(item) - set(_KEYS)):
            bad(f"{what}: unknown field {key!r}; valid: {', '.join(_KEYS)}",
                _line_of_key(text, key, line))
        for key in _REQUIRED:
            if key not in item:
                bad(f"{what}: missing field {key!r} (required: {', '.join(_REQUIRED)})", line)
        for key, kind in _KEYS.items():
            if key in item and not isinstance(item[key], kind):
                bad(f"{what}: field {key!r} must be {_TYPE_NAMES[kind]}, not "
                    f"{type(item[key]).__name__}", _line_of_key(text, key, line))
        if len(problems) > before:
            continue
        name = item["name"]
        if not is_constant(name):
            bad(f"{what}: name {name!r} must be an ASP constant (lower case letter, then "
                "letters, digits, _)", _line_of_key(text, "name", line))
        elif name in out:
            bad(f"{what}: declared twice", line)
        file = item["file"]
        if not re.fullmatch(r"[A-Za-z0-9_./-]+\.lp", file) or file.startswith("/") or ".." in file:
            bad(f"{what}: file {file!r} must name a .lp file of the rules folder "
                "(e.g. \"controller_first.lp\")", _line_of_key(text, "file", line))
        arguments = item.get("arguments", [])
        if not all(isinstance(a, str) and a.startswith("-") for a in arguments):
            bad(f"{what}: arguments must be clingo options such as \"--opt-mode=opt\"",
                _line_of_key(text, "arguments", line))
        parameter = _parameter(item.get("parameter"), what, text, line, bad)
        winner = _template(item, "winner", what, SUMMARY_FIELDS, text, line, bad)
        then = _template(item, "then", what, SUMMARY_FIELDS, text, line, bad)
        no_ctl = _template(item, "no_controller", what, SUMMARY_FIELDS, text, line, bad)
        own = _reasons(item.get("reasons", {}), f"{what}: reasons", text, line, bad)
        if len(problems) > before:
            continue
        out[name] = Strategy(
            name=name,
            file=file,
            arguments=tuple(arguments),
            score_label=item["score"],
            complete=item["complete"],
            parameter=parameter,
            description=item["description"],
            needs_counts=item.get("needs_counts", False),
            wording=Wording(
                winner or "",
                then if then is not None else shared_then,
                no_ctl if no_ctl is not None else shared_none,
                MappingProxyType({**shared_reasons, **own}),
            ),
            line=line or 0,
        )
    default = data.get("default")
    if not isinstance(default, str):
        bad(f"missing 'default = \"NAME\"', the strategy used when none is named (declared: "
            f"{', '.join(out) or 'none'})", 1)
    elif out and default not in out and not problems:
        bad(f"default strategy {default!r} is not declared (declared: {', '.join(out)})",
            _line_of_key(text, "default"))
    if problems:
        raise KnowledgeBaseError(problems)
    return StrategySet(MappingProxyType(out), str(default), where)


def _parameter(
    value: Any, what: str, text: str, line: int | None, bad: Any
) -> Parameter | None:
    if value is None:
        return None
    at = _line_of_key(text, "parameter", line)
    const, kind = value.get("const"), value.get("kind")
    extra = sorted(set(value) - {"const", "kind"})
    if extra or not isinstance(const, str) or not is_constant(const) or kind not in PARAMETER_KINDS:
        bad(f"{what}: parameter must be {{ const = \"NAME\", kind = "
            f"{' | '.join(repr(k) for k in PARAMETER_KINDS)} }} (the #const a spec "
            f"{what.rpartition(' ')[2]}:ARG sets, and what ARG names); got {value!r}", at)
        return None
    return Parameter(const, kind)


def _template(
    item: Mapping[str, Any], key: str, what: str, fields: frozenset[str], text: str,
    line: int | None, bad: Any, arity: int = 0,
) -> str | None:
    """A wording template, its fields checked (None: not given or wrong)."""
    value = item.get(key)
    if value is None:
        return None
    at = _line_of_key(text, key, line)
    prefix = f"{what}: " if what else ""
    if not isinstance(value, str):
        bad(f"{prefix}{key} must be a string", at)
        return None
    try:
        names = [f for _, f, _, _ in string.Formatter().parse(value) if f is not None]
    except ValueError as exc:
        bad(f"{prefix}{key}: {exc} (write {{{{ for a brace)", at)
        return None
    allowed = sorted(fields) + [str(i) for i in range(arity)]
    wrong = [f for f in names if f not in fields and not (f.isdigit() and int(f) < arity)]
    if wrong:
        bad(f"{prefix}{key} uses {', '.join('{' + f + '}' for f in wrong)}; valid fields: "
            f"{', '.join('{' + f + '}' for f in allowed)}", at)
        return None
    return value


def _reasons(
    value: Any, what: str, text: str, line: int | None, bad: Any
) -> dict[str, str]:
    if not isinstance(value, dict):
        bad(f"{what} must be a table of reason kind = \"wording\"", _line_of_key(text, "reasons"))
        return {}
    out: dict[str, str] = {}
    start = _line_of_table(text, "reasons", line)
    for kind in value:
        # Arguments are checked against interface.lp's arity later (validate); here: up to 4.
        found = _template(value, kind, what, REASON_FIELDS, text, start, bad, arity=4)
        if found is not None:
            out[kind] = found
    return out


def _toml_line(exc: tomllib.TOMLDecodeError) -> int | None:
    # Python 3.11's tomllib says the line only in its message ("... (at line 3, column 1)").
    found = re.search(r"at line (\d+)", str(exc))
    return getattr(exc, "lineno", None) or (int(found.group(1)) if found else None)


def _strategy_line(text: str, index: int) -> int | None:
    found = list(re.finditer(r"^[ \t]*\[\[\s*strategy\s*\]\]", text, re.MULTILINE))
    if index < len(found):
        return text.count("\n", 0, found[index].start()) + 1
    return None


def _line_of_key(text: str, key: str, after: int | None = None) -> int | None:
    """The first line at or after ``after`` that sets ``key`` (``key =`` or ``[key]``)."""
    lines = text.splitlines()
    pattern = re.compile(rf"^\s*(\[+\s*)?{re.escape(key)}\s*(=|\]|\.)")
    for number in range(after or 1, len(lines) + 1):
        if pattern.match(lines[number - 1]):
            return number
    return after


def _line_of_table(text: str, key: str, after: int | None) -> int | None:
    lines = text.splitlines()
    pattern = re.compile(rf"^\s*\[\s*(strategy\.)?{re.escape(key)}\s*\]")
    for number in range(after or 1, len(lines) + 1):
        if pattern.match(lines[number - 1]):
            return number
        if after and number > after and re.match(r"^\s*\[\[\s*strategy", lines[number - 1]):
            break
    return after


def packaged_strategies() -> StrategySet:
    """The strategies of the knowledge base packaged with slipkb."""
    from slipkb.service.kb.paths import kb_paths

    return read_strategies(kb_paths(None).rules_dir)
