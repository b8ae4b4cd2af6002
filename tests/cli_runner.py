"""The ``slipkb`` command run in the test process: ``main(argv)`` with pytest's ``capsys``.

:func:`slipkb` gives what a subprocess run would (exit code, stdout, stderr) without starting
Python and loading the knowledge base again for each call. The exit code is ``main``'s return
value, or the code of the ``SystemExit`` that argparse raises for a usage error (2).
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from slipkb.clients.cli import main

__all__ = ["Run", "slipkb"]


@dataclass(frozen=True)
class Run:
    """One run of the command, named like :class:`subprocess.CompletedProcess`'s fields."""

    returncode: int
    stdout: str
    stderr: str


def slipkb(capsys: pytest.CaptureFixture[str], *argv: str) -> Run:
    """``slipkb ARGV`` in this process; what it printed before is not part of the result."""
    capsys.readouterr()
    try:
        code = main(list(argv))
    except SystemExit as exc:  # as the interpreter maps it to an exit status
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    out, err = capsys.readouterr()
    return Run(code, out, err)
