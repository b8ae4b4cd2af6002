"""Check a knowledge base end to end, collecting every problem with its location.

The stages, in order (a stage that cannot run because an earlier one failed is skipped, the
others still run, so one ``slipkb validate`` shows every mistake it can):

1. Turtle: every ``ontology/*.ttl`` parses (``loader``);
2. SHACL shapes (``shacl``);
3. extraction into a :class:`KnowledgeBase` (``extract``) and its names as ASP constants;
   then its link to run time: every processing component and grasp controller names an
   installed algorithm with matching port types and every parameter fits its schema
   (``algorithms``, :mod:`slipkb.service.engine.installed`), and the contexts' link to run
   time (:mod:`slipkb.service.engine.links`): a ranked motion context the motion monitor
   cannot report, a context nothing is ranked for, detectors the
   robot's sensors cannot run, each once at its own line;
4. rules: ``#script``/``#include`` screening, then syntax and safety of every rules file;
   the strategies the knowledge base declares (``rules/strategies.toml``), each checked against
   ``interface.lp`` (:mod:`slipkb.service.engine.interface`), and no ``.lp`` file unused;
5. the structure, once (``consistency.lp``: port types, graph shape, rankings), and what each
   strategy asked for promises (``coverage.lp``: one selection per scenario, coverage), over
   the whole table of a small knowledge base or the scenarios with all sensors of a large one,
   with every coverage hole reported at its root cause (:mod:`slipkb.service.engine.checks`);
6. OWL consistency with HermiT (``reasoner``), when asked for.

:func:`check_kb` also returns what it built, so :func:`slipkb.service.engine.snapshot.load_snapshot`
runs the same pipeline and keeps the compiled tables.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.asp import RuleSet, check_rules, read_rules
from slipkb.service.engine.checks import StrategyCheck, check_strategy, structure_problems
from slipkb.service.engine.compile import (
    CONSISTENCY_FILE,
    COVERAGE_FILE,
    CompileResult,
)
from slipkb.service.engine.facts import FactParts, kb_fact_parts
from slipkb.service.engine.installed import installed_problems, parameter_line_in
from slipkb.service.engine.interface import (
    count_warnings,
    lacking_outputs,
    read_interface,
    reason_problems,
    strategy_problems,
    undeclared_files,
)
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.links import link_problems
from slipkb.service.engine.sandbox import stage
from slipkb.service.engine.strategies import StrategySet, StrategySpec, read_strategies
from slipkb.service.kb.files import FileLimits
from slipkb.service.kb.paths import KbPaths, content_hash, kb_paths


@dataclass(frozen=True)
class CheckReport:
    """Everything :func:`check_kb` found and built."""

    paths: KbPaths | None
    problems: tuple[Problem, ...]
    kb: KnowledgeBase | None = None
    rules: RuleSet | None = None
    facts: FactParts | None = None
    kb_hash: str = ""
    #: The whole tables of the strategies checked, when the knowledge base is small.
    compiled: Mapping[str, CompileResult] = field(default_factory=lambda: MappingProxyType({}))
    #: What checking each strategy found and how many scenarios it covered.
    checked: Mapping[str, StrategyCheck] = field(default_factory=lambda: MappingProxyType({}))
    limits: EngineLimits = field(default_factory=EngineLimits)
    timings: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: The strategies the knowledge base declares (None: strategies.toml did not read).
    catalog: StrategySet | None = None
    #: What is worth saying but does not stop the knowledge base (a ranking without counts
    #: that a strategy needs: it is charged the worst case).
    warnings: tuple[Problem, ...] = ()
    reasoner: Any = None  # slipkb.service.kb.reasoner.ReasonerResult when the reasoner ran
    loaded: Any = None  # slipkb.service.kb.loader.LoadedGraph when the Turtle files parsed


def validate(kb_dir: Path | str | None = None, *, reasoner: bool = True) -> list[Problem]:
    """Every problem of the knowledge base in ``kb_dir`` (default: the packaged one).

    Args:
        kb_dir: Folder with ``ontology/`` and ``rules/``; None for the packaged knowledge base.
        reasoner: Also check OWL consistency with HermiT (starts a JVM, about 1-2 s).

    Returns:
        The problems, each located by file and line where the check can say; empty when the
        knowledge base can go live.
    """
    return list(check_kb(kb_dir, reasoner=reasoner).problems)


def check_kb(
    kb_dir: Path | str | None = None,
    *,
    reasoner: bool = False,
    strategies: Mapping[str, StrategySpec] | None = None,
    limits: EngineLimits | None = None,
) -> CheckReport:
    """Run every check of the module docstring and keep what was built.

    Args:
        kb_dir: Folder with ``ontology/`` and ``rules/``; None for the packaged knowledge base.
        reasoner: Also run HermiT.
        strategies: The strategies to check (default: every one the knowledge base declares).
        limits: The rules' time budget and the size up to which whole tables are compiled.
    """
    limits = limits or EngineLimits()
    timings: dict[str, float] = {}
    problems: list[Problem] = []
    try:
        paths = kb_paths(kb_dir)
    except KnowledgeBaseError as exc:
        return CheckReport(None, exc.problems)

    loaded = _stage(timings, "load", problems, _load, paths.ontology_dir, limits.files)
    kb: KnowledgeBase | None = None
    if loaded is not None:
        shape_problems = _stage(timings, "shacl", problems, _shapes, loaded)
        problems.extend(shape_problems or [])
        kb = _stage(timings, "extract", problems, _extract, loaded)

    facts: FactParts | None = None
    if kb is not None:
        facts, name_problems = kb_fact_parts(kb)
        problems.extend(_locate(p, loaded) for p in name_problems)
        if name_problems:
            facts = None
        links = _stage(timings, "links", problems, link_problems, kb, _locator(loaded))
        problems.extend(links or ())
        if loaded is not None:
            installed = _stage(
                timings, "algorithms", problems, _installed, kb, loaded, paths.ontology_dir
            )
            problems.extend(installed or ())

    rules = _stage(timings, "rules", problems, read_rules, paths.rules_dir, limits.files)
    rules_ok = False
    if rules is not None:
        started = time.perf_counter()
        syntax = check_rules(rules)
        timings["rules"] = timings.get("rules", 0.0) + time.perf_counter() - started
        problems.extend(syntax)
        rules_ok = not syntax

    kb_hash = content_hash(paths, limits.files)
    compiled: dict[str, CompileResult] = {}
    catalog = _stage(timings, "strategies", problems, read_strategies, paths.rules_dir,
                     limits.files)
    specs: Mapping[str, StrategySpec] = strategies or (
        {name: StrategySpec(s) for name, s in catalog.strategies.items()} if catalog else {}
    )
    interface = read_interface(rules) if rules is not None else None
    if rules is not None and catalog is not None and interface is not None:
        found = [*strategy_problems(catalog, rules, interface), *undeclared_files(catalog, rules)]
        problems.extend(found)
        # A strategy whose file is missing, or that never selects, was reported just now.
        lacking = lacking_outputs(catalog, rules)
        specs = {n: s for n, s in specs.items()
                 if s.strategy.file in rules.files and s.strategy.name not in lacking}
    if rules is not None:
        needed = {CONSISTENCY_FILE: "the consistency checks", COVERAGE_FILE: "the coverage checks"}
        for file, user in needed.items():
            if file not in rules.files:
                rules_ok = False
                packaged = kb_paths(None).rules_dir / file
                hint = (
                    f"; copy it from slipkb's own rules ({packaged}) into this folder"
                    if packaged.is_file() and packaged.parent != paths.rules_dir
                    else ""
                )
                problems.append(Problem(
                    "asp_missing",
                    f"{user} needs {file}, which is not in the rules folder "
                    f"(found: {', '.join(sorted(rules.files)) or 'no .lp files'}){hint}",
                    file=str(paths.rules_dir),
                ))
    checked: dict[str, StrategyCheck] = {}
    if kb is not None and rules is not None and rules_ok and facts is not None:
        locate = _locator(loaded)
        structure = _stage(
            timings,
            "structure",
            problems,
            structure_problems,
            kb,
            rules,
            facts,
            locate=locate,
            timeout=limits.rules_timeout,
        )
        problems.extend(structure or ())
        small = limits.small(kb)
        for name, spec in specs.items():
            check = _stage(
                timings,
                f"{'compile' if small else 'check'}:{name}",
                problems,
                check_strategy,
                kb,
                rules,
                spec,
                kb_hash=kb_hash,
                facts=facts,
                limits=limits,
                locate=locate,
            )
            if check is None:
                continue
            if check.compiled is not None:
                compiled[name] = check.compiled
                if catalog is not None and interface is not None and spec.strategy.line:
                    # Those passed on through a variable; the written-out ones were
                    # reported at their rule's line already.
                    said = {p.message for p in problems}
                    problems.extend(p for p in reason_problems(
                        spec.strategy, catalog, interface, check.compiled.reason_kinds,
                        rules.files[spec.strategy.file].path,
                    ) if p.message not in said)
            checked[name] = check
            problems.extend(check.problems)

    warnings: list[Problem] = []
    if kb is not None and catalog is not None:
        warnings = count_warnings(kb, catalog, _locator(loaded))

    reasoner_result = None
    if reasoner and loaded is not None:
        reasoner_result = _stage(timings, "reasoner", problems, _classify, loaded)
        if reasoner_result is not None:
            problems.extend(reasoner_result.problems)

    return CheckReport(
        paths=paths,
        problems=tuple(_unique(problems)),
        kb=kb,
        rules=rules,
        facts=facts,
        kb_hash=kb_hash,
        compiled=MappingProxyType(compiled),
        checked=MappingProxyType(checked),
        limits=limits,
        timings=MappingProxyType(timings),
        catalog=catalog,
        warnings=tuple(warnings),
        reasoner=reasoner_result,
        loaded=loaded,
    )


#: What each stage is, as a refusal by the sandbox names it ("... took more than 30 s").
_STAGES = {
    "load": "parsing the Turtle files",
    "shacl": "checking the SHACL shapes",
    "extract": "reading the knowledge base from its graph",
    "rules": "reading the rules files",
    "algorithms": "checking the algorithms and parameters against the installed ones",
    "strategies": "reading the strategies (strategies.toml)",
    "structure": "checking the structure (consistency.lp)",
    "links": "checking the contexts' link to run time",
    "reasoner": "HermiT's OWL check",
}


def _stage(
    timings: dict[str, float],
    name: str,
    problems: list[Problem],
    fn: Any,
    *args: Any,
    **kwargs: Any,
) -> Any:
    """Run one stage; its KnowledgeBaseError becomes problems and the stage result None."""
    stage(_STAGES.get(name) or f"checking strategy {name.partition(':')[2]}")
    started = time.perf_counter()
    try:
        return fn(*args, **kwargs)
    except KnowledgeBaseError as exc:
        problems.extend(exc.problems)
        return None
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - started


def _load(ontology_dir: Path, files: FileLimits) -> Any:
    from slipkb.service.kb.loader import load_graph

    return load_graph(ontology_dir, files)


def _shapes(loaded: Any) -> list[Problem]:
    from slipkb.service.kb.shacl import validate_shapes

    return list(validate_shapes(loaded))


def _extract(loaded: Any) -> KnowledgeBase:
    from slipkb.service.kb.extract import extract

    return extract(loaded)


def _installed(kb: KnowledgeBase, loaded: Any, ontology_dir: Path) -> list[Problem]:
    def read(file: str) -> str:
        path = Path(file)
        for candidate in (path, ontology_dir / path.name):
            if candidate.is_file():
                return candidate.read_text(encoding="utf-8")
        raise OSError(file)

    return installed_problems(kb, _locator(loaded), parameter_line=parameter_line_in(read))


def _classify(loaded: Any) -> Any:
    from slipkb.service.kb.reasoner import classify

    return classify(loaded)


def _locator(loaded: Any) -> Any:
    """``loaded.locate`` that also finds a ranking by ``ranking:<subject>:<context>``."""
    if loaded is None:
        return None
    from slipkb.service.kb.loader import local_name
    from slipkb.service.kb.vocab import SLIP

    rankings: dict[str, Any] = {}
    for node in loaded.graph.subjects(SLIP.rankedComponent, None):
        for subject in loaded.graph.objects(node, SLIP.rankedComponent):
            for context in loaded.graph.objects(node, SLIP.forContext):
                key = f"ranking:{local_name(subject)}:{local_name(context)}"
                rankings.setdefault(key, node)

    def locate(name: str) -> tuple[str, int] | None:
        if name.startswith("ranking:"):
            node = rankings.get(name)
            return None if node is None else loaded.locate(node)
        return loaded.locate(name)

    return locate


def _locate(problem: Problem, loaded: Any) -> Problem:
    if loaded is None or problem.subject is None or problem.file:
        return problem
    where = loaded.locate(problem.subject)
    return problem if where is None else replace(problem, file=where[0], line=where[1])


def _unique(problems: list[Problem]) -> list[Problem]:
    seen: set[tuple[str, str, str | None, int | None]] = set()
    out: list[Problem] = []
    for p in problems:
        key = (p.check, p.message, p.file, p.line)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out
