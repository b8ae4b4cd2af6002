"""Knowledge bases the size of a fleet: start-up, decisions on demand, lookups, memory, validate.

Every knowledge base is a directory of Turtle and rules files written by ``bench/genkb.py``'s
generator and read as a user's would (parsing, SHACL, extraction, the checks). For each size:

* ``slipkb validate --kb DIR --no-reasoner`` as a process (its wall time);
* ``slipkb serve --kb DIR``: seconds from the process start to HTTP 200 on ``/v1/ready`` and its
  resident memory then, with an empty disk cache (cold: the whole gate runs) and again with the
  cache that first start left (warm: an unchanged knowledge base restarting);
* in this process, on the loaded snapshot: a decide for a scenario not asked before (p50/p99
  over distinct scenarios), and for one asked before (the lookup);

and at the fleet size (50 motions x 30 tasks x 4 optional sensors x 100 detectors, 24,000
scenarios per strategy) also: every strategy on demand, ``POST /v1/decide`` throughput against a
trivial endpoint of the same server (wrk), and the server's resident memory after 10,000
distinct decide queries. On the paper's knowledge base: the lookup, ``slipkb decide`` as a whole
process with a warm cache against ``python -c "import clingo"`` in the same run, and
``slipkb --help``. Growth with scenarios and with detectors is an exponent fitted (least squares
on log-log) over the sizes of each sweep. Prints the figures, writes
``bench/results/bench_scale.json``.

    python bench/bench_scale.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from itertools import combinations
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, Server, free_port, machine

FLEET = (50, 30, 4, 100)  # motions, tasks, optional sensors, detectors
BY_SCENARIOS = [(10, 6, 4, 100), (20, 12, 4, 100), (35, 20, 4, 100), FLEET]
BY_DETECTORS = [(50, 30, 4, 25), (50, 30, 4, 50), FLEET, (50, 30, 4, 200)]
QUICK_SCENARIOS = [(5, 4, 3, 30), (10, 6, 3, 30), (15, 10, 3, 30), (20, 12, 3, 30)]
QUICK_DETECTORS = [(10, 6, 3, 10), (10, 6, 3, 20), (10, 6, 3, 30), (10, 6, 3, 60)]
SLIPKB = [sys.executable, "-m", "slipkb.clients"]


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def exponent(xs: list[float], ys: list[float]) -> float:
    """Slope of log(y) over log(x): 1.0 is linear growth."""
    lx, ly = [math.log(x) for x in xs], [math.log(max(y, 1e-12)) for y in ys]
    mx, my = statistics.fmean(lx), statistics.fmean(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly, strict=True)) / sum(
        (a - mx) ** 2 for a in lx
    )


def write_kb(size: tuple[int, int, int, int], out: Path) -> dict[str, Any]:
    from slipkb.service.kb.synthetic import generate
    from slipkb.service.kb.writer import write_kb as write

    motions, tasks, sensors, detectors = size
    kb = generate(detectors=detectors, motions=motions, tasks=tasks, optional_sensors=sensors)
    write(kb, out)
    return {
        "motions": motions,
        "tasks": tasks,
        "optional_sensors": sensors,
        "detectors": detectors,
        "scenarios": motions * tasks * 2**sensors,
    }


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, int, str]:
    start = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    return time.perf_counter() - start, run.returncode, (run.stdout + run.stderr)[-400:]


def serve_ready(kb: Path, cache: Path) -> tuple[float, float]:
    """Seconds to ready and resident MB then, for ``slipkb serve --kb kb`` with ``cache``."""
    start = time.perf_counter()
    with Server(
        free_port(), env={"SLIPKB_CACHE_DIR": str(cache)}, extra=["--kb", str(kb)]
    ) as server:
        ready = time.perf_counter() - start
        assert server.proc is not None
        return ready, rss_mb(server.proc.pid)


def keys_of(kb: Any) -> list[tuple[str, str, tuple[str, ...]]]:
    from slipkb.service.engine.facts import detector_sensors

    sensors = detector_sensors(kb)
    subsets = [c for n in range(len(sensors) + 1) for c in combinations(sensors, n)]
    return [
        (m.name, t.name, s) for m in kb.motion_contexts for t in kb.task_contexts for s in subsets
    ]


def in_process(kb_dir: Path, strategies: list[str], samples: int) -> dict[str, Any]:
    from slipkb.service.engine.snapshot import load_snapshot

    snapshot = load_snapshot(kb_dir)  # warm: the cache the servers left
    keys = keys_of(snapshot.kb)
    rng = random.Random(0)
    out: dict[str, Any] = {}
    for strategy in strategies:
        # Its checks and its solver, once (first use): not a cost of any one question.
        t = time.perf_counter()
        snapshot.prepare([], strategy)
        prepared_s = time.perf_counter() - t
        chosen = rng.sample(keys, min(samples, len(keys)))
        fresh = []
        for motion, task, sensors in chosen:
            t = time.perf_counter()
            snapshot.decide(motion, task, sensors, strategy)
            fresh.append((time.perf_counter() - t) * 1e3)
        lookups = []
        for _ in range(5):
            for motion, task, sensors in chosen:
                t = time.perf_counter_ns()
                snapshot.decide(motion, task, sensors, strategy)
                lookups.append((time.perf_counter_ns() - t) / 1e3)
        out[strategy] = {
            "new_p50_ms": percentile(fresh, 0.5),
            "new_p99_ms": percentile(fresh, 0.99),
            "new_max_ms": max(fresh),
            "lookup_p50_us": percentile(lookups, 0.5),
            "lookup_p99_us": percentile(lookups, 0.99),
            "samples": len(fresh),
            "prepared_s": prepared_s,
            "small_table": bool(snapshot.tables),
        }
    return out


def measure(size: tuple[int, int, int, int], work: Path, strategies: list[str],
            samples: int) -> dict[str, Any]:
    name = "x".join(map(str, size))
    kb_dir = work / f"kb-{name}"
    row = write_kb(size, kb_dir)
    seconds, rc, tail = timed([*SLIPKB, "validate", "--kb", str(kb_dir), "--no-reasoner"])
    row["validate_s"] = seconds
    if rc != 0:
        raise SystemExit(f"validate failed on {name}: {tail}")
    cache = work / f"cache-{name}"
    row["serve_cold_ready_s"], row["serve_cold_rss_mb"] = serve_ready(kb_dir, cache)
    row["serve_warm_ready_s"], row["serve_warm_rss_mb"] = serve_ready(kb_dir, cache)
    os.environ["SLIPKB_CACHE_DIR"] = str(cache)
    row["decide"] = in_process(kb_dir, strategies, samples)
    ranked = row["decide"]["ranked"]
    print(
        f"  {name:>14} ({row['scenarios']:>6} scenarios): validate {seconds:5.1f} s; serve ready "
        f"cold {row['serve_cold_ready_s']:5.2f} s ({row['serve_cold_rss_mb']:.0f} MB), warm "
        f"{row['serve_warm_ready_s']:4.2f} s ({row['serve_warm_rss_mb']:.0f} MB); ranked new "
        f"p50 {ranked['new_p50_ms']:.2f} p99 {ranked['new_p99_ms']:.2f} ms, lookup p99 "
        f"{ranked['lookup_p99_us']:.2f} us",
        flush=True,
    )
    return row


def http_figures(kb_dir: Path, cache: Path, queries: int, duration: int) -> dict[str, Any]:
    """wrk on decide vs trivial, then resident memory across ``queries`` distinct decides."""
    import httpx
    from bench_service import LUA, median_run, run_wrk
    from slipkb.service.engine.snapshot import load_snapshot

    keys = keys_of(load_snapshot(kb_dir).kb)
    rng = random.Random(1)
    rng.shuffle(keys)
    bodies = [{"motion": m, "task": t, "sensors": list(s)} for m, t, s in keys[:5]]
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, Server(
        free_port(),
        env={"SLIPKB_BENCH_ROUTES": "1", "SLIPKB_CACHE_DIR": str(cache)},
        extra=["--kb", str(kb_dir)],
    ) as server:
        assert server.proc is not None
        script = Path(tmp) / "post.lua"
        script.write_text(LUA % ", ".join(json.dumps(json.dumps(b)) for b in bodies))
        if shutil.which("wrk") is not None:
            endpoints = {
                "trivial": server.url + "/bench/trivial",
                "decide": server.url + "/v1/decide",
            }
            for url in endpoints.values():
                run_wrk(url, script, 4, 1)  # warm up, and ask the five contexts once
            runs: dict[str, list[dict[str, Any]]] = {name: [] for name in endpoints}
            for _ in range(2):
                for name, url in endpoints.items():
                    runs[name].append(run_wrk(url, script, 16, duration))
            trivial, decide = median_run(runs["trivial"]), median_run(runs["decide"])
            out["wrk_c16"] = {"trivial": trivial, "decide": decide,
                              "ratio": decide["rps"] / trivial["rps"]}
        out["rss_ready_mb"] = rss_mb(server.proc.pid)
        start = time.perf_counter()
        with httpx.Client(base_url=server.url, timeout=30) as client:
            for motion, task, sensors in keys[5 : 5 + queries]:
                r = client.post("/v1/decide", json={"motion": motion, "task": task,
                                                    "sensors": list(sensors)})
                r.raise_for_status()
        out["distinct_queries"] = min(queries, len(keys) - 5)
        out["distinct_queries_s"] = time.perf_counter() - start
        out["rss_after_queries_mb"] = rss_mb(server.proc.pid)
    return out


def paper_figures(rounds: int) -> dict[str, Any]:
    from slipkb.service.engine.snapshot import load_snapshot

    snapshot = load_snapshot()
    lookups = []
    for _ in range(200):
        for m in snapshot.motions():
            for t in snapshot.tasks():
                s = time.perf_counter_ns()
                snapshot.decide(m, t)
                lookups.append((time.perf_counter_ns() - s) / 1e3)
    decide = [*SLIPKB[:1], "-m", "slipkb.clients", "decide", "--motion", "move_base", "--task",
              "hand_over"]
    subprocess.run(decide, capture_output=True, check=True)  # fill the disk cache
    times: dict[str, list[float]] = {"decide": [], "clingo": [], "help": [], "pass": []}
    for _ in range(rounds):  # interleaved, so each sees the same machine
        for name, cmd in (
            ("decide", decide),
            ("clingo", [sys.executable, "-c", "import clingo"]),
            ("help", [*SLIPKB, "--help"]),
            ("pass", [sys.executable, "-c", "pass"]),
        ):
            times[name].append(timed(cmd)[0])
    return {
        "lookup_p50_us": percentile(lookups, 0.5),
        "lookup_p99_us": percentile(lookups, 0.99),
        **{f"{name}_median_s": statistics.median(v) for name, v in times.items()},
        "decide_over_import_clingo": statistics.median(times["decide"])
        / statistics.median(times["clingo"]),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds each")
    args = parser.parse_args()
    by_scenarios = QUICK_SCENARIOS if args.quick else BY_SCENARIOS
    by_detectors = QUICK_DETECTORS if args.quick else BY_DETECTORS
    fleet = by_scenarios[-1]
    samples = 100 if args.quick else 300
    report: dict[str, Any] = {"benchmark": "bench_scale", "machine": machine(),
                              "command": "python bench/bench_scale.py " + " ".join(sys.argv[1:])}
    with tempfile.TemporaryDirectory(prefix="slipkb-scale-") as tmp:
        work = Path(tmp)
        rows: dict[tuple[int, int, int, int], dict[str, Any]] = {}
        print("sizes (motions x tasks x optional sensors x detectors):", flush=True)
        for size in dict.fromkeys([*by_scenarios, *by_detectors]):
            strategies = ["ranked", "expected_cost", "fixed"] if size == fleet else ["ranked"]
            rows[size] = measure(size, work, strategies, samples)
        report["sizes"] = [rows[s] for s in rows]
        figures = {
            "validate_s": lambda r: r["validate_s"],
            "serve_cold_ready_s": lambda r: r["serve_cold_ready_s"],
            "serve_warm_ready_s": lambda r: r["serve_warm_ready_s"],
            "serve_cold_rss_mb": lambda r: r["serve_cold_rss_mb"],
            "new_p99_ms": lambda r: r["decide"]["ranked"]["new_p99_ms"],
            "lookup_p99_us": lambda r: r["decide"]["ranked"]["lookup_p99_us"],
        }
        growth: dict[str, dict[str, float]] = {}
        for sweep, sizes, axis in (
            ("scenarios", by_scenarios, "scenarios"),
            ("detectors", by_detectors, "detectors"),
        ):
            xs = [float(rows[s][axis]) for s in sizes]
            growth[sweep] = {name: exponent(xs, [f(rows[s]) for s in sizes])
                             for name, f in figures.items()}
            print(f"growth with {sweep} (exponent; 1.0 = linear): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in growth[sweep].items()), flush=True)
        report["growth_exponents"] = growth
        fleet_dir = work / f"kb-{'x'.join(map(str, fleet))}"
        fleet_cache = work / f"cache-{'x'.join(map(str, fleet))}"
        http = http_figures(fleet_dir, fleet_cache, 2_000 if args.quick else 10_000,
                            2 if args.quick else 3)
        report["fleet"] = {"size": rows[fleet], "http": http}
        if "wrk_c16" in http:
            w = http["wrk_c16"]
            print(f"fleet HTTP (c=16): decide {w['decide']['rps']:.0f} req/s, trivial "
                  f"{w['trivial']['rps']:.0f} req/s, ratio {w['ratio']:.2f} (target >= 0.7)")
        print(f"fleet server memory: {http['rss_ready_mb']:.0f} MB at ready, "
              f"{http['rss_after_queries_mb']:.0f} MB after {http['distinct_queries']} distinct "
              f"decide queries ({http['distinct_queries_s']:.1f} s)", flush=True)
        for strategy, d in rows[fleet]["decide"].items():
            print(f"fleet {strategy}: new p50 {d['new_p50_ms']:.2f} p99 {d['new_p99_ms']:.2f} ms "
                  f"(target 5), lookup p99 {d['lookup_p99_us']:.2f} us (target 20); prepared "
                  f"on first use in {d['prepared_s']:.2f} s")
    paper = paper_figures(3 if args.quick else 7)
    report["paper"] = paper
    print(f"paper KB: lookup p99 {paper['lookup_p99_us']:.2f} us; slipkb decide (warm cache) "
          f"{paper['decide_median_s']:.3f} s (target 0.4) vs python -c 'import clingo' "
          f"{paper['clingo_median_s']:.3f} s; slipkb --help {paper['help_median_s']:.3f} s "
          f"(target 0.3); python -c pass {paper['pass_median_s']:.3f} s")
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("bench_scale_quick.json" if args.quick else "bench_scale.json")
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
