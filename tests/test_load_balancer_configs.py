"""The load balancer configurations of the README ("Several replicas behind a load
balancer") are checked by the tools that will read them: ``nginx -t`` and ``haproxy -c``;
the nginx one also in front of two real replicas, with a worker through it and ``kill -9``."""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from interop import missing
from processes import free_port, served_by, serving_replicas, wait_for, worker_process
from slipkb.clients.planner import PlannerClient

DOCS = Path(__file__).resolve().parent.parent / "docs"
ROBOT = "balanced_robot"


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


def _nginx(tmp_path: Path, port: int, backends: list[int]) -> list[str]:
    text = (DOCS / "nginx-replicas.conf").read_text(encoding="utf-8")
    text = text.replace("worker_processes auto;", "worker_processes 1;")
    text = text.replace("listen 8080;", f"listen 127.0.0.1:{port};")
    conf = _on_ports(tmp_path / "nginx.conf", text, backends)
    (tmp_path / "logs").mkdir()
    return [_tool("nginx"), "-c", str(conf), "-p", str(tmp_path),
            "-g", f"daemon off; pid {tmp_path}/nginx.pid; error_log stderr;"]


def _haproxy(tmp_path: Path, port: int, backends: list[int]) -> list[str]:
    text = (DOCS / "haproxy-replicas.cfg").read_text(encoding="utf-8")
    text = text.replace("bind :8080", f"bind 127.0.0.1:{port}")
    conf = _on_ports(tmp_path / "haproxy.cfg", text, backends)
    return [_tool("haproxy"), "-db", "-f", str(conf)]  # -db: in the foreground


def _on_ports(path: Path, text: str, backends: list[int]) -> Path:
    """The shipped configuration with its replicas on ``backends`` (the rest left out)."""
    for i, backend in enumerate(backends):
        text = text.replace(f"127.0.0.1:{8001 + i}", f"127.0.0.1:{backend}")
    text = re.sub(r"\n\s*server (?:\S+ )?127\.0\.0\.1:800[0-9][^\n]*", "", text)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.e2e
@pytest.mark.parametrize("balancer", [_nginx, _haproxy], ids=["nginx", "haproxy"])
def test_a_worker_through_the_balancer_is_served_by_the_other_replica_after_a_kill_9(
    tmp_path: Path, snapshot: Any, balancer: Callable[[Path, int, list[int]], list[str]]
) -> None:
    # The configuration as shipped, on free ports: the WebSocket really passes through, and a
    # killed replica's worker, reconnecting to the same URL, lands on the other one.
    decided = {"carry": snapshot.decide("hold", "carry").detector,
               "hand_over": snapshot.decide("hold", "hand_over").detector}
    with serving_replicas(tmp_path, 2) as replicas:
        port = free_port()
        command = balancer(tmp_path, port, [r.port for r in replicas])
        with (tmp_path / "balancer.log").open("ab") as out:
            proxy = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=out,
                                     stderr=subprocess.STDOUT)
        clients = [PlannerClient(r.url, timeout=5.0) for r in replicas]
        try:
            for client, task in zip(clients, decided, strict=True):
                client.set_task(ROBOT, task)
            through = f"http://127.0.0.1:{port}"
            with worker_process(tmp_path / "worker.log", ROBOT, [through]) as worker:
                worker.start()
                wait_for("the worker to land on a replica",
                         lambda: any(c.robot(ROBOT).worker_connected for c in clients))
                landed = next(i for i, c in enumerate(clients)
                              if c.robot(ROBOT).worker_connected)
                other = 1 - landed
                replicas[landed].stop(signal.SIGKILL)
                wait_for("the worker to run the other replica's decision",
                         served_by(clients[other], ROBOT, list(decided.values())[other]),
                         timeout=30.0)
                assert worker.alive(), worker.output()
        finally:
            for client in clients:
                client.close()
            proxy.terminate()
            proxy.wait(timeout=10)
