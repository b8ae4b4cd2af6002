"""The ``slipkb`` command.

Each group of verbs lives in its own module of this package with a ``register(subparsers)``
function that adds its sub-commands, each with ``func`` set to a callable ``(args) -> int`` (the
exit code):

* ``kb``        validate, test, decide, table, strategies (the knowledge base)
* ``history``   kb init, log, show, diff, rollback, set-rank, set-param, put (its history and
  edits through a service)
* ``detect``    detect, calibrate, prototypes (recordings and detectors)
* ``sim``       simulate (the simulated experiment as labelled bags)
* ``evaluate``  evaluate (the paper's tables, adaptive against fixed, measured rankings)
* ``service``   serve, task, robot, robots, events, strategy (the service and its clients)
* ``runtime``   worker, demo (the detector worker and the end-to-end demo)

Which command lives where, and its one-line help, is the table of :mod:`.commands`. The
top-level parser is built from that table alone; only the module of the command given is
imported, so a command costs what it uses and no more (``slipkb --help`` imports no command
module at all).

Errors that slipkb raises on purpose are printed as one clear message (exit 2); a traceback
means a bug in slipkb.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from slipkb.clients.cli.commands import BY_NAME, COMMANDS


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``slipkb`` parser: every command of the table, with ``command``'s in full.

    Args:
        command: a command of the table whose module is imported and registered with all its
            options (and those of the module's other commands); None (or an unknown name)
            imports none, so every command is a bare entry that only names it in
            ``slipkb --help`` and in the usage error of an unknown command.
    """
    parser = argparse.ArgumentParser(
        prog="slipkb",
        description="Select in-hand slip detectors and grasp controllers from the robot's "
        "motion and task context.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    module = BY_NAME[command].module if command in BY_NAME else None
    registered = False
    for entry in COMMANDS:
        if entry.module != module:
            # add_help=False: the bare entry's `-h` is left over for the full parser.
            sub.add_parser(entry.name, help=entry.help, add_help=False)
        elif not registered:
            # At the place of its first command, so the order is the table's either way.
            importlib.import_module(f"{__package__}.{module}").register(sub)
            registered = True
    return parser


def _command_of(argv: Sequence[str]) -> str:
    """The command of ``argv``, found by the bare parser (which answers ``--help`` and a
    missing or unknown command itself, as the full parser would: usage error, exit 2)."""
    known, _ = build_parser().parse_known_args(argv)
    return str(known.command)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``slipkb ARGV`` (default: the process's arguments) and return its exit code.

    Raises:
        SystemExit: as argparse raises it, for ``--help`` (0) and a usage error (2).
    """
    # A list: it is parsed twice (once for the command, once in full).
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    # Imported once a command runs: every command imports it anyway, `--help` need not.
    from slipkb.ontology.errors import SlipkbError

    try:
        return int(args.func(args))
    except SlipkbError as exc:
        print(f"slipkb {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `slipkb table | head`: the reader left; that is not an error of ours.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
