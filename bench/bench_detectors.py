"""Speed of the slip detectors and the motion monitor, each beside a plain baseline.

Run: ``/work/venv/bin/python bench/bench_detectors.py [--quick]``. Prints the figures and writes
``bench/results/bench_detectors.json``. BLAS is limited to one thread with threadpoolctl when
it is installed (the targets are per core); the JSON records the BLAS library and threads.

Targets (issue 3): tactile on six SDH-2 pads >= 100,000 frames/s batch and <= 100 us/frame
streaming; force detector and motion monitor (17 dimensions, 8 prototypes) >= 5,000,000
samples/s batch and <= 10 us/sample streaming. Baselines, measured in the same run: a per-frame
``scipy.signal.convolve2d`` loop (tactile) and plain numpy (force, nearest prototype).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from slipkb.detectors.algorithms.force import ForceSlipDetector, tared_force_signal
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import ForceParameters, MotionSpace, TactileParameters
from slipkb.detectors.algorithms.tactile import TactileSlipDetector, literal_flow, slip_tactile

SHAPES = [(14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6)]
RESULTS = Path(__file__).resolve().parent / "results" / "bench_detectors.json"


@contextlib.contextmanager
def one_blas_thread() -> Iterator[dict[str, Any]]:
    info: dict[str, Any] = {"numpy": np.__version__, "python": platform.python_version()}
    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:
        info["threadpoolctl"] = "not installed: BLAS threads not limited"
        info["blas"] = str(np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas"))
        yield info
        return
    info["blas_before"] = threadpool_info()
    with threadpool_limits(limits=1):
        info["blas"] = threadpool_info()
        yield info


#: CPU seconds of the best repeat of every timing, by label (the machine is shared: wall time
#: includes waiting for a core, CPU time does not; the targets are judged on wall time).
CPU_TIMES: dict[str, float] = {}


def best_time(fn: Callable[[], object], repeat: int, label: str = "") -> float:
    """Best wall-clock seconds over ``repeat`` runs (the CPU seconds go to CPU_TIMES)."""
    best = best_cpu = float("inf")
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    if label:
        CPU_TIMES[label] = best_cpu
    return best


def tactile_frames(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Raw SDH-2-like frames: a drifting contact patch plus sparse noise on every pad."""
    pads = []
    for rows, cols in SHAPES:
        raw = np.zeros((n, rows, cols))
        centre = (rows / 2 + 2 * np.sin(np.arange(n) / 40.0)).astype(int)
        for k in range(n):
            raw[k, max(centre[k] - 2, 0) : centre[k] + 2, 1:5] = 1500.0
        raw += rng.integers(0, 40, raw.shape) * (rng.random(raw.shape) < 0.2)
        pads.append(raw)
    return pads


def literal_loop(pads: list[np.ndarray], full_scale: float) -> np.ndarray:
    """The straightforward baseline: per frame and pad, ``convolve2d`` and eq. 3-7."""
    n = pads[0].shape[0]
    out = np.zeros(n)
    prev_flow: list[tuple[float, float] | None] = [None] * len(pads)
    for k in range(1, n):
        for i, raw in enumerate(pads):
            cur, prev = raw[k] / full_scale, raw[k - 1] / full_scale
            flow = literal_flow(cur, prev)
            pf = prev_flow[i]
            if flow is not None and pf is not None:
                out[k] += cur.mean() * ((flow[0] - pf[0]) ** 2 + (flow[1] - pf[1]) ** 2)
            prev_flow[i] = flow
    return out


def bench_tactile(rng: np.random.Generator, quick: bool) -> dict[str, Any]:
    params = TactileParameters()
    n = 20_000 if quick else 50_000
    pads = tactile_frames(rng, n)
    batch_s = best_time(lambda: slip_tactile(pads, params.full_scale), 3, "tactile_batch")
    n_lit = 300 if quick else 1_000
    lit_pads = [p[:n_lit] for p in pads]
    lit_s = best_time(lambda: literal_loop(lit_pads, params.full_scale), 1, "tactile_literal")
    np.testing.assert_allclose(
        slip_tactile(lit_pads, params.full_scale),
        literal_loop(lit_pads, params.full_scale),
        rtol=1e-9,
        atol=1e-18,
    )
    n_stream = 3_000 if quick else 10_000
    frames = [[p[k] for p in pads] for k in range(n_stream)]
    det = TactileSlipDetector(params)

    def stream() -> None:
        det.reset()
        for k, frame in enumerate(frames):
            det.update(k / 30.0, k, frame)

    stream_s = best_time(stream, 3, "tactile_stream")
    batch_fps = n / batch_s
    literal_fps = n_lit / lit_s
    stream_us = stream_s / n_stream * 1e6
    literal_us = lit_s / n_lit * 1e6
    cpu = CPU_TIMES
    return {
        "pads": [list(s) for s in SHAPES],
        "cpu_batch_frames_per_s": n / cpu["tactile_batch"],
        "cpu_stream_us_per_frame": cpu["tactile_stream"] / n_stream * 1e6,
        "cpu_literal_loop_frames_per_s": n_lit / cpu["tactile_literal"],
        "batch_frames": n,
        "batch_frames_per_s": batch_fps,
        "literal_loop_frames_per_s": literal_fps,
        "batch_speedup_vs_literal": batch_fps / literal_fps,
        "stream_us_per_frame": stream_us,
        "literal_us_per_frame": literal_us,
        "stream_speedup_vs_literal": literal_us / stream_us,
        "target_batch_frames_per_s": 100_000,
        "target_stream_us_per_frame": 100,
        "meets_batch_target": batch_fps >= 100_000,
        "meets_stream_target": stream_us <= 100,
    }


def bench_force(rng: np.random.Generator, quick: bool) -> dict[str, Any]:
    rot = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    params = ForceParameters(grasp_rotation=tuple(map(tuple, rot)), tare_samples=25)
    n = 2_000_000 if quick else 5_000_000
    force = rng.normal(size=(n, 3))
    d = np.asarray(params.direction)
    batch_s = best_time(lambda: tared_force_signal(force, params), 3, "force_batch")
    plain_s = best_time(lambda: (force - force[:25].mean(axis=0)) @ rot.T @ d, 3)
    n_stream = 50_000 if quick else 200_000
    rows = force[:n_stream]
    det = ForceSlipDetector(params)

    def stream() -> None:
        det.reset()
        for k, f in enumerate(rows):
            det.update(k * 0.02, f)

    def plain_stream() -> None:
        for f in rows:
            float((rot @ f) @ d)

    stream_s = best_time(stream, 3, "force_stream")
    plain_stream_s = best_time(plain_stream, 1)
    return {
        "cpu_batch_samples_per_s": n / CPU_TIMES["force_batch"],
        "cpu_stream_us_per_sample": CPU_TIMES["force_stream"] / n_stream * 1e6,
        "batch_samples": n,
        "batch_samples_per_s": n / batch_s,
        "plain_numpy_samples_per_s": n / plain_s,
        "batch_ratio_vs_plain": plain_s / batch_s,
        "stream_us_per_sample": stream_s / n_stream * 1e6,
        "plain_numpy_us_per_sample": plain_stream_s / n_stream * 1e6,
        "stream_speedup_vs_plain": plain_stream_s / stream_s,
        "target_batch_samples_per_s": 5_000_000,
        "target_stream_us_per_sample": 10,
        "meets_batch_target": n / batch_s >= 5_000_000,
        "meets_stream_target": stream_s / n_stream * 1e6 <= 10,
    }


def shipped_space() -> tuple[MotionSpace, str]:
    try:
        from slipkb.detectors.algorithms.params import motion_space
        from slipkb.service.engine.snapshot import load_snapshot

        space = load_snapshot().kb.conceptual_space
        if space is not None:
            return motion_space(space), "shipped knowledge base"
    except Exception as exc:  # the bench still runs on a synthetic space
        print(f"(knowledge base not loaded: {exc}; synthetic space)", file=sys.stderr)
    rng = np.random.default_rng(1)
    concepts = ("hold", "grasp", "release", *["move_base"] * 3, *["move_arm"] * 2)
    return (
        MotionSpace(
            tuple(f"j{i}" for i in range(17)),
            np.ones(17),
            rng.normal(size=(8, 17)),
            tuple(f"p{i}" for i in range(8)),
            concepts,
        ),
        "synthetic",
    )


def bench_motion(rng: np.random.Generator, quick: bool) -> dict[str, Any]:
    space, source = shipped_space()
    protos = space.prototypes
    mon = MotionMonitor(space, min_dwell=0.2)
    n = 1_000_000 if quick else 2_000_000
    x = protos[rng.integers(0, len(protos), n)] + rng.normal(0, 0.15, (n, protos.shape[1]))
    batch_s = best_time(lambda: mon.nearest(x), 3, "motion_batch")
    pn = (protos * protos).sum(axis=1)

    def plain() -> np.ndarray:  # the usual numpy nearest prototype, labels only
        out = np.empty(n, dtype=np.intp)
        for lo in range(0, n, 65_536):
            block = x[lo : lo + 65_536]
            out[lo : lo + 65_536] = np.argmin(pn - 2.0 * block @ protos.T, axis=1)
        return out

    plain_s = best_time(plain, 3)
    agree = float(np.mean(plain() == mon.nearest(x).prototype))
    n_stream = 50_000 if quick else 200_000
    rows = x[:n_stream]

    def stream() -> None:
        mon.reset()
        for k, row in enumerate(rows):
            mon.update(k * 0.01, row)

    def plain_stream() -> None:
        for row in rows:
            int(np.argmin(((protos - row) ** 2).sum(axis=1)))

    stream_s = best_time(stream, 3, "motion_stream")
    plain_stream_s = best_time(plain_stream, 1)
    return {
        "cpu_batch_samples_per_s": n / CPU_TIMES["motion_batch"],
        "cpu_stream_us_per_sample": CPU_TIMES["motion_stream"] / n_stream * 1e6,
        "space": source,
        "dimensions": len(space.dimensions),
        "prototypes": len(space.prototype_names),
        "batch_samples": n,
        "batch_samples_per_s": n / batch_s,
        "plain_numpy_samples_per_s": n / plain_s,
        "batch_ratio_vs_plain": plain_s / batch_s,
        "labels_agree_with_plain": agree,
        "stream_us_per_sample": stream_s / n_stream * 1e6,
        "plain_numpy_us_per_sample": plain_stream_s / n_stream * 1e6,
        "stream_ratio_vs_plain": plain_stream_s / stream_s,
        "note": "the monitor also computes the confidence and runner-up; plain: labels only",
        "target_batch_samples_per_s": 5_000_000,
        "target_stream_us_per_sample": 10,
        "meets_batch_target": n / batch_s >= 5_000_000,
        "meets_stream_target": stream_s / n_stream * 1e6 <= 10,
    }


def bench_composed(rng: np.random.Generator, quick: bool) -> dict[str, Any]:
    """The combined detector streaming, called directly and composed from the knowledge base's
    graph (what a worker runs since issue 9): the same numbers, and what the composition costs.
    Per tactile frame, with the wrench samples between frames (50 Hz wrench, 30 Hz tactile)."""
    from slipkb.detectors.algorithms.combined import CombinedSlipDetector
    from slipkb.detectors.algorithms.frames import TactileFrame, WrenchSample
    from slipkb.detectors.algorithms.graph import compose
    from slipkb.detectors.algorithms.params import CombinedParameters
    from slipkb.service.engine.snapshot import load_snapshot

    kb = load_snapshot().kb
    graph = kb.detector("combined_slip_detector")
    seconds = 10 if quick else 60
    frames = tactile_frames(rng, 30 * seconds)
    force = rng.normal(0.0, 0.5, (50 * seconds, 3))
    samples: list[Any] = [WrenchSample(k / 50, k, force[k]) for k in range(len(force))]
    samples += [
        TactileFrame(k / 30 + 1e-6, k, [pad[k] for pad in frames]) for k in range(len(frames[0]))
    ]
    samples.sort(key=lambda s: s.t)

    def run(build: Callable[[], Any]) -> Callable[[], list[Any]]:
        def go() -> list[Any]:
            det = build()
            return [det.feed(s) for s in samples]

        return go

    direct = run(lambda: CombinedSlipDetector(CombinedParameters.from_detector(graph, kb)))
    composed = run(lambda: compose(graph, kb))
    assert direct() == composed(), "the composed detector must give the direct one's outputs"
    repeat = 3 if quick else 5
    n = len(frames[0])
    t_direct = best_time(direct, repeat) / n * 1e6
    t_composed = best_time(composed, repeat) / n * 1e6
    return {
        "tactile_frames": n,
        "wrench_samples": len(force),
        "direct_us_per_frame": t_direct,
        "composed_us_per_frame": t_composed,
        "composed_over_direct": t_composed / t_direct,
        "same_outputs": True,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller inputs (a few seconds)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON file to write")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    with one_blas_thread() as env:
        env["load_average_1_5_15_min"] = list(os.getloadavg())
        env["cpu_count"] = os.cpu_count()
        results = {
            "environment": env,
            "quick": args.quick,
            "tactile": bench_tactile(rng, args.quick),
            "force": bench_force(rng, args.quick),
            "motion": bench_motion(rng, args.quick),
            "composed": bench_composed(rng, args.quick),
        }
    t, f, m = results["tactile"], results["force"], results["motion"]
    print("tactile (6 pads, 14x6/13x6)")
    print(
        f"  batch  {t['batch_frames_per_s']:>14,.0f} frames/s   literal convolve2d loop "
        f"{t['literal_loop_frames_per_s']:,.0f} frames/s   x{t['batch_speedup_vs_literal']:,.0f}"
    )
    print(
        f"  stream {t['stream_us_per_frame']:>14.1f} us/frame   literal "
        f"{t['literal_us_per_frame']:,.1f} us/frame   x{t['stream_speedup_vs_literal']:,.1f}"
    )
    for label, r in (("force", f), (f"motion ({m['dimensions']} dims, 8 prototypes)", m)):
        print(label)
        print(
            f"  batch  {r['batch_samples_per_s']:>14,.0f} samples/s  plain numpy "
            f"{r['plain_numpy_samples_per_s']:,.0f} samples/s   "
            f"ratio {r['batch_ratio_vs_plain']:.2f}"
        )
        print(
            f"  stream {r['stream_us_per_sample']:>14.2f} us/sample  plain numpy "
            f"{r['plain_numpy_us_per_sample']:.2f} us/sample"
        )
    targets = {
        k: (r["meets_batch_target"], r["meets_stream_target"])
        for k, r in (("tactile", t), ("force", f), ("motion", m))
    }
    print(
        "CPU time (excludes waiting for a core): "
        f"tactile {t['cpu_batch_frames_per_s']:,.0f} frames/s, "
        f"{t['cpu_stream_us_per_frame']:.1f} us/frame; force "
        f"{f['cpu_batch_samples_per_s']:,.0f}/s, {f['cpu_stream_us_per_sample']:.2f} us; motion "
        f"{m['cpu_batch_samples_per_s']:,.0f}/s, {m['cpu_stream_us_per_sample']:.2f} us"
    )
    print("targets met on wall time (batch, stream):", targets)
    c = results["composed"]
    print(
        f"combined detector streaming, per tactile frame with its wrench samples: direct "
        f"{c['direct_us_per_frame']:.1f} us, composed from the knowledge base's graph "
        f"{c['composed_us_per_frame']:.1f} us (ratio {c['composed_over_direct']:.3f}; "
        "same outputs)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, default=str) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
