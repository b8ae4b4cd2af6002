"""Write a generated knowledge base of fleet size as a folder that ``slipkb --kb DIR`` takes.

Run: ``python bench/genkb.py --motions 50 --tasks 30 --optional-sensors 4 --detectors 100
--out DIR``, then e.g. ``slipkb validate --kb DIR --no-reasoner`` or ``slipkb serve --kb DIR``:
the benchmarks measure the real path (Turtle, SHACL, extraction, rules) on it, where
``bench_kb.py`` compiles the generated values directly. The knowledge base is
:func:`slipkb.service.kb.synthetic.generate`'s (seeded: the same arguments write the same
files), written by :func:`slipkb.service.kb.writer.write_kb`.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from slipkb.service.kb.synthetic import generate
from slipkb.service.kb.writer import write_kb


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--motions", type=int, default=50, help="motion contexts (default 50)")
    parser.add_argument("--tasks", type=int, default=30, help="task contexts (default 30)")
    parser.add_argument(
        "--optional-sensors",
        type=int,
        default=4,
        help="the robot's detector sensors, each of which a scenario may lack (default 4)",
    )
    parser.add_argument(
        "--detectors", type=int, default=100, help="detectors, ranked per motion (default 100)"
    )
    parser.add_argument(
        "--controllers", type=int, default=10, help="controllers, 3 ranked per task (default 10)"
    )
    parser.add_argument("--seed", type=int, default=7, help="random seed (default 7)")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write")
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace the out folder's ontology/ and rules/ if they exist (nothing else there)",
    )
    args = parser.parse_args(argv)
    if args.force:
        for name in ("ontology", "rules"):
            shutil.rmtree(args.out / name, ignore_errors=True)

    started = time.perf_counter()
    try:
        kb = generate(
            detectors=args.detectors,
            motions=args.motions,
            tasks=args.tasks,
            controllers=args.controllers,
            seed=args.seed,
            optional_sensors=args.optional_sensors,
        )
    except ValueError as exc:
        parser.error(str(exc))
    generated = time.perf_counter() - started
    source = (
        f"synthetic: bench/genkb.py --motions {args.motions} --tasks {args.tasks} "
        f"--optional-sensors {args.optional_sensors} --detectors {args.detectors} "
        f"--controllers {args.controllers} --seed {args.seed}"
    )
    try:
        files = write_kb(kb, args.out, default_source=source)
    except FileExistsError as exc:
        print(f"genkb: {exc} (--force replaces it)", file=sys.stderr)
        return 1
    seconds = time.perf_counter() - started

    sensors = len(kb.robots[0].sensors)
    scenarios = len(kb.motion_contexts) * len(kb.task_contexts) * 2**sensors
    print(
        f"wrote {args.out}: {len(kb.detectors)} detectors, {len(kb.controllers)} controllers, "
        f"{len(kb.components)} components, {sensors} detector sensors, "
        f"{len(kb.motion_contexts)} motion x {len(kb.task_contexts)} task contexts, "
        f"{len(kb.detector_rankings)} detector + {len(kb.controller_rankings)} controller "
        f"rankings"
    )
    print(
        f"  scenarios per strategy: {len(kb.motion_contexts)} x {len(kb.task_contexts)} x "
        f"2^{sensors} = {scenarios}"
    )
    for path in files:
        if path.suffix == ".ttl":
            print(f"  {path} ({path.stat().st_size / 1000:.1f} kB)")
    rules = [p.name for p in files if p.suffix != ".ttl"]
    print(f"  {args.out / 'rules'}: {', '.join(rules)}")
    print(f"  {seconds:.2f} s (generate {generated:.2f} s, write {seconds - generated:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
