"""The ``slipkb`` command.

Each group of verbs lives in its own module of this package with a ``register(subparsers)``
function that adds its sub-commands, each with ``func`` set to a callable ``(args) -> int`` (the
exit code):

* ``kb``        validate, test, decide, table, strategies (the knowledge base)
* ``detect``    detect, calibrate, prototypes (recordings and detectors)
* ``sim``       simulate, evaluate (the simulated experiment and the paper's tables)
* ``service``   serve, task, robot, robots, events, strategy (the service and its clients)
* ``runtime``   worker, demo (the detector worker and the end-to-end demo)

Errors that slipkb raises on purpose are printed as one clear message (exit 2); a traceback
means a bug in slipkb.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMAND_MODULES = ("kb", "detect", "sim", "service", "runtime")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slipkb",
        description="Select in-hand slip detectors and grasp controllers from the robot's "
        "motion and task context.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        importlib.import_module(f"{__package__}.{module_name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from slipkb.ontology.errors import SlipkbError

    parser = build_parser()
    args = parser.parse_args(argv)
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
