"""Speed of ``slipkb evaluate`` on the default simulated set (7 actions x 3 objects x 2 grasps).

Run: ``/work/venv/bin/python bench/bench_evaluate.py [--trials N]``. Prints the figures and
writes ``bench/results/bench_evaluate.json``.

Target (issue 3): the default set (10 trials per cell: 420) within 60 s on this 2-core machine.

* ``cli_seconds`` - wall time of the real command ``python -m slipkb.clients evaluate`` as a
  user runs it (start-up, knowledge base, simulation, detectors, files and figures);
* the same work in-process, by phase: loading the knowledge base, simulating the trials alone
  (the baseline: the evaluation cannot be faster than making its data), and evaluating them
  (three detectors, the motion monitor and the adaptive selection per trial);
* ``ratio_to_target`` = cli_seconds / 60 and ``evaluate_over_simulate`` = the harness's time
  per trial over the simulator's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS, machine

TARGET_SECONDS = 60.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10, help="trials per cell (default 10)")
    args = parser.parse_args()

    from slipkb.detectors.evaluation.evaluate import Harness, TrialInfo
    from slipkb.detectors.sim.simulator import simulate_trial, trial_specs
    from slipkb.service.engine.snapshot import load_snapshot

    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "slipkb.clients",
                "evaluate",
                "--trials",
                str(args.trials),
                "--out",
                out,
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        cli_seconds = time.perf_counter() - started
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
        return 1

    t0 = time.perf_counter()
    snapshot = load_snapshot(None)
    t1 = time.perf_counter()
    specs = trial_specs(args.trials, 0)
    recordings = [simulate_trial(s) for s in specs]
    t2 = time.perf_counter()
    harness = Harness(snapshot)
    result = harness.evaluate(
        (TrialInfo(s.action, s.object, s.grasp, s.trial, s.name), r)
        for s, r in zip(specs, recordings, strict=True)
    )
    t3 = time.perf_counter()
    frames = sum(len(r.tactile) for r in recordings if r.tactile is not None)
    samples = sum(len(r.wrench) for r in recordings if r.wrench is not None)

    figures = {
        "trials": len(result.trials),
        "tactile_frames": frames,
        "wrench_samples": samples,
        "cli_seconds": round(cli_seconds, 3),
        "target_seconds": TARGET_SECONDS,
        "ratio_to_target": round(cli_seconds / TARGET_SECONDS, 4),
        "load_kb_seconds": round(t1 - t0, 3),
        "simulate_seconds": round(t2 - t1, 3),
        "evaluate_seconds": round(t3 - t2, 3),
        "evaluate_over_simulate": round((t3 - t2) / (t2 - t1), 3),
        "ms_per_trial_simulate": round(1000 * (t2 - t1) / len(specs), 3),
        "ms_per_trial_evaluate": round(1000 * (t3 - t2) / len(specs), 3),
        "machine": machine(),
        "command": f"python -m slipkb.clients evaluate --trials {args.trials} --no-progress",
    }
    for key, value in figures.items():
        if key != "machine":
            print(f"{key:>24}: {value}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "bench_evaluate.json"
    path.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
