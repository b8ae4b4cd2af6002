"""``POST /v1/decide`` throughput and latency beside a trivial FastAPI endpoint (same server).

The server is a real ``slipkb serve`` subprocess (uvicorn, one worker, httptools and uvloop
when installed) with ``SLIPKB_BENCH_ROUTES=1``, which mounts ``POST /bench/trivial`` (returns a
constant; the framework's floor on this server). The load generator is ``wrk`` (a separate
process, one thread, keep-alive) with a Lua script that POSTs JSON bodies rotating over several
contexts to both endpoints. For each concurrency the two endpoints are measured alternately
``--rounds`` times and the median is kept; the ratio is decide/trivial requests per second
(target >= 0.7).

    python bench/bench_service.py [--duration 5] [--rounds 2] [--concurrency 1 16 64] [--tokens]

``--tokens`` runs the service with a tokens file (``SLIPKB_TOKENS_FILE``) and sends a ``read``
token on every request, so decide pays the whole gate (the token's hash and constant-time
compare, its rate bucket); it writes ``bench_service_tokens.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, Server, free_port, machine

BODIES = [
    {"motion": "move_base", "task": "carry"},
    {"motion": "grasp", "task": "pick"},
    {"motion": "release", "task": "place"},
    {"motion": "hold", "task": "hand_over"},
    {"motion": "move_arm", "task": "carry", "sensors": ["tactile_sensor"]},
]

LUA = """
local bodies = {%s}
local i = 0
request = function()
  i = (i %% #bodies) + 1
  return wrk.format("POST", nil, {["Content-Type"] = "application/json"%s}, bodies[i])
end
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format(
    "JSON {\\"requests\\":%%d,\\"duration_us\\":%%d,\\"socket_errors\\":%%d,\\"non2xx\\":%%d," ..
    "\\"p50_us\\":%%d,\\"p99_us\\":%%d,\\"mean_us\\":%%f}\\n",
    summary.requests, summary.duration, e.connect + e.read + e.write + e.timeout, e.status,
    latency:percentile(50), latency:percentile(99), latency.mean))
end
"""


def lua_script(token: str | None = None) -> str:
    quoted = ", ".join(json.dumps(json.dumps(b)) for b in BODIES)
    auth = f', ["Authorization"] = "Bearer {token}"' if token else ""
    return LUA % (quoted, auth)


def run_wrk(url: str, script: Path, concurrency: int, duration: int) -> dict[str, Any]:
    cmd = [
        "wrk",
        "-t1",
        f"-c{concurrency}",
        f"-d{duration}s",
        "--latency",
        "-s",
        str(script),
        url,
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 30, check=True)
    line = next(x for x in out.stdout.splitlines() if x.startswith("JSON "))
    data = json.loads(line[5:])
    seconds = data["duration_us"] / 1e6
    return {
        "rps": data["requests"] / seconds,
        "p50_ms": data["p50_us"] / 1000,
        "p99_ms": data["p99_us"] / 1000,
        "mean_ms": data["mean_us"] / 1000,
        "requests": data["requests"],
        "socket_errors": data["socket_errors"],
        "non2xx": data["non2xx"],
    }


def median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    rps = statistics.median(r["rps"] for r in runs)
    best = min(runs, key=lambda r: abs(r["rps"] - rps))
    return {**best, "rps": rps, "rounds": [round(r["rps"], 1) for r in runs]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=int, default=5, help="seconds per wrk run")
    parser.add_argument("--rounds", type=int, default=2, help="alternating runs per endpoint")
    parser.add_argument("--concurrency", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--tokens", action="store_true",
                        help="serve with a tokens file and send a read token on every request")
    args = parser.parse_args()
    if shutil.which("wrk") is None:
        print("wrk is not installed (apt-get install -y wrk)", file=sys.stderr)
        return 2
    wrk_version = subprocess.run(["wrk", "-v"], capture_output=True, text=True).stdout.split("\n")[
        0
    ]
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "post.lua"
        env = {"SLIPKB_BENCH_ROUTES": "1"}
        token = None
        if args.tokens:
            from slipkb.service.access import new_token, write_tokens

            record, token = new_token("bench", ["read"])
            write_tokens(Path(tmp) / "tokens.json", [record])
            # The rate limit is measured as a cost here, not as a limit.
            env |= {"SLIPKB_TOKENS_FILE": str(Path(tmp) / "tokens.json"),
                    "SLIPKB_RATE_LIMIT": "1000000", "SLIPKB_RATE_BURST": "1000000"}
        script.write_text(lua_script(token))
        with Server(free_port(), env=env) as server:
            endpoints = {
                "trivial": server.url + "/bench/trivial",
                "decide": server.url + "/v1/decide",
            }
            for url in endpoints.values():  # warm up (and fill the decide cache)
                run_wrk(url, script, 4, 1)
            for conc in args.concurrency:
                runs: dict[str, list[dict[str, Any]]] = {name: [] for name in endpoints}
                for _ in range(args.rounds):
                    for name, url in endpoints.items():
                        runs[name].append(run_wrk(url, script, conc, args.duration))
                trivial, decide = median_run(runs["trivial"]), median_run(runs["decide"])
                ratio = decide["rps"] / trivial["rps"]
                results.append(
                    {"concurrency": conc, "trivial": trivial, "decide": decide, "ratio": ratio}
                )
                print(
                    f"c={conc:>3}  trivial {trivial['rps']:8.0f} req/s p50 {trivial['p50_ms']:.2f} "
                    f"p99 {trivial['p99_ms']:.2f} ms | decide {decide['rps']:8.0f} req/s "
                    f"p50 {decide['p50_ms']:.2f} p99 {decide['p99_ms']:.2f} ms | ratio {ratio:.2f}"
                    f"  (errors {decide['socket_errors'] + decide['non2xx']})",
                    flush=True,
                )
            server_command = server.command
    report = {
        "benchmark": "bench_service",
        "machine": machine(),
        "server": server_command + "  (env SLIPKB_BENCH_ROUTES=1; one uvicorn worker)",
        "tokens": args.tokens,
        "load_generator": f"{wrk_version}; wrk -t1 -cC -d{args.duration}s --latency -s post.lua",
        "command": "python bench/bench_service.py " + " ".join(sys.argv[1:]),
        "target_ratio": 0.7,
        "results": results,
        "min_ratio": min(r["ratio"] for r in results),
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("bench_service_tokens.json" if args.tokens else "bench_service.json")
    path.write_text(json.dumps(report, indent=2) + "\n")
    m = report["machine"]
    print(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}")
    print(f"server: {report['server']}")
    print(f"load generator: {report['load_generator']}")
    print(f"min ratio decide/trivial: {report['min_ratio']:.2f} (target >= 0.7); wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
