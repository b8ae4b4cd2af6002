"""The table of the ``slipkb`` commands: each one's name, the module that registers it, its help.

:mod:`.main` builds the top-level parser from this table alone, so ``slipkb --help`` and an
unknown command import no command module, and a command given imports only its own module
(``slipkb decide`` does not pay for numpy, rosbags or httpx). This module therefore imports
nothing of slipkb. The one-line help of a command is written here only: each module's
``register`` adds its commands with :func:`add_command`, which takes the help from the table.
"""

from __future__ import annotations

import argparse
from typing import Any, NamedTuple


class Command(NamedTuple):
    """One command of ``slipkb`` (a named tuple: dataclasses would cost ``--help`` 8 ms).

    Attributes:
        name: the word on the command line, e.g. ``decide``.
        module: the module of this package whose ``register(sub)`` adds it, e.g. ``kb``.
        help: the one-line help that ``slipkb --help`` lists.
    """

    name: str
    module: str
    help: str


# In the order `slipkb --help` lists them; the commands of one module together, in the order
# its `register` adds them (a test checks that each module adds exactly its commands).
COMMANDS: tuple[Command, ...] = (
    Command("validate", "kb", "check the knowledge base: Turtle, SHACL, rules, OWL"),
    Command("test", "kb", "run the decision test cases (rules/cases.toml)"),
    Command("decide", "kb", "the detector and controller for a context, explained"),
    Command("table", "kb", "the whole decision table of a strategy"),
    Command("strategies", "kb", "list the selection strategies"),
    Command(
        "algorithms",
        "algorithms",
        "the installed algorithms and controllers a knowledge base can name, with parameters",
    ),
    Command(
        "kb",
        "history",
        "a served knowledge base's history and edits: init, log, show, diff, set-rank, ...",
    ),
    Command("detect", "detect", "run a slip detector over a recording and print its slip events"),
    Command(
        "calibrate", "detect", "a detector's threshold from no-slip or labelled recordings"
    ),
    Command("convert", "detect", "write a ROS bag as a CSV recording"),
    Command("prototypes", "detect", "motion-monitor prototypes"),
    Command(
        "monitor", "monitor", "score the motion monitor on a labelled recording (accuracy, recall)"
    ),
    Command(
        "simulate", "sim", "write labelled bags of the paper's 7-action experiment (simulated)"
    ),
    Command(
        "evaluate",
        "evaluate",
        "Tables 1-2 of the paper with adaptive columns against every fixed detector, "
        "rankings measured on a training set",
    ),
    Command("serve", "service", "run the decision service (HTTP + worker push channel)"),
    Command("task", "service", "set a robot's task context"),
    Command("motion", "service", "announce the motion a robot is about to start, or cancel it"),
    Command("robot", "service", "show, register or remove one robot"),
    Command("robots", "service", "list the robots the service knows"),
    Command("events", "service", "follow a robot's events (decisions, slips, actions)"),
    Command("strategy", "service", "swap the running service's selection strategy"),
    Command("token", "tokens", "the tokens file of `slipkb serve --tokens`: add, list, remove"),
    Command(
        "worker",
        "runtime",
        "run a robot's detector worker (motion monitor, detector, grasp controller)",
    ),
    Command(
        "demo",
        "runtime",
        "run the service, a simulated robot with its worker, and a scripted planner",
    ),
)

BY_NAME: dict[str, Command] = {command.name: command for command in COMMANDS}


def add_command(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, **kwargs: Any
) -> argparse.ArgumentParser:
    """``sub.add_parser(name, help=<the table's help>, **kwargs)``: a command module's parser.

    Args:
        sub: the ``slipkb`` parser's sub-commands, as ``register(sub)`` is given them.
        name: a command of :data:`COMMANDS`.
        **kwargs: the other arguments of ``add_parser`` (``description``, ...), not ``help``.

    Raises:
        KeyError: ``name`` is not in the table (a command must be listed there to be found).
    """
    return sub.add_parser(name, help=BY_NAME[name].help, **kwargs)
