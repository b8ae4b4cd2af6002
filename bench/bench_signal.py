"""What the page's signal costs the worker: a detector worker with and without its sampler.

The worker (:class:`slipkb.detectors.runtime.worker.Worker`) runs the simulated carry
(``sim:carry``, its detector switching with the motion context) as fast
as it can, answered in-process by the shipped knowledge base as the service would answer it.
Once as shipped (every detector output goes through
:class:`~slipkb.detectors.runtime.signal.SignalSampler`, a ``signal`` message every 0.5 s),
once with the sampler replaced by one that does nothing, alternating ``--rounds`` times; the
ratio of the medians is what the signal costs. Also: the sampler's own cost per sample
(``add``), and the messages and bytes per second of robot time it sends.

    python bench/bench_signal.py [--rounds 7]

Writes ``bench/results/bench_signal.json``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results
from slipkb.detectors.runtime.signal import SignalSampler
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import open_source
from slipkb.ontology.protocol import (
    DecisionMessage,
    MotionChange,
    Selected,
    SensorsChange,
    SignalMessage,
)
from slipkb.service.engine.snapshot import load_snapshot


class NoSampler:
    """The baseline: takes every sample and sends nothing."""

    def add(self, t: float, detector: str, value: float, threshold: float) -> None:
        return None


def decision(snapshot: Any, seq: int, motion: str, task: str,
             sensors: list[str] | None, running: tuple[str | None, ...]) -> DecisionMessage:
    """What the service would push; it activates what differs from ``running`` (one knowledge
    base here, so names suffice)."""
    kb = snapshot.kb
    d = snapshot.decide(motion, task, sensors)
    wanted = [n for n in (d.detector, d.controller) if n]
    return DecisionMessage(
        decision_seq=seq, motion=motion, task=task, sensors=sorted(d.sensors),
        detector=Selected(name=d.detector, parameters=dict(kb.detector(d.detector).parameters))
        if d.detector else None,
        controller=Selected(name=d.controller,
                            parameters=dict(kb.controller(d.controller).parameters))
        if d.controller else None,
        activate=[n for n in wanted if n not in running],
        deactivate=[n for n in running if n and n not in wanted],
        strategy=d.strategy, kb_hash=d.kb_hash,
        reason=d.explanation.summary,
    )


def run(snapshot: Any, sampler: bool) -> tuple[float, list[SignalMessage], float]:
    """Seconds of wall time, the signal messages sent, seconds of robot time."""
    worker = Worker("r1", open_source("sim:carry", kb=snapshot.kb), snapshot.kb)
    worker.setup()
    if not sampler:
        worker._signal = NoSampler()  # type: ignore[assignment]
    signals: list[SignalMessage] = []
    seq, motion, sensors = 0, None, None
    began = time.perf_counter()
    while not worker.done:
        worker.step()
        for message in worker.drain():
            if isinstance(message, SignalMessage):
                signals.append(message)
            elif isinstance(message, MotionChange | SensorsChange):
                if isinstance(message, MotionChange):
                    motion = message.motion
                else:
                    sensors = message.sensors
                if motion is not None:
                    seq += 1
                    running = (worker.detector_name, worker.controller_name)
                    worker.push(decision(snapshot, seq, motion, "carry", sensors, running))
    return time.perf_counter() - began, signals, worker.t


def sampler_cost(samples: int = 200_000) -> float:
    """Microseconds per ``SignalSampler.add`` at 1 kHz samples."""
    sampler = SignalSampler()
    began = time.perf_counter()
    for i in range(samples):
        sampler.add(i / 1000, "force_slip_detector", 0.5 + (i % 7) * 0.1, 1.5)
    return (time.perf_counter() - began) / samples * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    snapshot = load_snapshot()
    run(snapshot, True)  # warm: imports, caches
    with_sampler, without = [], []
    signals: list[SignalMessage] = []
    robot_seconds = 0.0
    for _ in range(args.rounds):
        seconds, signals, robot_seconds = run(snapshot, True)
        with_sampler.append(seconds)
        without.append(run(snapshot, False)[0])
    ratio = statistics.median(with_sampler) / statistics.median(without)
    sent = sum(len(m.model_dump_json()) for m in signals)
    figures = {
        "command": "python bench/bench_signal.py " + " ".join(sys.argv[1:]),
        "rounds": args.rounds,
        "robot_seconds": robot_seconds,
        "worker_seconds_with_sampler": with_sampler,
        "worker_seconds_without": without,
        "median_ratio": ratio,
        "sampler_us_per_sample": sampler_cost(),
        "signal_messages_per_robot_second": len(signals) / robot_seconds,
        "signal_bytes_per_robot_second": sent / robot_seconds,
        "points_per_message_mean": statistics.fmean(len(m.points) for m in signals),
        "machine": machine(),
    }
    print(f"worker over sim:carry ({robot_seconds:.1f} s of robot time), median of "
          f"{args.rounds}: {statistics.median(with_sampler) * 1000:.0f} ms with the sampler, "
          f"{statistics.median(without) * 1000:.0f} ms without (ratio {ratio:.3f})")
    print(f"sampler: {figures['sampler_us_per_sample']:.2f} us per sample; "
          f"{figures['signal_messages_per_robot_second']:.2f} signal messages and "
          f"{figures['signal_bytes_per_robot_second']:.0f} bytes per second of robot time "
          f"({figures['points_per_message_mean']:.1f} points each)")
    write_results("bench_signal", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
