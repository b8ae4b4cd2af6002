"""Knowledge-base benchmark: compile time, lookup latency vs. a fresh clingo solve, scaling.

Run: ``python bench/bench_kb.py [--quick]``. Prints the figures and writes
``bench/results/bench_kb.json``. Targets (issue 2): compile of the paper's knowledge base
(load, SHACL, ASP, tables; HermiT excluded and reported separately) within 1 s; decision lookup
p99 within 20 us, reported beside the same query answered by a fresh clingo solve.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from slipkb.service.engine.asp import read_rules, solve
from slipkb.service.engine.compile import compile_table
from slipkb.service.engine.facts import Scenario, kb_facts, scenario_facts
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.service.engine.strategies import StrategySpec, packaged_strategies
from slipkb.service.engine.validate import check_kb
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.synthetic import generate

STRATEGIES = packaged_strategies().strategies

RESULTS = Path(__file__).resolve().parent / "results" / "bench_kb.json"


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q / 100 * len(ordered)))]


def bench_compile(repeats: int) -> dict[str, object]:
    runs = []
    for _ in range(repeats):
        started = time.perf_counter()
        report = check_kb(None, reasoner=False)
        total = time.perf_counter() - started
        if report.problems:
            raise SystemExit(f"shipped knowledge base has problems: {report.problems}")
        runs.append({"total": total, **report.timings})
    best = min(runs, key=lambda r: r["total"])
    return {
        "repeats": repeats,
        "total_s_median": statistics.median(r["total"] for r in runs),
        "total_s_min": best["total"],
        "stages_s_of_fastest": {k: v for k, v in best.items() if k != "total"},
    }


def bench_reasoner() -> dict[str, object]:
    try:
        from slipkb.service.kb.loader import load_graph
        from slipkb.service.kb.reasoner import classify
    except ImportError as exc:
        return {"available": False, "why": str(exc)}
    loaded = load_graph(kb_paths(None).ontology_dir)
    started = time.perf_counter()
    result = classify(loaded)
    return {
        "available": True,
        "wall_s": time.perf_counter() - started,
        "reported_s": result.seconds,
        "consistent": result.consistent,
    }


def bench_lookup(n: int, clingo_runs: int) -> dict[str, object]:
    snapshot = load_snapshot()
    motions, tasks = snapshot.motions(), snapshot.tasks()
    rng = random.Random(1)
    queries = [(rng.choice(motions), rng.choice(tasks)) for _ in range(n)]
    decide = snapshot.decide
    clock = time.perf_counter_ns
    lookup_ns = []
    for motion, task in queries:
        t0 = clock()
        decide(motion, task)
        lookup_ns.append(clock() - t0)
    # The same query answered by a fresh clingo solve: one scenario, the ranked strategy.
    rules = snapshot.rules
    base = kb_facts(snapshot.kb)
    sensors = snapshot.table().sensors
    solve_ns = []
    for motion, task in queries[:clingo_runs]:
        t0 = clock()
        facts = base + scenario_facts([Scenario(1, motion, task, sensors, True)])
        solve(rules, ["ranked.lp"], facts)
        solve_ns.append(clock() - t0)
    out = {
        "lookups": n,
        "lookup_us_p50": percentile(lookup_ns, 50) / 1000,
        "lookup_us_p99": percentile(lookup_ns, 99) / 1000,
        "clingo_solves": clingo_runs,
        "clingo_us_p50": percentile(solve_ns, 50) / 1000,
        "clingo_us_p99": percentile(solve_ns, 99) / 1000,
    }
    out["speedup_p50"] = out["clingo_us_p50"] / out["lookup_us_p50"]
    out["speedup_p99"] = out["clingo_us_p99"] / out["lookup_us_p99"]
    return out


def bench_generated(sizes: list[tuple[int, int]], detectors: int) -> dict[str, object]:
    rules = read_rules(kb_paths(None).rules_dir)
    rows = []
    for motions, tasks in sizes:
        kb = generate(detectors=detectors, motions=motions, tasks=tasks)
        row: dict[str, object] = {
            "detectors": detectors,
            "motions": motions,
            "tasks": tasks,
            "pairs": motions * tasks,
        }
        largest = (motions, tasks) == sizes[-1]
        for name in STRATEGIES if largest else ["ranked"]:
            result = compile_table(kb, rules, StrategySpec(STRATEGIES[name]), kb_hash="gen",
                                   timeout=900.0)
            row[f"{name}_s"] = result.seconds
            row[f"{name}_clingo_s"] = result.clingo_seconds
            row["scenarios"] = len(result.table)
            if result.problems:
                row[f"{name}_problems"] = len(result.problems)
        rows.append(row)
        print(
            f"  {motions:>3} motions x {tasks:>2} tasks = {motions * tasks:>4} pairs, "
            f"{row['scenarios']:>5} scenarios: ranked {row['ranked_s']:.2f} s "
            f"(clingo {row['ranked_clingo_s']:.2f} s)"
            + (
                "".join(
                    f", {n} {row[f'{n}_s']:.2f} s"
                    for n in STRATEGIES
                    if n != "ranked" and f"{n}_s" in row
                )
            )
        )
    first, last = rows[0], rows[-1]
    growth = (float(last["ranked_s"]) / float(first["ranked_s"])) / (
        float(last["pairs"]) / float(first["pairs"])
    )
    return {"rows": rows, "ranked_time_ratio_per_pair_ratio": growth}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    args = parser.parse_args()
    sizes = [(5, 4), (10, 8), (20, 10), (30, 15), (40, 20)]
    if args.quick:
        sizes = [(5, 4), (10, 8), (20, 10)]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    )
    print("paper knowledge base: compile (load, SHACL, extract, rules, 3 strategy tables)")
    comp = bench_compile(3 if args.quick else 7)
    print(
        f"  median {comp['total_s_median']:.3f} s, fastest {comp['total_s_min']:.3f} s "
        f"(target 1 s); stages of fastest: "
        + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in comp["stages_s_of_fastest"].items())
    )
    print("HermiT (separately)")
    reasoner = bench_reasoner()
    print(f"  {reasoner}")
    print("lookup vs fresh clingo solve (same queries, same run)")
    look = bench_lookup(20_000 if args.quick else 200_000, 50 if args.quick else 200)
    print(
        f"  lookup p50 {look['lookup_us_p50']:.2f} us, p99 {look['lookup_us_p99']:.2f} us "
        f"(target 20 us); clingo p50 {look['clingo_us_p50']:.0f} us, p99 "
        f"{look['clingo_us_p99']:.0f} us; clingo/lookup {look['speedup_p50']:.0f}x (p50), "
        f"{look['speedup_p99']:.0f}x (p99)"
    )
    print("generated knowledge base (KnowledgeBase values, no Turtle): compile time vs pairs")
    gen = bench_generated(sizes, 200)
    print(
        f"  growth: (time ratio) / (pairs ratio) = {gen['ranked_time_ratio_per_pair_ratio']:.2f}"
        " (1.0 = linear in the number of context pairs)"
    )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "machine": {
                    "cpu": platform.processor() or platform.machine(),
                    "cores": os.cpu_count(),
                    "python": platform.python_version(),
                },
                "command": "python bench/bench_kb.py" + (" --quick" if args.quick else ""),
                "paper_compile": comp,
                "reasoner": reasoner,
                "lookup": look,
                "generated": gen,
            },
            indent=2,
        ),
        encoding="utf-8",
    )
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
