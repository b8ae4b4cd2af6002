"""``slipkb token add|list|remove``, ``--token`` of the client commands, and the serving
policy of ``slipkb serve``: loopback only without tokens, refused beyond it."""

from __future__ import annotations

import json
import os
import shutil
import ssl
import stat
import subprocess
from pathlib import Path

import httpx
import pytest
from cli_runner import slipkb
from processes import SlipkbProcess, free_port, serving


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


def test_serve_with_a_missing_or_malformed_tokens_file_says_where(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = slipkb(capsys, "serve", "--port", "0", "--tokens", str(tmp_path / "none.json"))
    assert missing.returncode == 2 and "cannot read the tokens file" in missing.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "slipkb-tokens/1", "tokens": [{"id": "abcd", "subject": 1}]}')
    run = slipkb(capsys, "serve", "--port", "0", "--tokens", str(bad))
    assert run.returncode == 2 and f"{bad}: tokens[0].subject" in run.stderr


def test_serve_ssl_options_go_together(capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "serve", "--port", "0", "--ssl-certfile", "cert.pem")
    assert run.returncode == 2 and "--ssl-certfile and --ssl-keyfile go together" in run.stderr


@pytest.mark.e2e
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_serve_speaks_tls_with_the_certificate_it_is_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
         "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
         "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True, timeout=60,
    )
    tokens = tmp_path / "tokens.json"
    made = slipkb(capsys, "token", "add", "--tokens", str(tokens), "--subject", "ops",
                  "--roles", "read", "--json")
    secret = json.loads(made.stdout)["secret"]
    port = free_port()
    with SlipkbProcess(["serve", "--port", str(port), "--tokens", str(tokens),
                        "--ssl-certfile", str(cert), "--ssl-keyfile", str(key)],
                       tmp_path / "serve.log") as proc:
        proc.start()
        proc.wait_for_output("the listening line", lambda t: "listening on https://" in t)
        url = f"https://127.0.0.1:{port}"
        with httpx.Client(verify=ssl.create_default_context(cafile=str(cert)),
                          timeout=10) as http:
            assert http.get(f"{url}/v1/ready").status_code == 200
            assert http.get(f"{url}/v1/strategies").status_code == 401
            assert http.get(f"{url}/v1/strategies",
                            headers={"Authorization": f"Bearer {secret}"}).status_code == 200
        with pytest.raises(httpx.HTTPError), httpx.Client(timeout=5) as plain:
            plain.get(f"http://127.0.0.1:{port}/v1/ready")  # no clear-text fallback
