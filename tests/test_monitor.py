"""``slipkb monitor`` (the worker's motion monitor scored on a labelled recording) and
``slipkb prototypes learn --joints`` (a space over chosen joints, applied to recordings with
more of them)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_runner import slipkb
from kb_fixtures import copy_kb
from slipkb.clients.cli.detect import load_kb
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.algorithms.streams import JointStream
from slipkb.detectors.io.recordings import read_recording, write_bag
from slipkb.detectors.runtime.worker import MIN_DWELL, Worker
from slipkb.detectors.sim.simulator import simulate_trial, trial_specs
from slipkb.detectors.sources.recording import open_bag
from slipkb.ontology.errors import WorkerError
from slipkb.ontology.protocol import MotionChange

ARM = ("right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2")
BAXTER_MAP = (
    "--map", "idle=hold", "--map", "move_to_pick_hover=move_arm", "--map", "move_to_pick=grasp",
    "--map", "lift=move_arm", "--map", "move_to_place_hover=move_arm",
    "--map", "move_to_place=release",
)


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One simulated labelled trial (labels hold, move_base, hold), as `slipkb simulate`
    writes it."""
    spec = next(s for s in trial_specs(1, 5) if s.action == "move_base")
    return write_bag(tmp_path_factory.mktemp("sim") / f"{spec.name}.bag", simulate_trial(spec))


def test_monitor_accuracy_is_the_direct_computation(
    sim_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The figures are those of the worker's streaming monitor, sample by sample, against the
    label in force (computed here without the scoring module)."""
    run = slipkb(capsys, "monitor", "--bag", str(sim_bag), "--map", "move_base=move_base",
                 "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    recording = read_recording(sim_bag)
    assert recording.joints is not None and recording.labels is not None
    kb = load_kb(None)
    assert kb.conceptual_space is not None
    monitor = MotionMonitor(motion_space(kb.conceptual_space), MIN_DWELL)
    joints = recording.joints
    correct = scored = 0
    per_true: dict[str, list[int]] = {}
    for i in range(len(joints)):
        estimate = monitor.update(float(joints.t[i]), joints.velocity[i], joints.names)
        label = recording.labels.at(float(joints.t[i]))
        if label != "move_base":
            continue  # hold is in no --map: not scored
        scored += 1
        correct += estimate.concept == "move_base"
        per_true.setdefault(estimate.concept, []).append(i)
    assert scored > 50
    assert out["scored"] == scored and out["correct"] == correct
    assert out["accuracy"] == pytest.approx(correct / scored)
    assert out["per_context"]["move_base"]["recall"] == pytest.approx(correct / scored)
    assert out["min_dwell"] == MIN_DWELL == 0.1
    assert out["unscored"]["hold"] == len(joints) - scored
    # Every scored sample is truly move_base: the baseline answers it always, at 1.0.
    assert out["majority_baseline"] == {"context": "move_base", "accuracy": 1.0}
    assert sum(map(sum, out["confusion"]["matrix"])) == scored


def test_monitor_text_and_png(
    sim_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "timeline.png"
    run = slipkb(capsys, "monitor", "--bag", str(sim_bag), "--map", "move_base=move_base",
                 "--map", "hold=hold", "--png", str(png))
    assert run.returncode == 0, run.stderr
    assert "not scored (label in no --map): none" in run.stdout
    assert "majority baseline (always " in run.stdout
    assert "context true reported correct recall precision" in " ".join(run.stdout.split())
    assert "confusion (joint samples; rows true, columns reported):" in run.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ("move_base", "--map 'move_base': expected LABEL=CONTEXT, e.g. hold=hold"),
        ("move_base=drive", "'drive' is no motion context; valid: grasp, hold, move_arm,"),
        ("walk=move_base", "the recording has no label 'walk'; its labels: hold, move_base"),
    ],
)
def test_map_errors_are_clear(
    sim_bag: Path, mapping: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "monitor", "--bag", str(sim_bag), "--map", mapping)
    assert run.returncode == 2
    assert message in run.stderr
    assert "Traceback" not in run.stderr


def test_a_label_mapped_twice_is_an_error(
    sim_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "monitor", "--bag", str(sim_bag), "--map", "hold=hold",
                 "--map", "hold=move_arm")
    assert run.returncode == 2
    assert "label 'hold' is already mapped to 'hold'" in run.stderr


def test_without_map_is_a_usage_error(sim_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = slipkb(capsys, "monitor", "--bag", str(sim_bag))
    assert run.returncode == 2 and "--map" in run.stderr


# --- the real Baxter run ------------------------------------------------------------------------


def _learn_arm(capsys: pytest.CaptureFixture[str], bag: Path, out: Path, *extra: str) -> str:
    """Learn the right-arm space; returns what the command wrote to stderr."""
    run = slipkb(capsys, "prototypes", "learn", "--bag", str(bag), "--label-topic",
                 "/tag_multimodal", *BAXTER_MAP, "--joints", ",".join(ARM), "--out", str(out),
                 *extra)
    assert run.returncode == 0, run.stderr
    return run.stderr


@pytest.mark.real_data
def test_joints_chooses_the_dimensions_and_extra_joints_are_ignored(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A space over the 7 right-arm joints, applied to the run's 17 joints: by `monitor` and by
    a worker replaying the bag (same reported contexts at the same times)."""
    kb_dir = copy_kb(tmp_path)
    space_file = kb_dir / "ontology" / "motion_space.ttl"
    _learn_arm(capsys, baxter_bag, space_file)
    kb = load_kb(kb_dir)
    assert kb.conceptual_space is not None
    assert kb.conceptual_space.dimensions == ARM
    run = slipkb(capsys, "monitor", "--bag", str(baxter_bag), "--label-topic",
                 "/tag_multimodal", *BAXTER_MAP, "--space", str(space_file), "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["space"]["dimensions"] == list(ARM)
    assert out["scored"] == out["samples"] > 1000  # every sample is under a mapped label

    recording = read_recording(baxter_bag, label_topic="/tag_multimodal")
    assert recording.joints is not None and len(recording.joints.names) == 17
    trace = MotionMonitor(motion_space(kb.conceptual_space), MIN_DWELL).classify(
        recording.joints
    )
    worker = Worker("baxter", open_bag(baxter_bag, label_topic="/tag_multimodal"), kb)
    worker.setup()
    changes: list[tuple[float, str]] = []
    while not worker.done:
        worker.step()
        changes += [(m.t, m.motion) for m in worker.drain() if isinstance(m, MotionChange)]
    worker.shutdown()
    assert len(changes) >= 2
    assert changes == trace.changes()


@pytest.mark.real_data
def test_missing_joints_are_a_clear_error(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "prototypes", "learn", "--bag", str(baxter_bag), "--label-topic",
                 "/tag_multimodal", *BAXTER_MAP, "--joints", "right_s0,right_wrist")
    assert run.returncode == 2
    assert "--joints ['right_wrist'] are not in the recording's joint states" in run.stderr
    assert "'head_nod', 'head_pan', 'left_e0'" in run.stderr and "named_success.bag" in run.stderr

    space_file = tmp_path / "arm.ttl"
    _learn_arm(capsys, baxter_bag, space_file)
    # The same run without right_w2: the space cannot be applied, said by monitor and worker.
    recording = read_recording(baxter_bag, label_topic="/tag_multimodal")
    joints = recording.joints
    assert joints is not None
    keep = [i for i, n in enumerate(joints.names) if n != "right_w2"]
    fewer = write_bag(tmp_path / "fewer.bag", replace(recording, joints=JointStream(
        joints.t, tuple(joints.names[i] for i in keep), joints.position[:, keep],
        joints.velocity[:, keep])))
    run = slipkb(capsys, "monitor", "--bag", str(fewer), "--map",
                 "idle=hold", "--space", str(space_file))
    assert run.returncode == 2, run.stderr
    assert "lack the motion monitor's dimensions ['right_w2']" in run.stderr
    assert "present: ['head_nod'" in run.stderr and "fewer.bag" in run.stderr

    kb_dir = copy_kb(tmp_path / "kb")
    (kb_dir / "ontology" / "motion_space.ttl").write_text(space_file.read_text())
    worker = Worker("baxter", open_bag(fewer), load_kb(kb_dir))
    worker.setup()
    with pytest.raises(WorkerError, match=r"dimensions \['right_w2'\]"):
        while not worker.done:
            worker.step()
    worker.shutdown()


@pytest.mark.real_data
def test_learn_and_monitor_windows_split_the_run(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Learn on t < 18.95 s, score t >= 18.95 s: the label never seen in training is left out
    of the space (said), and the monitor never reports it."""
    space_file = tmp_path / "first.ttl"
    err = _learn_arm(capsys, baxter_bag, space_file, "--end", "18.95")
    assert "labels ['move_to_place'] have no segment in the window 0-18.95 s" in err
    run = slipkb(capsys, "monitor", "--bag", str(baxter_bag), "--label-topic",
                 "/tag_multimodal", *BAXTER_MAP, "--space", str(space_file), "--start", "18.95")
    assert run.returncode == 0, run.stderr
    assert "note: the space has no prototype of release: never reported" in run.stdout
    assert np.isfinite(float(run.stdout.split("accuracy ")[1].split()[0]))
