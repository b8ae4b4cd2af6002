"""``slipkb token add|list|remove``, ``--token`` of the client commands, and the serving
policy of ``slipkb serve``: loopback only without tokens, refused beyond it."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest
from cli_runner import slipkb
from processes import serving


def test_token_add_prints_the_secret_once_and_list_and_remove_manage_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "tokens.json"
    added = slipkb(capsys, "token", "add", "--tokens", str(path), "--subject", "cob3 worker",
                   "--roles", "worker", "--robots", "cob3,cob4", "--json")
    assert added.returncode == 0, added.stderr
    token = json.loads(added.stdout)
    assert token["robots"] == ["cob3", "cob4"] and token["secret"].startswith("slipkb_")
    assert token["secret"] not in path.read_text()
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    listed = slipkb(capsys, "token", "list", "--tokens", str(path))
    assert listed.returncode == 0
    assert f"{token['id']}  cob3 worker  roles worker  robots cob3, cob4" in listed.stdout
    assert token["secret"] not in listed.stdout and "sha256" not in listed.stdout
    removed = slipkb(capsys, "token", "remove", "--tokens", str(path), token["id"])
    assert removed.returncode == 0
    assert slipkb(capsys, "token", "list", "--tokens", str(path)).stdout == "no tokens\n"
    missing = slipkb(capsys, "token", "remove", "--tokens", str(path), token["id"])
    assert missing.returncode == 2 and f"no token '{token['id']}'" in missing.stderr


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--roles", "root"], "unknown role 'root'; valid roles: read, plan, edit, worker, admin"),
        (["--roles", ""], "no role given"),
        (["--roles", "worker", "--robots", "r 1"], "robot id 'r 1'"),
    ],
)
def test_bad_token_input_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], options: list[str], message: str
) -> None:
    run = slipkb(capsys, "token", "add", "--tokens", str(tmp_path / "t.json"), "--subject", "a",
                 *options)
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "t.json").exists()


def test_a_malformed_tokens_file_is_located(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "tokens.json"
    path.write_text('{"format": "slipkb-tokens/1", "tokens": [{"id": "X"}]}')
    run = slipkb(capsys, "token", "list", "--tokens", str(path))
    assert run.returncode == 2 and f"{path}: tokens[0].id" in run.stderr


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "::", "robots.example"])
def test_serve_beyond_loopback_without_tokens_refuses_to_start(
    host: str, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "serve", "--host", host, "--port", "0")
    assert run.returncode == 2
    assert f"refusing to listen on {host} without tokens" in run.stderr
    assert "--tokens FILE" in run.stderr


@pytest.mark.e2e
def test_serve_without_tokens_says_it_is_loopback_only(tmp_path: Path) -> None:
    with serving(tmp_path / "serve.log") as service:
        text = service.wait_for_output("the note", lambda t: "loopback only" in t)
    assert "no tokens configured (--tokens FILE): loopback only" in text


@pytest.mark.e2e
def test_client_commands_send_the_token_and_a_refusal_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "tokens.json"
    made = slipkb(capsys, "token", "add", "--tokens", str(path), "--subject", "planner",
                  "--roles", "plan", "--json")
    secret = json.loads(made.stdout)["secret"]
    monkeypatch.delenv("SLIPKB_TOKEN", raising=False)
    with serving(tmp_path / "serve.log", "--tokens", str(path)) as service:
        refused = slipkb(capsys, "task", "set", "--robot", "r1", "--task", "carry",
                         "--url", service.url)
        assert refused.returncode == 2 and "Traceback" not in refused.stderr
        assert "401" in refused.stderr and "pass --token or set SLIPKB_TOKEN" in refused.stderr
        done = slipkb(capsys, "task", "set", "--robot", "r1", "--task", "carry",
                      "--url", service.url, "--token", secret)
        assert done.returncode == 0, done.stderr
        forbidden = slipkb(capsys, "strategy", "set", "ranked", "--url", service.url,
                           "--token", secret)
        assert forbidden.returncode == 2 and "403" in forbidden.stderr
        assert "needs role admin" in forbidden.stderr
        monkeypatch.setenv("SLIPKB_TOKEN", secret)
        listed = slipkb(capsys, "robots", "--url", service.url)
        assert listed.returncode == 0 and "r1" in listed.stdout
        assert "no tokens configured" not in service.output()


def test_a_bad_allowed_origin_is_a_clear_message(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "serve", "--port", "0", "--allow-origin", "https://ops.example/")
    assert run.returncode == 2
    assert "--allow-origin" in run.stderr and "without a path or a trailing slash" in run.stderr
