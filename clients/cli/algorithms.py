"""``slipkb algorithms``: what a knowledge base can name in ``slip:algorithm``.

Lists the installed algorithms (processing components) and controller algorithms, slipkb's
own and every plugin's (the ``slipkb.algorithms`` and ``slipkb.controllers`` entry points),
with their port types and typed parameters: what a knowledge engineer writes a new detector or
controller from (docs/authoring.md).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from slipkb.clients.cli.commands import add_command


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = add_command(sub, "algorithms")
    p.add_argument("name", nargs="?", default=None,
                   help="show one algorithm or controller algorithm only")
    p.add_argument("--json", action="store_true", help="print the catalog as JSON")
    p.set_defaults(func=cmd_algorithms)


def cmd_algorithms(args: argparse.Namespace) -> int:
    from slipkb.ontology.algorithms import load_catalog
    from slipkb.ontology.errors import UnknownNameError

    catalog = load_catalog()
    entries: list[dict[str, Any]] = [
        {
            "name": a.name,
            "kind": "algorithm",
            "doc": a.doc,
            "inputs": list(a.inputs),
            "output": a.output,
            "parameters": [_spec(s) for s in a.parameters],
            "output_parameters": [_spec(s) for s in a.output_parameters],
        }
        for a in catalog.algorithms.values()
    ] + [
        {
            "name": c.name,
            "kind": "controller",
            "doc": c.doc,
            "inputs": [c.input],
            "parameters": [_spec(s) for s in c.parameters],
        }
        for c in catalog.controllers.values()
    ]
    if args.name is not None:
        entries = [e for e in entries if e["name"] == args.name]
        if not entries:
            raise UnknownNameError(
                "algorithm", args.name, [*catalog.algorithms, *catalog.controllers]
            )
    if args.json:
        print(json.dumps({"entries": entries, "problems": list(catalog.problems)}, indent=2))
        return 0
    for entry in entries:
        ports = f"({', '.join(entry['inputs'])})"
        if entry["kind"] == "algorithm":
            ports += f" -> {entry['output']}"
        print(f"{entry['name']} [{entry['kind']}] {ports}: {entry['doc']}")
        for group in ("parameters", "output_parameters"):
            for spec in entry.get(group, ()):
                where = " (as the detector's output)" if group == "output_parameters" else ""
                print(f"    {spec['name']}: {spec['describe']}{where} - {spec['doc']}")
    for problem in catalog.problems:
        print(f"problem: {problem}")
    return 1 if catalog.problems else 0


def _spec(spec: Any) -> dict[str, Any]:
    return {
        "name": spec.name,
        "kind": spec.kind,
        "unit": spec.unit,
        "default": spec.default,
        "minimum": spec.minimum,
        "maximum": spec.maximum,
        "exclusive": spec.exclusive,
        "doc": spec.doc,
        "describe": spec.describe(),
    }
