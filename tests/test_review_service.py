"""Regressions found in review: `slipkb serve` reloading from disk, a cases file without
``[[case]]`` tables."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.engine.cases import load_cases
from slipkb.service.kb.paths import kb_paths


def _copy_kb(dest: Path) -> Path:
    paths = kb_paths()
    shutil.copytree(paths.ontology_dir, dest / "ontology", ignore=shutil.ignore_patterns("*.py"))
    shutil.copytree(paths.rules_dir, dest / "rules", ignore=shutil.ignore_patterns("*.py"))
    return dest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.e2e
def test_serve_reload_reads_the_edited_knowledge_base_from_disk(tmp_path: Path) -> None:
    kb = _copy_kb(tmp_path / "kb")
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "slipkb.clients", "serve", "--port", str(port), "--kb", str(kb)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        deadline = time.monotonic() + 60
        before = None
        while time.monotonic() < deadline and before is None:  # bounded wait for readiness
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            try:
                before = httpx.get(f"{url}/v1/ready", timeout=1.0).json()["kb_hash"]
            except httpx.HTTPError:
                time.sleep(0.1)
        assert before is not None, "slipkb serve did not become ready within 60 s"

        with (kb / "rules" / "ranked.lp").open("a", encoding="utf-8") as f:
            f.write("% an edit that changes the content hash, not a decision\n")
        reloaded = httpx.post(f"{url}/v1/kb/reload", timeout=30.0)
        assert reloaded.status_code == 200, reloaded.text
        assert reloaded.json()["previous_kb_hash"] == before
        assert reloaded.json()["kb_hash"] != before

        with (kb / "rules" / "ranked.lp").open("a", encoding="utf-8") as f:
            f.write("bad(X) :- .\n")
        refused = httpx.post(f"{url}/v1/kb/reload", timeout=30.0)
        assert refused.status_code == 422
        assert "ranked.lp" in refused.text
        live = httpx.get(f"{url}/v1/ready", timeout=5.0).json()["kb_hash"]
        assert live == reloaded.json()["kb_hash"]  # the broken edit left the old one live
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ('[case]\nname = "a"\nmotion = "hold"\n', 1),
        ('# one case\ncase = "hold"\n', 2),
    ],
)
def test_cases_without_case_tables_are_refused_not_passed(
    tmp_path: Path, text: str, line: int
) -> None:
    path = tmp_path / "cases.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(KnowledgeBaseError) as caught:
        load_cases(path)
    (problem,) = caught.value.problems
    assert problem.check == "cases"
    assert "[[case]]" in problem.message
    assert (problem.file, problem.line) == (str(path), line)


def test_serve_with_a_bad_port_or_setting_is_a_clear_message(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipkb.clients.cli import main

    assert main(["serve", "--port", "70000"]) == 2
    err = capsys.readouterr().err
    assert "--port" in err and "65535" in err and "Traceback" not in err

    monkeypatch.setenv("SLIPKB_MAX_BODY_BYTES", "0")
    assert main(["serve", "--port", "0"]) == 2
    assert "SLIPKB_MAX_BODY_BYTES" in capsys.readouterr().err


@pytest.mark.parametrize(("cmd", "spec"), [("decide", "fixed:"), ("table", "fixed:Bad-1")])
def test_a_bad_fixed_argument_lists_the_detectors(
    capsys: pytest.CaptureFixture[str], cmd: str, spec: str
) -> None:
    from slipkb.clients.cli import main

    context = ["--motion", "hold", "--task", "place"] if cmd == "decide" else []
    assert main([cmd, *context, "--strategy", spec]) == 2
    err = capsys.readouterr().err
    assert "valid: combined_slip_detector, force_slip_detector, tactile_slip_detector" in err


def test_decide_refuses_kb_together_with_url(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slipkb.clients.cli import main

    argv = ["decide", "--motion", "hold", "--task", "place", "--kb", str(tmp_path)]
    assert main([*argv, "--url", "http://127.0.0.1:9"]) == 2
    assert "--kb and --url" in capsys.readouterr().err


def test_a_folder_named_like_a_turtle_file_does_not_crash_validate(tmp_path: Path) -> None:
    from slipkb.service.engine.validate import check_kb, content_hash

    kb = _copy_kb(tmp_path / "kb")
    before = content_hash(kb_paths(kb))
    (kb / "ontology" / "drafts.ttl").mkdir()
    (kb / "rules" / "old.lp").mkdir()
    assert content_hash(kb_paths(kb)) == before  # folders are not part of the knowledge base
    report = check_kb(kb)
    assert [p.check for p in report.problems] == ["asp_read"]  # the rules loader names it
    assert report.problems[0].file == str(kb / "rules" / "old.lp")


def test_one_node_display_serves_extraction_and_shacl_messages() -> None:
    from rdflib import BNode, Literal, URIRef
    from slipkb.service.kb import shacl
    from slipkb.service.kb.extract import reader as extract_reader
    from slipkb.service.kb.loader import show_node

    assert show_node(URIRef("https://slipkb.org/cob3#wrench_sensor")) == "wrench_sensor"
    assert show_node(Literal("abc")) == "'abc'"
    assert show_node(BNode()) == "a blank node"
    assert extract_reader.show_node is show_node and shacl.show_node is show_node


@pytest.mark.e2e
def test_robots_listing_says_what_is_not_reported_yet(tmp_path: Path) -> None:
    # Regression: `slipkb robots` printed "motion None" for a robot whose worker never spoke.
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "slipkb.clients", "serve", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # bounded wait for readiness
            assert proc.poll() is None, "slipkb serve exited"
            try:
                if httpx.get(f"{url}/v1/ready", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        assert httpx.put(f"{url}/v1/robots/cob3/task", json={"task": "carry"}).status_code == 200
        listed = subprocess.run(
            [sys.executable, "-m", "slipkb.clients", "robots", "--url", url],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert listed.returncode == 0, listed.stderr
        assert "cob3: task carry, motion (not reported), no decision" in listed.stdout
        assert "None" not in listed.stdout
        verbs = (["task", "set", "--robot", "cob3", "--task", "pick"], ["robot", "show", "cob3"])
        for verb in verbs:
            shown = subprocess.run(
                [sys.executable, "-m", "slipkb.clients", *verb, "--url", url],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert shown.returncode == 0, shown.stderr
            assert "robot cob3: task pick, motion (not reported)" in shown.stdout
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
