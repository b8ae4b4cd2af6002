"""The runtime verbs of the ``slipkb`` command (``worker``, ``demo``): their options.

The demo itself is in ``test_demo.py``; workers against a real service in
``test_worker_e2e.py``.
"""

from __future__ import annotations

import pytest
from slipkb.clients.cli import main


@pytest.mark.parametrize(
    "argv",
    [
        # (a source that fails at once, so that without the check the call ends, not hangs)
        ["worker", "--robot", "r", "--service", "http://127.0.0.1:9", "--source",
         "bag:/nonexistent/none.bag", "--fast", "--duration", "nan"],
        ["worker", "--robot", "r", "--service", "http://127.0.0.1:9", "--source", "sim:hold",
         "--duration", "-1"],
        ["demo", "--timeout", "nan"],
    ],
)
def test_run_lengths_must_be_finite_positive_seconds(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    # NaN never compares greater: a NaN duration or timeout would run without end.
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "expected a finite number of seconds > 0" in capsys.readouterr().err


def test_a_bad_service_in_the_list_is_named_before_the_worker_starts(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(["worker", "--robot", "r", "--service", "http://127.0.0.1:9,127.0.0.1:10",
                 "--source", "sim:hold", "--duration", "1"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("slipkb worker: error: service URL 2 of 2 in "
                          "'http://127.0.0.1:9,127.0.0.1:10': service URL '127.0.0.1:10': "
                          "expected http://HOST:PORT"), err
    assert "Traceback" not in err
