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
