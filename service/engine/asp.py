"""The one boundary to clingo: rules in, symbols out, clingo's errors as located RuleErrors.

Rules are text a user may hand in (later over the network), so they are treated as untrusted:

* ``#script`` blocks are refused (they would run Python or Lua inside the service);
* ``#include`` may only name another rules file of the same rules folder; slipkb resolves the
  include itself (clingo never opens a file) and refuses ``<library>`` includes, absolute paths
  and anything that leaves the folder;
* a non-ASCII character outside comments and strings is refused before clingo sees it (its
  lexer's error message about one would abort the whole process);
* grounding and solving share one wall-clock budget. Solving is cancelled through the solve
  handle. clingo cannot interrupt grounding, so it runs in a daemon thread that is abandoned
  (still running) when the budget is spent; the caller gets a RuleError either way.

A program that is run many times over small sets of facts (one query's scenario,
:mod:`slipkb.service.engine.query`) is parsed once into clingo's AST (:func:`parse_program`,
:func:`parse_facts`) and handed to a fresh ``Control`` per run (:func:`solve_parsed`): parsing
text costs more than grounding such a small program.

clingo reports errors to a logger callback as ``<block>:LINE:COL: error: ...`` and then raises a
bare ``RuntimeError``. Each rules file is added on its own, so a parse error belongs to the file
being added; grounding errors (unsafe variables) are rule-local and are located by grounding
each file alone.
"""

from __future__ import annotations

import atexit
import os
import posixpath
import re
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import clingo
from clingo import ast as clingo_ast
from slipkb.ontology.errors import KnowledgeBaseError, Problem, RuleError
from slipkb.service.engine.sandbox import stage
from slipkb.service.kb.files import DEFAULT_LIMITS, FileLimits, list_kb_files, read_kb_text

#: Wall-clock budget for grounding plus solving one program, in seconds.
DEFAULT_TIMEOUT = 20.0

_DIRECTIVE = re.compile(r"#\s*([A-Za-z_]+)")
#: Not a directive's name: marks a non-ASCII character outside comments and strings. clingo's
#: lexer quotes a lone byte of such a character in its error message, which its Python API
#: cannot decode inside the logger callback, and the whole process aborts ("PANIC: exception
#: in nothrow scope"): such text must never reach clingo.
_NON_ASCII = "\x00non-ascii"
_INCLUDE = re.compile(r"#\s*include\s*(\"(?:[^\"\\\n]|\\.)*\"|<[^>\n]*>)\s*\.")
# Grounding threads abandoned after their budget ran out; joined at exit, because tearing the
# interpreter down under a running clingo grounder crashes the process.
_ABANDONED: list[threading.Thread] = []
_EXIT_WAIT = 60.0

_LOCATION = re.compile(r"^<block>:(\d+):(\d+)(?:-\d+(?::\d+)?)?:\s*(error|warning|info):\s*(.*)$")


@dataclass(frozen=True)
class RuleFile:
    """One rules file: its text and what clingo gets (the text with ``#include`` blanked)."""

    name: str  # path inside the rules folder, posix style: "ranked.lp"
    path: str  # how messages name the file
    text: str
    program: str
    includes: tuple[str, ...]


@dataclass(frozen=True)
class RuleSet:
    """Every rules file of one rules folder, checked for ``#script`` and ``#include``."""

    directory: str
    files: Mapping[str, RuleFile] = field(default_factory=lambda: MappingProxyType({}))

    def file(self, name: str) -> RuleFile:
        if name not in self.files:
            from slipkb.ontology.errors import UnknownNameError

            raise UnknownNameError("rules file", name, self.files)
        return self.files[name]

    def closure(self, entries: Sequence[str]) -> tuple[RuleFile, ...]:
        """The entry files and everything they include, each once, includes first."""
        order: list[RuleFile] = []
        seen: set[str] = set()

        def visit(name: str) -> None:
            if name in seen:
                return
            seen.add(name)
            rule_file = self.file(name)
            for inc in rule_file.includes:
                visit(inc)
            order.append(rule_file)

        for entry in entries:
            visit(entry)
        return tuple(order)


@dataclass(frozen=True)
class AspResult:
    """The last (for optimisation: the best) answer set's shown symbols.

    ``present`` are those of the caller's ``probe`` symbols that are in it: asking the model
    for a few known atoms is much cheaper than turning every shown symbol into text.
    """

    symbols: tuple[clingo.Symbol, ...]
    optimal: bool
    cost: tuple[int, ...]
    seconds: float
    present: tuple[clingo.Symbol, ...] = ()


# --- reading and checking rules text -----------------------------------------------------------


def read_rules(rules_dir: Path, limits: FileLimits = DEFAULT_LIMITS) -> RuleSet:
    """Read every ``*.lp`` file under ``rules_dir``, through :mod:`slipkb.service.kb.files`
    (regular files inside the rules folder only, each and their number bounded by ``limits``).

    Raises:
        RuleError: a file uses ``#script``, includes something outside the folder, or cannot
            be read; every such problem is reported, with file and line.
    """
    root = Path(rules_dir)
    texts: dict[str, str] = {}
    problems: list[Problem] = []
    try:
        paths = list_kb_files(root, lambda p: p.suffix == ".lp", recursive=True, limits=limits)
    except KnowledgeBaseError as exc:
        raise RuleError(exc.problems) from None
    for path in paths:
        name = path.relative_to(root).as_posix()
        try:
            # A link is followed only inside the rules folder, as an #include is.
            texts[name] = read_kb_text(path, root, limits)
        except KnowledgeBaseError as exc:
            problems.extend(exc.problems)
    try:
        ruleset = rules_from_texts(texts, str(root))
    except RuleError as exc:
        problems.extend(exc.problems)
        raise RuleError(problems) from None
    if problems:
        raise RuleError(problems)
    return ruleset


def rules_from_texts(texts: Mapping[str, str], directory: str = "rules") -> RuleSet:
    """Build a RuleSet from ``{name inside the rules folder: text}`` (untrusted text).

    Raises:
        RuleError: ``#script`` anywhere, a malformed ``#include``, or an include that is not a
            file of this rule set.
    """
    problems: list[Problem] = []
    files: dict[str, RuleFile] = {}
    for name, text in sorted(texts.items()):
        path = posixpath.join(directory, name) if directory else name
        program, includes, found = _screen(name, path, text, set(texts))
        problems.extend(found)
        files[name] = RuleFile(name, path, text, program, includes)
    problems.extend(_include_cycles(files))
    if problems:
        raise RuleError(problems)
    return RuleSet(directory, MappingProxyType(files))


def _screen(
    name: str, path: str, text: str, known: set[str]
) -> tuple[str, tuple[str, ...], list[Problem]]:
    """Find ``#script`` and ``#include`` outside comments and strings; blank the includes."""
    problems: list[Problem] = []
    includes: list[str] = []
    chars = list(text)
    for start, line, directive in _directives(text):
        if directive == "script":
            problems.append(
                Problem(
                    "asp_script",
                    "#script blocks are refused: rules may not run Python or Lua code",
                    file=path,
                    line=line,
                )
            )
        elif directive == _NON_ASCII:
            problems.append(
                Problem(
                    "asp_syntax",
                    f"character {text[start]!r} (U+{ord(text[start]):04X}) outside a comment "
                    "or a string: ASP programs are ASCII there",
                    file=path,
                    line=line,
                )
            )
        elif directive == "include":
            match = _INCLUDE.match(text, start)
            if match is None:
                problems.append(
                    Problem("asp_include", "malformed #include directive", file=path, line=line)
                )
                continue
            target = match.group(1)
            resolved = _resolve_include(name, target)
            if resolved is None or resolved not in known:
                problems.append(
                    Problem(
                        "asp_include",
                        f"#include {target} refused: only files of this rules folder may be "
                        f"included (known: {', '.join(sorted(known))})",
                        file=path,
                        line=line,
                    )
                )
                continue
            includes.append(resolved)
            for i in range(match.start(), match.end()):
                if chars[i] != "\n":
                    chars[i] = " "
    return "".join(chars), tuple(includes), problems


def _resolve_include(name: str, target: str) -> str | None:
    if not target.startswith('"'):
        return None  # <library> includes are clingo's own files, outside the folder
    raw = target[1:-1]
    if not raw or raw.startswith(("/", "\\")) or os.path.isabs(raw) or ":" in raw:
        return None
    joined = posixpath.normpath(posixpath.join(posixpath.dirname(name), raw.replace("\\", "/")))
    if joined.startswith("..") or joined.startswith("/"):
        return None
    return joined


def _directives(text: str) -> list[tuple[int, int, str]]:
    """``(start, line, name)`` of each ``#directive`` outside comments and strings, and of
    the first non-ASCII character there (name :data:`_NON_ASCII`)."""
    found: list[tuple[int, int, str]] = []
    i, n, line = 0, len(text), 1
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            i += 1
        elif c == "%":
            if text.startswith("%*", i):
                j = text.find("*%", i + 2)
                end = n if j < 0 else j + 2
            else:
                j = text.find("\n", i)
                end = n if j < 0 else j
            line += text.count("\n", i, end)
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] not in '"\n':
                j += 2 if text[j] == "\\" else 1
            i = min(j + 1, n)
        elif c > "\x7f":
            if not any(name == _NON_ASCII for _, _, name in found):
                found.append((i, line, _NON_ASCII))  # the first one per file is enough
            i += 1
        elif c == "#":
            match = _DIRECTIVE.match(text, i)
            if match is None:
                i += 1
                continue
            found.append((i, line, match.group(1).lower()))
            line += text.count("\n", i, match.end())
            i = match.end()
        else:
            i += 1
    return found


def _include_cycles(files: Mapping[str, RuleFile]) -> list[Problem]:
    problems: list[Problem] = []
    state: dict[str, int] = {}

    def visit(name: str, trail: tuple[str, ...]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            problems.append(
                Problem(
                    "asp_include",
                    f"#include cycle: {' -> '.join((*trail, name))}",
                    file=files[trail[0]].path if trail else None,
                )
            )
            return
        state[name] = 1
        for inc in files[name].includes:
            visit(inc, (*trail, name))
        state[name] = 2

    for name in files:
        visit(name, ())
    return problems


def check_rules(ruleset: RuleSet) -> list[Problem]:
    """Syntax and safety of every rules file, each parsed and grounded on its own."""
    problems: list[Problem] = []
    for rule_file in ruleset.files.values():
        problems.extend(_check_file(rule_file))
    return problems


def _check_file(rule_file: RuleFile) -> list[Problem]:
    stage(f"grounding {rule_file.path}")
    messages: list[str] = []
    ctl = clingo.Control(["--warn=none"], logger=lambda _code, msg: messages.append(msg))
    try:
        ctl.add("base", [], rule_file.program)
        ctl.ground([("base", [])])
    except RuntimeError:
        return _problems(messages, rule_file.path) or [
            Problem("asp_syntax", "clingo refused the file", file=rule_file.path)
        ]
    return []


def _problems(messages: Sequence[str], path: str | None) -> list[Problem]:
    """clingo log messages -> Problems, ``<block>`` replaced by ``path``."""
    problems: list[Problem] = []
    for message in messages:
        first, _, rest = message.partition("\n")
        match = _LOCATION.match(first.strip())
        if match is None:
            if "error" in first:
                problems.append(Problem("asp_syntax", message.strip(), file=path))
            continue
        line, _col, level, text = match.groups()
        if level != "error":
            continue
        detail = " ".join(part.strip() for part in rest.splitlines() if part.strip())
        detail = detail.replace("<block>", path or "<rules>")
        problems.append(
            Problem(
                "asp_syntax",
                f"{text} {detail}".strip() if detail else text,
                file=path,
                line=int(line),
            )
        )
    return problems


# --- running a program -------------------------------------------------------------------------


def solve(
    ruleset: RuleSet,
    entries: Sequence[str],
    facts: str,
    *,
    arguments: Sequence[str] = (),
    timeout: float = DEFAULT_TIMEOUT,
) -> AspResult:
    """Ground and solve the entry files (with their includes) over ``facts``.

    Args:
        ruleset: The checked rules.
        entries: Names of the rules files to run, e.g. ``("ranked.lp", "consistency.lp")``.
        facts: Facts text made by :mod:`slipkb.service.engine.facts` (trusted: names are checked).
        arguments: clingo command-line options (``--opt-strategy=usc``, ``-c name=value``).
        timeout: Wall-clock budget for grounding plus solving, in seconds.

    Returns:
        The shown symbols of the last model; for optimisation problems, the optimum.

    Raises:
        RuleError: clingo refused a file (file and line), the program has no answer set, or
            the budget ran out.
    """
    started = time.perf_counter()
    files = ruleset.closure(entries)
    messages: list[str] = []
    ctl = clingo.Control(
        [*arguments, "--warn=none"], logger=lambda _code, msg: messages.append(msg)
    )
    for rule_file in files:
        try:
            ctl.add("base", [], rule_file.program)
        except RuntimeError as exc:
            raise RuleError(_problems(messages, rule_file.path) or [
                Problem("asp_syntax", str(exc), file=rule_file.path)
            ]) from exc
    try:
        ctl.add("base", [], facts)
    except RuntimeError as exc:
        raise RuleError([Problem("asp_facts", "; ".join(messages) or str(exc))]) from exc

    _ground(ctl, files, messages, timeout - (time.perf_counter() - started))
    return _solve(ctl, started, timeout, [f.name for f in files])


# --- a program parsed once, run many times ------------------------------------------------------


Statements = tuple[clingo_ast.AST, ...]


@dataclass(frozen=True)
class ParsedProgram:
    """Rules files parsed once into clingo's AST, to be grounded again for every query.

    Attributes:
        files: The files, includes first (as :meth:`RuleSet.closure` orders them).
        statements: Their statements, in that order.
        predicates: The name of every predicate the rules mention (head or body): facts of
            any other predicate cannot change an answer, so callers leave them out.
    """

    files: tuple[RuleFile, ...]
    statements: Statements
    predicates: frozenset[str]


def parse_program(ruleset: RuleSet, entries: Sequence[str]) -> ParsedProgram:
    """Parse the entry files and their includes once.

    Raises:
        RuleError: clingo refused a file (its file and line).
    """
    files = ruleset.closure(entries)
    statements: list[clingo_ast.AST] = []
    messages: list[str] = []
    for rule_file in files:
        messages.clear()
        try:
            clingo_ast.parse_string(
                rule_file.program,
                statements.append,
                logger=lambda _code, msg: messages.append(msg),
            )
        except RuntimeError as exc:
            raise RuleError(_problems(messages, rule_file.path) or [
                Problem("asp_syntax", str(exc), file=rule_file.path)
            ]) from exc
    return ParsedProgram(files, tuple(statements), frozenset(_predicates(statements)))


def parse_facts(text: str) -> Statements:
    """Facts text (made by :mod:`slipkb.service.engine.facts`, so trusted) as statements.

    The first statement is the ``#program base.`` clingo puts in front of every parsed text,
    so facts always land in the base part whatever part the rules before them ended in.
    """
    statements: list[clingo_ast.AST] = []
    clingo_ast.parse_string(text, statements.append)
    return tuple(statements)


def solve_parsed(
    program: ParsedProgram,
    facts: Sequence[Statements],
    extra: str = "",
    *,
    arguments: Sequence[str] = (),
    timeout: float = DEFAULT_TIMEOUT,
    probe: Sequence[clingo.Symbol] = (),
) -> AspResult:
    """Ground and solve a parsed program over parsed facts and a little text.

    The same contract as :func:`solve`: the shown symbols of the last (best) model, and a
    RuleError when clingo refuses, finds no answer set or runs out of the budget.

    Args:
        program: From :func:`parse_program`.
        facts: Parsed facts (:func:`parse_facts`), e.g. the knowledge base's and a context's.
        extra: Facts as text, parsed here (a query's own few scenario facts).
        arguments: clingo command-line options.
        timeout: Wall-clock budget for building, grounding and solving, in seconds.
        probe: Atoms to look up in the answer set (:attr:`AspResult.present`).
    """
    started = time.perf_counter()
    messages: list[str] = []
    # One Control per run: single-shot grounds and solves a little faster.
    ctl = clingo.Control(
        [*arguments, "--warn=none", "--single-shot"],
        logger=lambda _code, msg: messages.append(msg),
    )
    try:
        with clingo_ast.ProgramBuilder(ctl) as builder:
            for statement in program.statements:
                builder.add(statement)
            for part in facts:
                for statement in part:
                    builder.add(statement)
        if extra:
            ctl.add("base", [], extra)
    except RuntimeError as exc:
        raise RuleError([Problem("asp_facts", "; ".join(messages) or str(exc))]) from exc
    _ground(ctl, program.files, messages, timeout - (time.perf_counter() - started))
    return _solve(ctl, started, timeout, [f.name for f in program.files], probe)


def _predicates(statements: Sequence[clingo_ast.AST]) -> set[str]:
    """Names of the predicates of every symbolic atom in ``statements``."""
    found: set[str] = set()

    def visit(node: object) -> None:
        if isinstance(node, clingo_ast.AST):
            if node.ast_type == clingo_ast.ASTType.SymbolicAtom:
                symbol = node.symbol
                if symbol.ast_type == clingo_ast.ASTType.Function:
                    found.add(symbol.name)
            for key in node.keys():  # noqa: SIM118 (an AST node is not a mapping)
                visit(getattr(node, key))
        elif isinstance(node, Sequence) and not isinstance(node, str):
            for item in node:
                visit(item)

    for statement in statements:
        visit(statement)
    return found


def _ground(
    ctl: clingo.Control, files: Sequence[RuleFile], messages: list[str], budget: float
) -> None:
    failure: list[BaseException] = []
    done = threading.Event()

    def run() -> None:
        try:
            ctl.ground([("base", [])])
        except BaseException as exc:  # handed to the caller's thread below
            failure.append(exc)
        finally:
            done.set()

    # clingo releases the GIL while grounding, so the wait below keeps its deadline.
    thread = threading.Thread(target=run, name="clingo-ground", daemon=True)
    stage(f"grounding {', '.join(f.path for f in files)}")
    thread.start()
    if not done.wait(max(budget, 0.0)):
        _ABANDONED.append(thread)
        raise RuleError(
            [
                Problem(
                    "asp_timeout",
                    f"grounding {', '.join(f.name for f in files)} took longer than the "
                    "time budget; simplify the rules (clingo cannot interrupt grounding)",
                )
            ]
        )
    if failure and isinstance(failure[0], MemoryError):
        raise failure[0]  # out of its memory budget: the sandbox refuses (and replaces)
    if failure:
        located = [p for f in files for p in _check_file(f)]
        raise RuleError(
            located or _problems(messages, None) or [Problem("asp_syntax", str(failure[0]))]
        ) from failure[0]


def grounding_abandoned() -> bool:
    """Whether a grounding that ran out of its budget still runs in this process."""
    return any(thread.is_alive() for thread in _ABANDONED)


@atexit.register
def _join_abandoned() -> None:
    deadline = time.monotonic() + _EXIT_WAIT
    for thread in _ABANDONED:
        thread.join(max(0.0, deadline - time.monotonic()))


def _solve(
    ctl: clingo.Control,
    started: float,
    timeout: float,
    names: list[str],
    probe: Sequence[clingo.Symbol] = (),
) -> AspResult:
    stage(f"solving {', '.join(names)}")
    symbols: tuple[clingo.Symbol, ...] | None = None
    present: tuple[clingo.Symbol, ...] = ()
    optimal = False
    cost: tuple[int, ...] = ()
    with ctl.solve(yield_=True, async_=True) as handle:
        while True:
            handle.resume()
            remaining = timeout - (time.perf_counter() - started)
            if remaining <= 0 or not handle.wait(remaining):
                handle.cancel()
                raise RuleError(
                    [
                        Problem(
                            "asp_timeout",
                            f"solving {', '.join(names)} took longer than {timeout:g} s",
                        )
                    ]
                )
            model = handle.model()
            if model is None:
                break
            symbols = tuple(model.symbols(shown=True))
            present = tuple(s for s in probe if model.contains(s))
            optimal = model.optimality_proven
            cost = tuple(model.cost)
        result = handle.get()
    if symbols is None or result.unsatisfiable:
        raise RuleError(
            [
                Problem(
                    "asp_unsat",
                    f"{', '.join(names)} has no answer set: a hard constraint (':- ...') "
                    "rejects every model; report problems as problem/3 atoms instead",
                )
            ]
        )
    return AspResult(
        symbols, optimal or not cost, cost, time.perf_counter() - started, present
    )
