"""docs/authoring.md, run: its snippets in order on a copy of the knowledge base, its commands
as written (``slipkb serve`` and ``slipkb worker`` as real processes), so the guide cannot go
stale."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from cli_runner import slipkb
from processes import STARTUP_SECONDS, SlipkbProcess, free_port, wait_for
from slipkb.clients.planner import PlannerClient

pytestmark = pytest.mark.e2e

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "authoring.md"
#: ```lang append FILE``` / ```lang file FILE``` / ```sh```
FENCE = re.compile(r"^```(\w+)(?: (append|file) (\S+))?\n(.*?)^```\n", re.S | re.M)


def blocks() -> list[tuple[str, str | None, str | None, str]]:
    return [
        (m.group(1), m.group(2), m.group(3), m.group(4))
        for m in FENCE.finditer(GUIDE.read_text(encoding="utf-8"))
    ]


def test_the_guide_has_what_the_issue_asks_for() -> None:
    found = blocks()
    targets = [(how, file) for _, how, file, _ in found if how]
    assert ("append", "ontology/care_o_bot3.ttl") in targets
    assert ("append", "ontology/motion_space.ttl") in targets
    assert ("append", "rules/cases.toml") in targets
    assert any(how == "file" and file and file.endswith(".lp") for how, file in targets)
    assert ("append", "rules/strategies.toml") in targets
    text = GUIDE.read_text(encoding="utf-8")
    for thing in ("slip:Sensor", "slip:algorithm", "slip:Prototype", "slip:TaskContext",
                  "[[case]]", "sim:hold"):
        assert thing in text


def test_the_guide_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kb = tmp_path / "kb"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    background: list[SlipkbProcess] = []

    def expand(line: str) -> list[str]:
        line = line.replace("$KB", str(kb)).replace("$PORT", str(port))
        return shlex.split(line)

    try:
        for lang, how, file, body in blocks():
            if how is not None:
                assert file is not None
                path = kb / file
                if how == "file":
                    assert not path.exists(), f"{file} exists already"
                    path.write_text(body, encoding="utf-8")
                else:
                    with path.open("a", encoding="utf-8") as out:
                        out.write(body)
                continue
            if lang != "sh":
                continue
            for line in body.splitlines():
                if not line.strip() or line.startswith("#"):
                    continue
                argv = expand(line.removesuffix("&").strip())
                assert argv[0] == "slipkb", line
                if line.endswith("&"):
                    process = SlipkbProcess(argv[1:], tmp_path / f"{argv[1]}.log")
                    background.append(process)
                    process.start()
                    if argv[1] == "serve":
                        process.wait_for_output(
                            "the service to listen",
                            lambda out: "slipkb service listening on" in out,
                            timeout=STARTUP_SECONDS,
                        )
                    continue
                run = slipkb(capsys, *argv[1:])
                assert run.returncode == 0, f"{line}\n{run.stdout}\n{run.stderr}"
                check(argv, run.stdout)
        with PlannerClient(url, timeout=5.0) as client:

            def acknowledged() -> bool:
                ack = client.robot("cob").acknowledged
                return (
                    ack is not None
                    and ack.detector == "tactile_slip_detector"
                    and ack.controller == "gentle_tighten_controller"
                )

            wait_for("the worker to run the guide's decision", acknowledged, timeout=60)
            ack = client.robot("cob").acknowledged
            assert ack is not None and ack.controller_parameters is not None
            # the values stated in the guide, and the schema's defaults for the rest
            assert ack.controller_parameters["gain"] == 0.2
            assert ack.controller_parameters["max_ratio"] == 4.0
    finally:
        for process in reversed(background):
            process.stop()


def check(argv: list[str], out: str) -> None:
    """What the guide says each command prints."""
    command = argv[1]
    if command == "algorithms":
        for name in ("force_projection", "tactile_flow", "slip_fusion", "tighten_on_slip"):
            assert name in out
    elif command == "validate":
        assert out.startswith("OK")
    elif command == "strategies":
        assert "fewest_sensors" in out
    elif command == "decide" and "fewest_sensors" in argv:
        assert "force_slip_detector" in out and "needs the fewest sensors (1)" in out
    elif command == "decide":
        assert "wrist_force_slip_detector" in out and "gentle_tighten_controller" in out
