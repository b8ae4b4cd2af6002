"""Bombs against a real ``slipkb serve``: time to refusal vs budget, decide p99 meanwhile vs
quiet, and the service's resident memory before, at peak and after.

The server is a real ``slipkb serve --kb DIR`` subprocess (a copy of the packaged knowledge
base in a temporary folder, kept as a git history) with the sandbox's budgets given on the
command line (``--wall``, ``--cpu``, ``--memory-gib``) and the OWL check off. Each bomb is
sent as an edit (``PUT /v1/kb/files/...``), or for what HTTP cannot upload (a named pipe, a
symbolic link out of the knowledge base) put into the working tree and picked up by
``POST /v1/kb/reload``:

* ``grounding_bomb``: ``rules/bomb.lp`` holding ``bomb(1..30000000).``;
* ``memory_bomb``: ``rules/wide.lp``, 60-argument atoms over ``1..100000000`` (memory grows
  faster than time);
* ``cross_product``: ``rules/ranked.lp`` with a rule joining six rankings and two intervals
  (harmless to the syntax check, which grounds a file without facts; the strategy's check
  grounds it with them);
* ``turtle_50mb``: ``ontology/big.ttl`` of 50 MB (refused by its size, 413);
* ``fifo``: a named pipe at ``rules/fifo.lp``; ``symlink_out``: ``rules/out.lp`` linking to a
  file outside the knowledge base.

Meanwhile a thread of this process sends ``POST /v1/decide`` back to back on one keep-alive
connection (``http.client``); its latencies during the bombs are compared with a quiet run of
``--quiet`` seconds just before, in the same run (p99 ratio). The service's resident memory
(``VmRSS`` of its process, not of the sandbox's child) is sampled every 20 ms: before the
first bomb, its peak during them, and after the last (target: within 10 % of before); the
child's peak is reported beside it. Target: each refusal within its budget plus a second.

The machine is shared (2 cores; other work runs beside it): the figures are noisy.

    python bench/bench_sandbox.py [--wall 10] [--cpu 60] [--memory-gib 1.5] [--quiet 5]
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, Server, copy_kb, free_port, machine

DECIDE = json.dumps({"motion": "move_base", "task": "carry"}).encode()
HEADERS = {"content-type": "application/json"}

WIDE = "wide(" + ",".join(f"X+{i}" for i in range(60)) + ") :- X = 1..100000000.\n"
CROSS = ("\ncross(A,B,C,D,E,F,X,Y) :- detector_rank(A,_,_), detector_rank(B,_,_), "
         "detector_rank(C,_,_), detector_rank(D,_,_), detector_rank(E,_,_), "
         "detector_rank(F,_,_), X = 1..1000, Y = 1..1000.\n")



def rss_bytes(pid: int) -> int:
    """Resident memory of a process (``VmRSS``), 0 when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def children(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


class Memory:
    """The service's and its children's resident memory, sampled in a thread."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.service: list[int] = []
        self.child_peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.service.append(rss_bytes(self.pid))
            self.child_peak = max([self.child_peak, *(rss_bytes(c) for c in children(self.pid))])
            time.sleep(0.02)

    def __enter__(self) -> Memory:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


class Decisions:
    """``POST /v1/decide`` back to back in a thread; latency (s) and status of each."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.latencies: list[float] = []
        self.statuses: dict[int, int] = {}
        self.hashes: set[str] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)
        while not self._stop.is_set():
            began = time.perf_counter()
            conn.request("POST", "/v1/decide", body=DECIDE, headers=HEADERS)
            response = conn.getresponse()
            data = response.read()
            self.latencies.append(time.perf_counter() - began)
            self.statuses[response.status] = self.statuses.get(response.status, 0) + 1
            if response.status == 200:
                self.hashes.add(json.loads(data)["kb_hash"])
        conn.close()

    def __enter__(self) -> Decisions:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] if ordered else float("nan")


def request(port: int, method: str, path: str, body: bytes | None = None,
            headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        response = conn.getresponse()
        return (response.status, {k.lower(): v for k, v in response.getheaders()},
                response.read())
    finally:
        conn.close()


def put(port: int, path: str, content: bytes) -> tuple[int, bytes]:
    _, head, _ = request(port, "GET", "/v1/kb")
    status, _, body = request(port, "PUT", f"/v1/kb/files/{path}", content,
                              {"If-Match": head["etag"]})
    return status, body


def bombs(kb: Path, outside: Path) -> list[tuple[str, Any]]:
    """(name, action): an action returns (status, body) of the request that is refused."""
    ranked = (kb / "rules" / "ranked.lp").read_bytes()

    def in_tree(make: Any, path: Path) -> Any:
        def run(port: int) -> tuple[int, bytes]:
            make(path)
            try:
                status, _, body = request(port, "POST", "/v1/kb/reload")
                return status, body
            finally:
                path.unlink()
        return run

    outside.write_text("secret.\n")
    return [
        ("grounding_bomb", lambda port: put(port, "rules/bomb.lp", b"bomb(1..30000000).\n")),
        ("memory_bomb", lambda port: put(port, "rules/wide.lp", WIDE.encode())),
        ("cross_product", lambda port: put(port, "rules/ranked.lp", ranked + CROSS.encode())),
        ("turtle_50mb", lambda port: put(port, "ontology/big.ttl", b"# padding\n" * 5_000_000)),
        ("fifo", in_tree(os.mkfifo, kb / "rules" / "fifo.lp")),
        ("symlink_out", in_tree(lambda p: p.symlink_to(outside), kb / "rules" / "out.lp")),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wall", type=float, default=10.0, help="sandbox wall-clock seconds")
    parser.add_argument("--cpu", type=float, default=60.0, help="sandbox CPU seconds")
    parser.add_argument("--memory-gib", type=float, default=1.5, help="sandbox address space")
    parser.add_argument("--quiet", type=float, default=5.0, help="seconds of quiet decides")
    args = parser.parse_args()
    memory = int(args.memory_gib * 1024**3)
    report: dict[str, Any] = {
        "benchmark": "bench_sandbox",
        "machine": machine(),
        "command": "python bench/bench_sandbox.py " + " ".join(sys.argv[1:]),
        "budget": {"wall_s": args.wall, "cpu_s": args.cpu, "memory_bytes": memory},
        "targets": {"refusal_s_over_budget": 1.0, "rss_after_over_before": 1.10},
    }
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench-sandbox-") as folder:
        tmp = Path(folder)
        kb = copy_kb(tmp)
        server = Server(free_port(), env={"SLIPKB_OWL_CHECK": "false",
                                          "SLIPKB_CACHE_DIR": str(tmp / "cache")},
                        extra=["--kb", str(kb), "--sandbox-wall-seconds", str(args.wall),
                               "--sandbox-cpu-seconds", str(args.cpu),
                               "--sandbox-memory-bytes", str(memory),
                               "--rules-timeout", str(args.wall * 10)])
        with server:
            assert server.proc is not None
            report["server"] = server.command
            pid = server.proc.pid
            time.sleep(2.0)  # the sandbox's child warms up (imports) after start-up
            with Decisions(server.port) as quiet:
                time.sleep(args.quiet)
            rss_before = rss_bytes(pid)
            runs = []
            during: list[float] = []
            with Memory(pid) as sampled:
                for name, action in bombs(kb, tmp / "secret.lp"):
                    with Decisions(server.port) as decisions:
                        time.sleep(0.2)
                        began = time.perf_counter()
                        status, body = action(server.port)
                        seconds = time.perf_counter() - began
                        time.sleep(0.2)
                    during += decisions.latencies
                    problem = json.loads(body) if body else {}
                    reason = ([e.get("message", "") for e in problem.get("errors", [])]
                              or [problem.get("detail", "")])[0]
                    refused = status in (413, 422)
                    run = {"bomb": name, "status": status, "refused": refused,
                           "seconds": round(seconds, 3),
                           "within_budget_plus_1s": seconds <= args.wall + 1.0,
                           "reason": reason[:300],
                           "decides": len(decisions.latencies),
                           "decide_statuses": decisions.statuses,
                           "decide_p99_ms": round(p99(decisions.latencies) * 1000, 3),
                           "kb_hashes_served": sorted(decisions.hashes)}
                    runs.append(run)
                    ok &= refused and run["within_budget_plus_1s"] and set(
                        decisions.statuses) == {200} and len(decisions.hashes) == 1
                    print(f"{name:15s} {status} in {seconds:6.2f} s (budget {args.wall:g} s); "
                          f"decide p99 {run['decide_p99_ms']:.2f} ms over "
                          f"{run['decides']} queries; {reason[:110]}", flush=True)
                time.sleep(3.0)  # let the service settle (its gc, freed buffers)
            rss_after = rss_bytes(pid)
            rss_peak = max(sampled.service or [0])
            report["bombs"] = runs
            report["decide"] = {
                "quiet_n": len(quiet.latencies),
                "quiet_p99_ms": round(p99(quiet.latencies) * 1000, 3),
                "quiet_median_ms": round(statistics.median(quiet.latencies) * 1000, 3),
                "during_n": len(during),
                "during_p99_ms": round(p99(during) * 1000, 3),
                "during_median_ms": round(statistics.median(during) * 1000, 3),
                "p99_ratio": round(p99(during) / p99(quiet.latencies), 2),
            }
            report["rss"] = {"before_bytes": rss_before, "peak_bytes": rss_peak,
                             "after_bytes": rss_after,
                             "after_over_before": round(rss_after / rss_before, 3),
                             "sandbox_child_peak_bytes": sampled.child_peak}
            ok &= rss_after <= 1.10 * rss_before
    d, r = report["decide"], report["rss"]
    mib = 1024**2
    print(f"POST /v1/decide p99: quiet {d['quiet_p99_ms']:.2f} ms, during the bombs "
          f"{d['during_p99_ms']:.2f} ms (x{d['p99_ratio']:.2f}); medians "
          f"{d['quiet_median_ms']:.2f} / {d['during_median_ms']:.2f} ms")
    print(f"service RSS: before {r['before_bytes'] / mib:.0f} MiB, peak "
          f"{r['peak_bytes'] / mib:.0f} MiB, after {r['after_bytes'] / mib:.0f} MiB "
          f"(x{r['after_over_before']:.3f}; target <= 1.10); sandbox child peak "
          f"{r['sandbox_child_peak_bytes'] / mib:.0f} MiB")
    report["ok"] = ok
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "bench_sandbox.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
