"""Shared by the benchmarks: the machine, a free port, and a ``slipkb serve`` subprocess."""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

from slipkb.service.kb.paths import kb_paths

RESULTS = Path(__file__).resolve().parent / "results"


def write_results(name: str, figures: dict[str, Any]) -> Path:
    """Write a benchmark's figures to ``bench/results/NAME.json`` and say where."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {path}")
    return path


def machine() -> dict[str, Any]:
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "platform": platform.platform(),
        # The machine is shared; the load says how much else ran during the measurement.
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def fit_exponent(sizes: list[int], costs: list[float]) -> float:
    """k of cost ~ size^k, least squares on the logarithms (0: the same at every size, 1:
    proportional to it)."""
    xs = [math.log(n) for n in sizes]
    ys = [math.log(c) for c in costs]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum(
        (x - mx) ** 2 for x in xs
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


class NotReady(RuntimeError):
    """A ``slipkb serve`` that exited or did not answer ``/v1/ready`` in time."""


class Server:
    """``python -m slipkb.clients serve`` on 127.0.0.1 (one uvicorn worker)."""

    def __init__(
        self, port: int, *, env: dict[str, str] | None = None, extra: list[str] | None = None
    ) -> None:
        self.port = port
        self.url = f"http://127.0.0.1:{port}"
        self.args = [sys.executable, "-m", "slipkb.clients", "serve", "--port", str(port)]
        if has_module("httptools"):
            self.args += ["--http", "httptools"]
        if has_module("uvloop"):
            self.args += ["--loop", "uvloop"]
        self.args += extra or []
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def command(self) -> str:
        return " ".join(["slipkb", *self.args[3:]])

    def __enter__(self) -> Server:
        try:
            self.start()
        except NotReady as exc:
            raise SystemExit(str(exc)) from None
        return self

    def start(self, timeout: float = 60.0) -> float:
        """Start the server; the seconds until ``/v1/ready`` answered 200.

        Raises:
            NotReady: it exited, or was not ready within ``timeout`` (then it is killed).
        """
        began = time.perf_counter()
        self.proc = subprocess.Popen(
            self.args, env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:  # bounded wait for readiness
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                self._close_pipe()
                raise NotReady(f"slipkb serve exited: {err}")
            try:
                with urllib.request.urlopen(self.url + "/v1/ready", timeout=1) as r:
                    if r.status == 200:
                        return time.perf_counter() - began
            except OSError:
                time.sleep(0.02)
        self.kill()
        raise NotReady(f"slipkb serve did not become ready in {timeout:g} s")

    def kill(self) -> None:
        """SIGKILL at once (no shutdown of any kind), and reap it: a crash."""
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait()
        self._close_pipe()

    def _close_pipe(self) -> None:
        if self.proc is not None and self.proc.stderr is not None:
            self.proc.stderr.close()

    def cpu_seconds(self) -> float:
        """User + system CPU the server process used so far (Linux ``/proc``)."""
        assert self.proc is not None
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def __exit__(self, *exc: object) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._close_pipe()


def copy_kb(root: Path) -> Path:
    """The packaged knowledge base (``ontology/`` and ``rules/``) copied to ``root/kb``."""
    shipped = kb_paths(None)
    kb = root / "kb"
    for source, name in ((shipped.ontology_dir, "ontology"), (shipped.rules_dir, "rules")):
        shutil.copytree(source, kb / name, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    return kb
