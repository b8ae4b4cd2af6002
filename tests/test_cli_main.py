"""The ``slipkb`` command as a whole: the table of commands, the parser built from it, and what
a command imports (only its own module; ``--help`` none).

What a command imports is checked in a fresh interpreter: this test process has imported every
module long ago. How fast the command starts is measured, not asserted (a busy machine is
slow); these tests keep the structure that makes it fast.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import pytest
from cli_runner import slipkb
from slipkb.clients.cli.commands import BY_NAME, COMMANDS

COMMAND_MODULES = sorted({c.module for c in COMMANDS})


def _imported_after(code: str) -> dict[str, list[str]]:
    """Run ``code`` in a fresh interpreter; the slipkb command modules, and the heavy third
    parties, that it imported."""
    probe = (
        "import json, sys\n"
        f"{code}\n"
        "print(json.dumps({\n"
        "    'cli': sorted(m.rpartition('.')[2] for m in sys.modules\n"
        "                  if m.startswith('slipkb.clients.cli.')),\n"
        "    'heavy': sorted(m for m in ('httpx', 'numpy', 'rosbags', 'matplotlib', 'fastapi',\n"
        "                                'uvicorn', 'clingo', 'rdflib', 'asyncio')\n"
        "                    if m in sys.modules),\n"
        "}))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=False
    )
    assert run.returncode == 0, run.stderr
    result: dict[str, list[str]] = json.loads(run.stdout.splitlines()[-1])
    return result


def test_every_command_is_in_the_table_once() -> None:
    names = [c.name for c in COMMANDS]
    assert len(names) == len(set(names)) == len(BY_NAME)
    assert all(c.help and "\n" not in c.help for c in COMMANDS)


def _parser(add: Callable[[Any], None]) -> tuple[argparse.ArgumentParser, Any]:
    parser = argparse.ArgumentParser(prog="slipkb")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add(sub)
    return parser, sub


@pytest.mark.parametrize("module", COMMAND_MODULES)
def test_each_module_registers_exactly_its_commands_of_the_table(module: str) -> None:
    """In the table's order and with the table's help, so that the bare entries `slipkb
    --help` lists are what the module would list."""
    ours = [c for c in COMMANDS if c.module == module]
    registered, sub = _parser(importlib.import_module(f"slipkb.clients.cli.{module}").register)
    assert list(sub.choices) == [c.name for c in ours]
    bare, _ = _parser(lambda s: [s.add_parser(c.name, help=c.help) for c in ours])
    assert registered.format_help() == bare.format_help()


def test_help_lists_every_command_of_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "--help")
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("usage: slipkb [-h] COMMAND ...")
    listed = [line.split()[0] for line in run.stdout.splitlines() if line.startswith("    ")
              and not line.startswith("     ")]
    assert listed == [c.name for c in COMMANDS]
    text = " ".join(run.stdout.split())  # argparse wraps a long help over lines
    for command in COMMANDS:
        assert " ".join(command.help.split()) in text


def test_the_top_level_parser_imports_no_command_module() -> None:
    imported = _imported_after(
        "from slipkb.clients.cli.main import build_parser\n"
        "build_parser().format_help()"
    )
    assert imported["cli"] == ["commands", "main"]
    assert imported["heavy"] == []


def test_importing_the_clients_package_imports_no_http_client() -> None:
    imported = _imported_after("import slipkb.clients.cli")
    assert imported["heavy"] == []


def test_a_command_imports_only_its_own_module() -> None:
    imported = _imported_after(
        "from slipkb.clients.cli import main\n"
        "try:\n"
        "    main(['decide', '--help'])\n"
        "except SystemExit:\n"
        "    pass"
    )
    assert set(imported["cli"]) & set(COMMAND_MODULES) == {"kb"}
    assert imported["heavy"] == []


def test_decide_help_is_the_full_command(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "decide", "--help")
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("usage: slipkb decide [-h] --motion MOTION --task TASK")
    for option in ("--sensors", "--strategy", "--json", "--url", "--kb DIR"):
        assert option in run.stdout


def test_an_unknown_command_is_a_usage_error_listing_the_valid_ones(
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = slipkb(capsys, "fly", "--motion", "hold")
    assert run.returncode == 2
    assert run.stdout == ""
    choices = ", ".join(repr(c.name) for c in COMMANDS)
    assert f"slipkb: error: argument COMMAND: invalid choice: 'fly' (choose from {choices})" in (
        run.stderr)


def test_no_command_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys)
    assert run.returncode == 2
    assert "the following arguments are required: COMMAND" in run.stderr


@pytest.mark.parametrize(
    ("argv", "usage"),
    [
        (["task", "set", "--help"], "usage: slipkb task set [-h] --robot ROBOT --task TASK"),
        (["robot", "show", "--help"], "usage: slipkb robot show [-h] [--json]"),
        (["strategy", "set", "--help"],
         "usage: slipkb strategy set [-h] [--url URL] [--token SECRET] name"),
        (["prototypes", "learn", "--help"],
         "usage: slipkb prototypes learn [-h] (--bag BAG | --csv CSV | --simulate)"),
    ],
)
def test_grouped_verbs_have_their_own_help(
    argv: list[str], usage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, *argv)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith(usage)


def test_a_group_without_its_action_is_the_groups_usage_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = slipkb(capsys, "task")
    assert run.returncode == 2
    assert run.stderr.startswith("usage: slipkb task [-h] ACTION ...")
    assert "slipkb task: error: the following arguments are required: ACTION" in run.stderr


def test_the_clients_package_names_resolve_lazily_to_their_modules() -> None:
    import slipkb.clients as clients
    from slipkb.clients import errors, planner

    for name in clients.__all__:
        home = errors if hasattr(errors, name) else planner
        assert getattr(clients, name) is getattr(home, name)
        assert name in dir(clients)
    with pytest.raises(AttributeError, match="no attribute 'PlanerClient'"):
        _ = clients.PlanerClient
