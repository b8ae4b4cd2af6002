"""``slipkb validate | test | decide | table | strategies``: the knowledge-base verbs.

Every verb takes ``--kb DIR`` (a folder with ``ontology/`` and ``rules/``; default: the
knowledge base packaged with slipkb). Unknown strategy, context or sensor names end with a
message that lists the valid ones (exit 2, printed by ``slipkb.clients.cli``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.options import add_token, parse_sensors, positive_seconds
from slipkb.clients.cli.render import decision_table, render_decision

if TYPE_CHECKING:
    from slipkb.ontology.errors import Problem


def register(sub: Any) -> None:
    """Add the knowledge-base sub-commands to the ``slipkb`` parser."""
    p = add_command(sub, "validate")
    _kb_option(p)
    p.add_argument("--no-reasoner", action="store_true",
                   help="skip the OWL consistency check with HermiT (it starts a JVM)")
    p.add_argument("--rules-timeout", type=positive_seconds, default=None, metavar="S",
                   help="seconds one clingo run of the rules may take (default 20)")
    p.set_defaults(func=cmd_validate)

    p = add_command(sub, "test")
    _kb_option(p)
    p.set_defaults(func=cmd_test)

    p = add_command(sub, "decide")
    p.add_argument("--motion", required=True, help="motion context, e.g. move_base")
    p.add_argument("--task", required=True, help="task context, e.g. hand_over")
    p.add_argument("--sensors", default=None,
                   help="comma-separated available sensors (default: all; '' or none: no sensor)")
    p.add_argument("--strategy", default=None,
                   help="ranked, expected_cost, fixed or fixed:DETECTOR (default: ranked)")
    p.add_argument("--json", action="store_true", help="print the decision as JSON")
    p.add_argument("--url", default=None,
                   help="ask a running slipkb service instead of the local knowledge base")
    add_token(p)
    _kb_option(p)
    p.set_defaults(func=cmd_decide)

    p = add_command(sub, "table")
    p.add_argument("--strategy", default=None, help="strategy (default: ranked)")
    _kb_option(p)
    p.set_defaults(func=cmd_table)

    p = add_command(sub, "strategies")
    _kb_option(p)
    p.set_defaults(func=cmd_strategies)


def _kb_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kb", type=Path, default=None, metavar="DIR",
                        help="knowledge base folder with ontology/ and rules/ (default: packaged)")


# --- validate ------------------------------------------------------------------------------------


def cmd_validate(args: argparse.Namespace) -> int:
    from slipkb.service.engine.limits import EngineLimits
    from slipkb.service.engine.validate import check_kb

    limits = EngineLimits() if args.rules_timeout is None else EngineLimits(args.rules_timeout)
    report = check_kb(args.kb, reasoner=not args.no_reasoner, limits=limits)
    for problem in report.problems:
        print(problem)
    if report.problems:
        _warnings(report.warnings)
        print(f"{len(report.problems)} problem(s) found", file=sys.stderr)
        return 1
    kb = report.kb
    if kb is None or report.rules is None:  # cannot happen: no problems means every stage ran
        return 1
    strategies = []
    for name, check in report.checked.items():
        compiled = report.compiled.get(name)
        if compiled is not None:
            strategies.append(f"{name} ({len(compiled.table)} decisions)")
        else:
            strategies.append(f"{name} ({check.scenarios} scenarios checked, others on demand)")
    compile_s = sum(v for k, v in report.timings.items() if k != "reasoner")
    print(
        f"OK {report.kb_hash}: {len(kb.detectors)} detectors, {len(kb.controllers)} "
        f"controllers, {len(kb.motion_contexts)} motion x {len(kb.task_contexts)} task contexts; "
        f"{len(report.rules.files)} rules files; strategies "
        + ", ".join(strategies)
        + f"; checks and compile {compile_s:.2f} s"
    )
    if report.reasoner is not None:
        inferred = getattr(report.reasoner, "inferred", ())
        print(f"OWL: consistent (HermiT, {report.reasoner.seconds:.2f} s, "
              f"{len(inferred)} inferred class memberships)")
    else:
        print("OWL: not checked (--no-reasoner)")
    _warnings(report.warnings)
    return 0


def _warnings(warnings: Iterable[Problem]) -> None:
    """What is said but does not stop the knowledge base (a ranking without the counts a
    strategy needs: it is charged the worst case)."""
    for warning in warnings:
        print(f"warning: {warning}")


# --- test ----------------------------------------------------------------------------------------


def cmd_test(args: argparse.Namespace) -> int:
    from slipkb.service.engine.cases import CASES_FILE, load_cases, run_cases
    from slipkb.service.engine.snapshot import load_snapshot

    snapshot = load_snapshot(args.kb)
    cases = load_cases(snapshot.paths.rules_dir / CASES_FILE)
    results = run_cases(snapshot, cases)
    for r in results:
        status = "PASS" if r.passed else "FAIL"
        print(f"{status} {r.case.name} [{r.case.strategy}]")
        if not r.passed:
            print(f"     {r.case.file}:{r.case.line}: {r.message}")
    failed = sum(not r.passed for r in results)
    print(f"{len(results) - failed} passed, {failed} failed ({snapshot.kb_hash})")
    return 1 if failed else 0


# --- decide --------------------------------------------------------------------------------------


def cmd_decide(args: argparse.Namespace) -> int:
    if args.url:
        # The service's client verbs live in one module; `decide --url` is one of them.
        from slipkb.clients.cli import service

        return service.remote_decide(args)
    from slipkb.service.engine.snapshot import load_snapshot

    _check_strategy_name(args.strategy, args.kb)
    snapshot = load_snapshot(args.kb)
    decision = snapshot.decide(args.motion, args.task, parse_sensors(args.sensors), args.strategy)
    if args.json:
        print(json.dumps(decision.to_json(), indent=2))
    else:
        print(
            render_decision(
                motion=decision.motion,
                task=decision.task,
                sensors=decision.sensors,
                detector=decision.detector,
                controller=decision.controller,
                summary=decision.explanation.summary,
                candidates=decision.explanation.candidates,
                strategy=decision.strategy,
                kb_hash=decision.kb_hash,
            )
        )
    return 0


def _check_strategy_name(spec: str | None, kb: str | None = None) -> None:
    """Fail on an unknown strategy name before the (slow) knowledge-base load.

    Only the name, against the strategies the knowledge base declares: a ``fixed:DETECTOR``
    argument is checked against the loaded knowledge base's detectors, so the message can
    list them.
    """
    from slipkb.service.engine.strategies import read_strategies
    from slipkb.service.kb.paths import kb_paths

    if spec:
        read_strategies(kb_paths(kb).rules_dir).get(spec.strip().partition(":")[0])


# --- table, strategies ---------------------------------------------------------------------------


def cmd_table(args: argparse.Namespace) -> int:
    from slipkb.service.engine.snapshot import load_snapshot

    _check_strategy_name(args.strategy, args.kb)
    snapshot = load_snapshot(args.kb)
    table = snapshot.table(args.strategy)
    for line in decision_table(table.strategy, table.kb_hash, list(table)):
        print(line)
    return 0


def cmd_strategies(args: argparse.Namespace) -> int:
    from slipkb.service.engine.strategies import read_strategies
    from slipkb.service.kb.paths import kb_paths

    rules_dir = kb_paths(args.kb).rules_dir
    catalog = read_strategies(rules_dir)  # the knowledge base's own (rules/strategies.toml)
    for name, strategy in catalog.strategies.items():
        marks = []
        if name == catalog.default:
            marks.append("default")
        if strategy.parameter is not None:
            marks.append(f"{name}:{strategy.parameter.kind.upper()}")
        if not (rules_dir / strategy.file).is_file():
            marks.append(f"missing {strategy.file}")
        suffix = f" [{', '.join(marks)}]" if marks else ""
        print(f"{name}{suffix}: {strategy.description}")
    return 0
