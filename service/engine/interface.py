"""Every declared strategy checked against ``rules/interface.lp`` and ``rules/strategies.toml``.

``interface.lp`` declares the output predicates as ``interface_output(Name, Arity)`` facts and
the reasons of ``rejected/3`` as ``interface_reason(Name, Arity)``; this module reads them from
the file's syntax tree (nothing is grounded) and checks, for each strategy of the knowledge
base's :class:`~slipkb.service.engine.strategies.StrategySet`:

* its file exists (a strategy declared with a file that is not there is located at its entry);
* its program (the file and what it includes) defines ``select_detector/2`` and
  ``select_controller/2``, and yields an output predicate only in the declared shape
  (``score/2`` is refused at the rule's line);
* every ``rejected/3`` reason it writes out is declared, and has wording in ``strategies.toml``
  (reasons passed on through a variable are checked on the compiled table, :func:`reason_problems`);
* a strategy that needs measured counts names each detector ranking without them
  (:func:`count_warnings`);

and that every ``.lp`` file of the rules folder is a strategy's, included by one, or the
checks' own (:func:`undeclared_files`). Syntax errors are
:func:`~slipkb.service.engine.asp.check_rules`'s.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from clingo import ast as clingo_ast
from slipkb.ontology.errors import Problem
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import RuleSet
from slipkb.service.engine.strategies import STRATEGIES_FILE, Strategy, StrategySet

INTERFACE_FILE = "interface.lp"
#: Rules files that are the checks' own, not a strategy's.
INFRASTRUCTURE = ("interface.lp", "consistency.lp", "coverage.lp", "admissible.lp")
#: What every strategy must define.
REQUIRED_OUTPUTS = (("select_detector", 2), ("select_controller", 2))

_COMMENT = getattr(clingo_ast.ASTType, "Comment", clingo_ast.ASTType.Program)

Locator = Callable[[str], "tuple[str, int] | None"]


@dataclass(frozen=True)
class Interface:
    """The declared output predicates and ``rejected/3`` reasons, by name: arity."""

    outputs: dict[str, int]
    reasons: dict[str, int]

    def reason_list(self) -> str:
        return ", ".join(f"{n}/{a}" for n, a in sorted(self.reasons.items()))


@dataclass(frozen=True)
class _Head:
    name: str
    arity: int
    line: int
    reason: tuple[str, int] | None  # a rejected/3 head's literal reason term


def read_interface(rules: RuleSet) -> Interface:
    """The ``interface_output/2`` and ``interface_reason/2`` facts of ``interface.lp``
    (empty when the file is missing: :func:`strategy_problems` then reports that)."""
    outputs: dict[str, int] = {}
    reasons: dict[str, int] = {}
    if INTERFACE_FILE not in rules.files:
        return Interface(outputs, reasons)
    for head in _heads(rules.files[INTERFACE_FILE].program, facts=True):
        if head.name == "interface_output" and head.reason is not None:
            outputs[head.reason[0]] = head.reason[1]
        elif head.name == "interface_reason" and head.reason is not None:
            reasons[head.reason[0]] = head.reason[1]
    return Interface(outputs, reasons)


def strategy_problems(
    catalog: StrategySet, rules: RuleSet, interface: Interface
) -> list[Problem]:
    """Each declared strategy's file, outputs and literal reasons (module docstring)."""
    problems: list[Problem] = []
    if not interface.outputs:
        problems.append(Problem(
            "interface", f"{INTERFACE_FILE} declares no interface_output(Name,Arity) facts; "
            "strategies are checked against them (slipkb's own interface.lp has them)",
            file=f"{rules.directory}/{INTERFACE_FILE}",
        ))
        return problems
    for strategy in catalog.strategies.values():
        if strategy.file not in rules.files:
            close = _misspelt(strategy.file, rules)
            hint = f"did you mean {close}? " if close else ""
            problems.append(Problem(
                "strategies",
                f"strategy {strategy.name} names file {strategy.file}, which is not in the rules "
                f"folder ({hint}found: {', '.join(sorted(rules.files)) or 'no .lp files'})",
                file=catalog.file, line=strategy.line or None, subject=strategy.name,
            ))
            continue
        problems.extend(_program_problems(strategy, catalog, rules, interface))
    return problems


def _program_problems(
    strategy: Strategy, catalog: StrategySet, rules: RuleSet, interface: Interface
) -> Iterator[Problem]:
    defined: set[tuple[str, int]] = set()
    for rule_file in rules.closure([strategy.file]):
        if rule_file.name == INTERFACE_FILE:
            continue
        for head in _heads(rule_file.program):
            defined.add((head.name, head.arity))
            declared = interface.outputs.get(head.name)
            if declared is not None and declared != head.arity:
                yield Problem(
                    "interface",
                    f"strategy {strategy.name} yields {head.name}/{head.arity}; "
                    f"{INTERFACE_FILE} declares {head.name}/{declared}",
                    file=rule_file.path, line=head.line, subject=strategy.name,
                )
            if head.reason is None:
                continue
            kind, arity = head.reason
            yield from _reason_problem(
                strategy, catalog, interface, kind, arity, rule_file.path, head.line
            )
    for name, arity in REQUIRED_OUTPUTS:
        if (name, arity) not in defined:
            yield Problem(
                "interface",
                f"strategy {strategy.name} never defines {name}/{arity} (every strategy "
                f"yields {', '.join(f'{n}/{a}' for n, a in REQUIRED_OUTPUTS)}; "
                f"{INTERFACE_FILE})",
                file=rules.files[strategy.file].path, line=1, subject=strategy.name,
            )


def _reason_problem(
    strategy: Strategy, catalog: StrategySet, interface: Interface, kind: str, arity: int,
    file: str, line: int | None,
) -> Iterator[Problem]:
    declared = interface.reasons.get(kind)
    if declared != arity:
        yield Problem(
            "interface",
            f"strategy {strategy.name} yields rejected reason {kind}/{arity}, which "
            f"{INTERFACE_FILE} does not declare (declared: {interface.reason_list()}); add "
            f"interface_reason({kind},{arity}). there, or use a declared reason",
            file=file, line=line, subject=strategy.name,
        )
    elif kind not in strategy.wording.reasons:
        yield Problem(
            "strategies",
            f"strategy {strategy.name} yields rejected reason {kind}/{arity} but "
            f"{STRATEGIES_FILE} has no wording for it: add {kind} = \"...\" to its "
            f"[strategy.reasons] (or to the shared [reasons])",
            file=catalog.file, line=strategy.line or None, subject=strategy.name,
        )


def lacking_outputs(catalog: StrategySet, rules: RuleSet) -> set[str]:
    """The strategies whose program never defines a required output (their coverage is not
    checked: every pair would be reported, when the cause is the one missing definition)."""
    out: set[str] = set()
    for strategy in catalog.strategies.values():
        if strategy.file not in rules.files:
            continue
        defined = {
            (head.name, head.arity)
            for rule_file in rules.closure([strategy.file]) if rule_file.name != INTERFACE_FILE
            for head in _heads(rule_file.program)
        }
        if any(required not in defined for required in REQUIRED_OUTPUTS):
            out.add(strategy.name)
    return out


def reason_problems(
    strategy: Strategy, catalog: StrategySet, interface: Interface,
    kinds: Iterable[tuple[str, int]], file: str,
) -> list[Problem]:
    """The reasons a compiled table holds (``kinds``: name and arity), checked as the literal
    ones are: declared in ``interface.lp`` and worded in ``strategies.toml``."""
    out: list[Problem] = []
    for kind, arity in sorted(set(kinds)):
        out.extend(_reason_problem(strategy, catalog, interface, kind, arity, file, None))
    return out


def undeclared_files(catalog: StrategySet, rules: RuleSet) -> list[Problem]:
    """Every ``.lp`` file with rules in it that no declared strategy uses and that is not the
    checks' own (a file of comments only, a note, is left alone)."""
    used: set[str] = set()
    # A file an entry misspells is that entry's problem (said there, with "did you mean").
    found = [s.file if s.file in rules.files else _misspelt(s.file, rules)
             for s in catalog.strategies.values()]
    entries = [e for e in found if e is not None]
    entries += [f for f in INFRASTRUCTURE if f in rules.files]
    for rule_file in rules.closure(entries):
        used.add(rule_file.name)
    return [
        Problem(
            "strategies",
            f"{name} is neither a strategy declared in {STRATEGIES_FILE} nor included by one: "
            f"declare it ([[strategy]] name = \"{name.removesuffix('.lp').replace('/', '_')}\", "
            f"file = \"{name}\", ...) or remove it",
            file=rules.files[name].path, line=1,
        )
        for name in sorted(set(rules.files) - used)
        if _has_statements(rules.files[name].program)  # a file of comments says nothing
    ]


def _misspelt(file: str, rules: RuleSet) -> str | None:
    found = difflib.get_close_matches(file, sorted(rules.files), n=1, cutoff=0.8)
    return found[0] if found else None


def count_warnings(
    kb: KnowledgeBase, catalog: StrategySet, locate: Locator | None = None
) -> list[Problem]:
    """For each strategy that needs measured counts, each detector ranking that lacks them
    (the strategy charges such a detector the worst case: tp 0, fp 1000)."""
    out: list[Problem] = []
    for strategy in catalog.strategies.values():
        if not strategy.needs_counts:
            continue
        for r in kb.detector_rankings:
            lacking = [
                what for what, values in (
                    ("falsePositives/negativeTrials", (r.false_positives, r.negative_trials)),
                    ("truePositives/positiveTrials", (r.true_positives, r.positive_trials)),
                ) if None in values
            ]
            if not lacking:
                continue
            where = locate(f"ranking:{r.subject}:{r.context}") if locate else None
            out.append(Problem(
                "counts",
                f"strategy {strategy.name} needs measured counts, but the ranking of "
                f"{r.subject} for {r.context} has no {' and no '.join(lacking)}: it is charged "
                "the worst case (tp 0, fp 1000) there",
                file=where[0] if where else None, line=where[1] if where else None,
                subject=r.subject,
            ))
    return out


# --- the syntax tree -----------------------------------------------------------------------------


def _heads(program: str, *, facts: bool = False) -> list[_Head]:
    """The head atoms of every rule of ``program`` (with facts=True, the first two arguments
    of each fact as (name, arity) in ``reason``: ``interface_output(score,3)``)."""
    found: list[_Head] = []

    def visit(node: Any) -> None:
        if node.ast_type != clingo_ast.ASTType.Rule:
            return
        for atom in _atoms(node.head):
            name, args = _function(atom.symbol)
            if name is None:
                continue
            line = node.location.begin.line
            reason: tuple[str, int] | None = None
            if facts and len(args) == 2:
                kind, _ = _function(args[0])
                number = _number(args[1])
                if kind is not None and number is not None:
                    reason = (kind, number)
            elif name == "rejected" and len(args) == 3:
                kind, reason_args = _function(args[2])
                if kind is not None:
                    reason = (kind, len(reason_args))
            found.append(_Head(name, len(args), line, reason))

    try:
        clingo_ast.parse_string(program, visit)
    except RuntimeError:
        return found  # a syntax error is check_rules' to report, located
    return found


def _has_statements(program: str) -> bool:
    found: list[Any] = []

    def visit(node: Any) -> None:
        # clingo >= 5.7 hands comments over as nodes too.
        if node.ast_type not in (clingo_ast.ASTType.Program, _COMMENT):
            found.append(node)

    try:
        clingo_ast.parse_string(program, visit)
    except RuntimeError:
        return True  # check_rules reports the syntax error; the file is still not declared
    return bool(found)


def _atoms(node: Any) -> Iterator[Any]:
    if node.ast_type == clingo_ast.ASTType.SymbolicAtom:
        yield node
        return
    for key in node.child_keys:
        child = getattr(node, key)
        if child is None:
            continue
        items = child if isinstance(child, Iterable) and not isinstance(child, str) else [child]
        for item in items:
            if hasattr(item, "ast_type"):
                yield from _atoms(item)


def _function(term: Any) -> tuple[str | None, list[Any]]:
    """A term's name and arguments when it is a function or a constant (else None)."""
    if term.ast_type == clingo_ast.ASTType.Function and term.name:
        return term.name, list(term.arguments)
    if term.ast_type == clingo_ast.ASTType.SymbolicTerm:
        symbol = term.symbol
        if symbol.type.name == "Function" and symbol.name:
            return symbol.name, list(symbol.arguments)
    return None, []


def _number(term: Any) -> int | None:
    if term.ast_type == clingo_ast.ASTType.SymbolicTerm and term.symbol.type.name == "Number":
        return int(term.symbol.number)
    return None
