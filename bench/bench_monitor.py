"""The motion monitor on the real Baxter run: a space learned on part of it, scored on the rest.

Run: ``.venv/bin/python bench/bench_monitor.py [--bag PATH]`` (default
``../shared/data/baxter_pick_place/named_success.bag`` or ``$SLIPKB_DATA``). Prints the figures
and writes ``bench/results/bench_monitor.json``.

The recording's phases (the ``tag`` of ``/tag_multimodal``) are mapped to motion contexts as
:data:`MAP` says; the space is learned over the seven right-arm joints (the arm that moves; the
left arm and the head stay within 0.05 rad/s) and applied to all 17 joints of the recording
(the extra ten are ignored). Two splits, each beside the majority-class baseline (always the
most frequent true context of the test samples):

* ``chronological``: learn on the first 60 % of the labelled time, test on the last 40 %. It
  runs the real commands ``slipkb prototypes learn ... --end T`` and ``slipkb monitor ...
  --start T`` (printed) and checks them against the same figures computed in-process;
* ``per_segment``: the first 60 % of every labelled segment trains, the last 40 % tests (every
  phase is seen in training; neighbouring samples are correlated, so this is optimistic).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine, write_results

REPO = Path(__file__).resolve().parent.parent
LABEL_TOPIC = "/tag_multimodal"
MAP = {
    "idle": "hold",
    "move_to_pick_hover": "move_arm",
    "move_to_pick": "grasp",
    "lift": "move_arm",
    "move_to_place_hover": "move_arm",
    "move_to_place": "release",
}
JOINTS = ("right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2")
TRAIN_SHARE = 0.6


def _default_bag() -> Path:
    data = Path(os.environ.get("SLIPKB_DATA", REPO.parent / "shared" / "data"))
    return data / "baxter_pick_place" / "named_success.bag"


def _cli(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "slipkb.clients", *argv],
        capture_output=True, text=True, check=False,
    )


def _figures(result: Any) -> dict[str, Any]:
    out = result.to_json()
    return {k: out[k] for k in (
        "scored", "correct", "accuracy", "majority_baseline", "per_context", "contexts",
        "confusion", "unscored")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=_default_bag())
    args = parser.parse_args()
    if not args.bag.is_file():
        print(f"real recording not found at {args.bag} (set SLIPKB_DATA to ../shared/data)")
        return 1

    from slipkb.detectors.algorithms.motion import MotionMonitor
    from slipkb.detectors.algorithms.params import MotionSpace
    from slipkb.detectors.algorithms.streams import JointStream
    from slipkb.detectors.calibration.prototypes import learn_prototypes
    from slipkb.detectors.evaluation.monitor_score import score
    from slipkb.detectors.io.recordings import read_recording
    from slipkb.detectors.runtime.worker import MIN_DWELL

    recording = read_recording(args.bag, label_topic=LABEL_TOPIC, require=("joints", "labels"))
    joints, labels = recording.joints, recording.labels
    assert joints is not None and labels is not None
    t0, t1 = float(labels.t[0]), float(joints.t[-1])
    split = round(t0 + TRAIN_SHARE * (t1 - t0), 2)
    segment = np.searchsorted(labels.t, joints.t, side="right") - 1
    seg_start = labels.t[np.clip(segment, 0, None)]
    seg_end = np.append(labels.t[1:], np.inf)[np.clip(segment, 0, None)]
    seg_end = np.minimum(seg_end, t1)
    masks = {
        "chronological": joints.t < split,
        "per_segment": joints.t < seg_start + TRAIN_SHARE * (seg_end - seg_start),
    }

    def run(train: np.ndarray, from_split: bool) -> tuple[Any, dict[str, Any]]:
        part = JointStream(joints.t[train], joints.names, joints.position[train],
                           joints.velocity[train])
        present = {labels.names[i] for i in np.unique(segment[train]) if i >= 0}
        learned = learn_prototypes(
            part, labels, dimensions=JOINTS, concepts=MAP,
            ignore=[n for n in labels.names if n not in present], source=recording.source,
        )
        # The space as `prototypes learn` writes it (4 decimals), one domain of weight 1.
        space = MotionSpace(
            dimensions=JOINTS,
            weights=np.ones(len(JOINTS)),
            prototypes=np.array([[round(p.values[d], 4) for d in JOINTS] for p in learned]),
            prototype_names=tuple(p.name for p in learned),
            prototype_concepts=tuple(p.concept for p in learned),
        )
        # All 17 joints (ten are extra). The chronological test part is run from its start,
        # as `slipkb monitor --start` runs it; the per-segment one over the whole run, the
        # training samples being left unscored.
        test = ~train
        first = int(np.argmax(test)) if from_split else 0
        stream = JointStream(joints.t[first:], joints.names, joints.position[first:],
                             joints.velocity[first:])
        trace = MotionMonitor(space, MIN_DWELL).classify(stream)
        result = _restrict(score(trace, labels, MAP), test[first:])
        return result, {
            "train_samples": int(train.sum()),
            "test_samples": int((~train).sum()),
            "prototypes": {p.name: {"concept": p.concept, "samples": p.samples}
                           for p in learned},
        }

    figures: dict[str, Any] = {
        "bag": str(args.bag),
        "label_topic": LABEL_TOPIC,
        "map": MAP,
        "joints": list(JOINTS),
        "recording_joints": list(joints.names),
        "min_dwell": MIN_DWELL,
        "labelled_time": [t0, t1],
        "splits": {},
    }
    for name, train in masks.items():
        result, info = run(train, from_split=name == "chronological")
        figures["splits"][name] = {**info, **_figures(result)}
    figures["splits"]["chronological"]["split_at"] = split

    # The same chronological split through the real commands.
    maps = [arg for label, ctx in MAP.items() for arg in ("--map", f"{label}={ctx}")]
    with tempfile.TemporaryDirectory() as temp:
        space_file = Path(temp) / "baxter_space.ttl"
        learn = ["prototypes", "learn", "--bag", str(args.bag), "--label-topic", LABEL_TOPIC,
                 *maps, "--joints", ",".join(JOINTS), "--end", str(split),
                 "--out", str(space_file)]
        monitor = ["monitor", "--bag", str(args.bag), "--label-topic", LABEL_TOPIC, *maps,
                   "--space", str(space_file), "--start", str(split), "--json"]
        done = _cli(*learn)
        if done.returncode != 0:
            print(done.stderr)
            return 1
        done = _cli(*monitor)
        if done.returncode != 0:
            print(done.stderr)
            return 1
        cli = json.loads(done.stdout)
    shown = [" ".join(["slipkb", *c]).replace(str(space_file), "baxter_space.ttl")
             for c in (learn, monitor[:-1])]
    figures["commands"] = shown
    chrono = figures["splits"]["chronological"]
    if (cli["correct"], cli["scored"]) != (chrono["correct"], chrono["scored"]):
        print(f"the commands disagree with the in-process run: {cli['correct']}/{cli['scored']} "
              f"against {chrono['correct']}/{chrono['scored']}")
        return 1
    figures["machine"] = machine()

    for name, split_figures in figures["splits"].items():
        base = split_figures["majority_baseline"]
        print(f"{name}: train {split_figures['train_samples']} samples, test "
              f"{split_figures['test_samples']}; accuracy {split_figures['accuracy']:.3f} "
              f"({split_figures['correct']}/{split_figures['scored']}), majority baseline "
              f"(always {base['context']}) {base['accuracy']:.3f}")
        for context, s in split_figures["per_context"].items():
            recall = "-" if s["recall"] is None else f"{s['recall']:.3f}"
            precision = "-" if s["precision"] is None else f"{s['precision']:.3f}"
            print(f"  {context:9s} true {s['true']:4d} reported {s['reported']:4d} "
                  f"recall {recall} precision {precision}")
        print(f"  confusion {split_figures['contexts']}: {split_figures['confusion']['matrix']}")
    print("commands (chronological split; same figures):")
    for line in figures["commands"]:
        print(f"  {line}")
    write_results("bench_monitor", figures)
    return 0


def _restrict(result: Any, keep: np.ndarray) -> Any:
    """``result`` scored over the samples in ``keep`` only (the others count as unscored)."""
    from dataclasses import replace

    mask = result.scored_mask & keep
    n = len(result.contexts)
    confusion = np.bincount(result.truth[mask] * n + result.predicted[mask],
                            minlength=n * n).reshape(n, n)
    unscored = dict(result.unscored)
    trained = int((result.scored_mask & ~keep).sum())
    if trained:
        unscored["(training samples)"] = trained
    return replace(result, confusion=confusion, scored_mask=mask, unscored=unscored)


if __name__ == "__main__":
    sys.exit(main())
