"""The motion monitor's recall per context: the shipped space beside one learned on another seed.

Run: ``.venv/bin/python bench/bench_monitor_sim.py [--trials N --test-trials N ...]`` (about
30 s with the defaults). Prints the table of ``slipkb prototypes learn --simulate`` (the same
defaults: training seed 1 x 6 trials, validation seed 5 x 2, test seed 3 x 4, all 7 actions x
objects x grasps; the sets are checked apart before anything is simulated) and writes
``bench/results/bench_monitor_sim.json``: per dwell (0.2 s, 0.1 s, 0) the recall of the shipped
space, the learned one and the onset limit of any causal monitor, with the seeds, trial counts,
which concepts were learned and the learned space's Turtle.

An evaluation, not a target: the issue asks for >= 90 % per context; the limit rows say how
far the joints alone allow it (docs/detectors.md, "Motion monitor features").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from slipkb.clients.cli.space_learn import SimulatedSets, compare, format_comparison
from slipkb.service.engine.snapshot import load_snapshot

RESULTS = Path(__file__).resolve().parent / "results" / "bench_monitor_sim.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--test-seed", type=int, default=3)
    parser.add_argument("--test-trials", type=int, default=4)
    parser.add_argument("--validation-seed", type=int, default=5)
    parser.add_argument("--validation-trials", type=int, default=2)
    parser.add_argument("--window", type=float, default=0.4)
    parser.add_argument("--per-concept", type=int, default=4)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    started = time.perf_counter()
    space = load_snapshot().kb.conceptual_space
    assert space is not None
    sets = SimulatedSets.make(
        seed=args.seed, trials=args.trials, test_seed=args.test_seed,
        test_trials=args.test_trials, validation_seed=args.validation_seed,
        validation_trials=args.validation_trials,
    )
    result = compare(space, sets, window=args.window, per_concept=args.per_concept)
    seconds = time.perf_counter() - started
    sys.stdout.write(format_comparison(result))
    print(f"({seconds:.1f} s)")
    out = {
        "command": " ".join(["bench/bench_monitor_sim.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d"),
        "seconds": round(seconds, 1),
        **result.to_json(),
        "learned_turtle": result.learned.turtle(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
