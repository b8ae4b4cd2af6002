"""The load balancer configurations of the README ("Several replicas behind a load
balancer") are checked by the tools that will read them: ``nginx -t`` and ``haproxy -c``."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from interop import missing

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _tool(name: str) -> str:
    found = shutil.which(name) or shutil.which(name, path="/usr/sbin:/usr/local/sbin")
    if found is None:
        missing(name, f"apt-get install -y {'nginx-light' if name == 'nginx' else name}")
    assert found is not None
    return found


def _check(command: list[str]) -> str:
    done = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    return output


def test_the_nginx_configuration_is_valid(tmp_path: Path) -> None:
    nginx = _tool("nginx")
    (tmp_path / "logs").mkdir()
    # A prefix of our own, so nothing of the machine's nginx (pid, logs) is touched.
    output = _check([nginx, "-t", "-c", str(DOCS / "nginx-replicas.conf"), "-p", str(tmp_path),
                     "-g", f"pid {tmp_path}/nginx.pid; error_log stderr;"])
    assert "test is successful" in output


def test_the_haproxy_configuration_is_valid() -> None:
    haproxy = _tool("haproxy")
    output = _check([haproxy, "-c", "-f", str(DOCS / "haproxy-replicas.cfg")])
    assert "Configuration file is valid" in output
    assert "[WARNING]" not in output, output


@pytest.mark.parametrize("name", ["nginx-replicas.conf", "haproxy-replicas.cfg"])
def test_the_readme_points_at_the_configuration(name: str) -> None:
    readme = (DOCS.parent / "README.md").read_text(encoding="utf-8")
    assert f"docs/{name}" in readme
