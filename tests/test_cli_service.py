"""The service verbs of the ``slipkb`` command: ``serve``'s start-up checks, and the planner's
``robots``, ``task set`` and ``robot show`` against a real ``slipkb serve`` process."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from cli_runner import slipkb
from processes import serving
from slipkb.clients.cli import main


def test_serve_with_a_bad_port_or_setting_is_a_clear_message(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["serve", "--port", "70000"]) == 2
    err = capsys.readouterr().err
    assert "--port" in err and "65535" in err and "Traceback" not in err

    monkeypatch.setenv("SLIPKB_MAX_BODY_BYTES", "0")
    assert main(["serve", "--port", "0"]) == 2
    assert "SLIPKB_MAX_BODY_BYTES" in capsys.readouterr().err


@pytest.mark.e2e
def test_robots_listing_says_what_is_not_reported_yet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Regression: `slipkb robots` printed "motion None" for a robot whose worker never spoke.
    with serving(tmp_path / "serve.log") as service:
        url = service.url
        assert httpx.put(f"{url}/v1/robots/cob3/task", json={"task": "carry"}).status_code == 200
        listed = slipkb(capsys, "robots", "--url", url)
        assert listed.returncode == 0, listed.stderr
        assert "cob3: task carry, motion (not reported), no decision" in listed.stdout
        assert "None" not in listed.stdout
        verbs = (["task", "set", "--robot", "cob3", "--task", "pick"], ["robot", "show", "cob3"])
        for verb in verbs:
            shown = slipkb(capsys, *verb, "--url", url)
            assert shown.returncode == 0, shown.stderr
            assert "robot cob3: task pick, motion (not reported)" in shown.stdout


@pytest.mark.e2e
def test_motion_announces_and_cancels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with serving(tmp_path / "serve.log") as service:
        url = service.url
        assert httpx.put(f"{url}/v1/robots/cob3/task", json={"task": "carry"}).status_code == 200
        run = slipkb(capsys, "motion", "cob3", "move_base", "--duration", "3.2", "--url", url)
        assert run.returncode == 0, run.stderr
        assert "robot cob3: task carry, motion move_base" in run.stdout
        assert "set by:   command: move_base commanded by planner for 3.2 s; not yet " \
            "confirmed by the monitor" in run.stdout
        assert "command:  move_base for 3.2 s by planner, pending" in run.stdout
        run = slipkb(capsys, "motion", "cob3", "--cancel", "--url", url)
        assert run.returncode == 0, run.stderr
        assert "command:  move_base for 3.2 s by planner, ended" in run.stdout
        run = slipkb(capsys, "motion", "cob3", "fly", "--duration", "1", "--url", url)
        assert run.returncode != 0 and "move_base" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["motion", "cob3", "move_base"], "needs a CONTEXT and --duration"),
        (["motion", "cob3", "--duration", "2"], "needs a CONTEXT and --duration"),
        (["motion", "cob3", "move_base", "--cancel"], "--cancel takes no CONTEXT"),
    ],
)
def test_motion_without_what_it_needs_says_so(
    capsys: pytest.CaptureFixture[str], argv: list[str], said: str
) -> None:
    assert main([*argv, "--url", "http://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err
