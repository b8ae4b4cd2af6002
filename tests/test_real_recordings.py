"""The real recordings of ../shared/data: read as documented, and the detectors on them.

Skipped with a message when the data folder is absent (fixtures ``sdh2_bag``, ``baxter_bag``).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_runner import slipkb
from rdflib import Graph, Namespace
from rdflib.namespace import RDF
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from slipkb.clients.cli.detect import load_kb
from slipkb.detectors.algorithms import batch
from slipkb.detectors.calibration.thresholds import calibrate
from slipkb.detectors.io.recordings import (
    MULTIMODAL_TYPE,
    SDH2_PAD_NAMES,
    read_recording,
    write_bag,
)
from slipkb.ontology.errors import LabelError

pytestmark = pytest.mark.real_data

SDH2_SHAPES = ((14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6))


# --- SDH-2 tactile bag (static grasp, no slip) ----------------------------------------------------


def test_sdh2_bag_has_six_pads_of_the_documented_shapes(sdh2_bag: Path) -> None:
    rec = read_recording(sdh2_bag, require=("tactile",))
    tactile = rec.tactile
    assert tactile is not None
    assert len(tactile) == 286
    assert tactile.pad_names == SDH2_PAD_NAMES
    assert tuple(p.shape[1:] for p in tactile.pads) == SDH2_SHAPES
    assert all(p.shape[0] == 286 for p in tactile.pads)
    assert not tactile.pads[1].any() and not tactile.pads[2].any()  # pads 1 and 2 read zero
    assert all(tactile.pads[i].any() for i in (0, 3, 4, 5))
    raw = np.concatenate([p.ravel() for p in tactile.pads])
    assert raw.min() >= 0 and raw.max() <= 4095  # raw 12-bit readings
    assert tactile.t[0] == 0.0 and tactile.t[-1] == pytest.approx(9.08, abs=0.01)
    assert np.all(np.diff(tactile.seq) == 1)  # no dropped frames
    assert rec.wrench is None and rec.joints is None and rec.labels is None


def test_tactile_detector_raises_no_alarm_at_the_shipped_threshold(sdh2_bag: Path) -> None:
    kb = load_kb(None)
    params = batch.parameters("tactile", kb)
    rec = read_recording(sdh2_bag, require=("tactile",))
    trace = batch.run("tactile", rec, params)
    assert trace.events == []
    # The stated margin: the shipped threshold is at least 10x the largest no-slip value.
    result = calibrate("tactile", rec, params)
    floor = result.floors[0]
    assert floor.shipped == params.threshold
    assert floor.shipped_margin >= 10.0
    assert floor.recommended <= floor.shipped
    assert len(result.alarms_shipped) == 0


def test_sdh2_detect_and_calibrate_commands(
    sdh2_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    done = slipkb(capsys, "detect", "--bag", str(sdh2_bag), "--detector", "tactile", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["events"] == [] and out["frames"] == 286 and out["dropped_frames"] == 0
    assert out["detector"] == "tactile_slip_detector"
    done = slipkb(capsys, "calibrate", "--bag", str(sdh2_bag), "--detector", "tactile")
    assert done.returncode == 0, done.stderr
    assert "alarms at the shipped threshold: 0" in done.stdout
    assert "noise floor (largest)" in done.stdout
    # The force detector needs a wrench topic this bag does not have: a clear error.
    done = slipkb(capsys, "detect", "--bag", str(sdh2_bag), "--detector", "force")
    assert done.returncode == 2
    assert "/wrench" in done.stderr and "/dsa_controller/tactile_data" in done.stderr
    assert "Traceback" not in done.stderr


# --- Baxter pick-and-place bag (joints, wrench, phase tags; no slip) ---------------------------


def test_baxter_bag_streams(baxter_bag: Path) -> None:
    rec = read_recording(baxter_bag, require=("joints", "wrench", "labels"))
    joints, wrench, labels = rec.joints, rec.wrench, rec.labels
    assert joints is not None and wrench is not None and labels is not None
    assert len(joints.names) == 17 and "right_s0" in joints.names
    assert joints.velocity.shape == (len(joints), 17)
    assert 1400 < len(joints) < 2000  # the arm messages, re-sent samples kept once
    assert "gripper" in rec.meta["joints_dropped"]
    assert wrench.frame_id == "robotiq_force_torque_frame_id"
    duration = wrench.t[-1] - wrench.t[0]
    assert duration == pytest.approx(31.6, abs=0.2)
    assert 75 < len(wrench) / duration < 95  # the Robotiq's ~80 Hz
    assert labels.names == ("idle", "move_to_pick_hover", "move_to_pick", "lift",
                            "move_to_place_hover", "move_to_place", "idle")
    # The object's weight shows in Fz while it is carried (README: about 6-7 N).
    carry = (wrench.t >= labels.t[4]) & (wrench.t < labels.t[5])
    empty = (wrench.t >= labels.t[1]) & (wrench.t < labels.t[2])
    weight = wrench.force[carry, 2].mean() - wrench.force[empty, 2].mean()
    assert 6.0 < weight < 8.0


def test_force_detector_tares_the_carried_weight(baxter_bag: Path) -> None:
    """Along Fz, activated before the pick the weight reads as slip; activated while carrying,
    the tare removes it and the signal is noise around zero."""
    kb = load_kb(None)
    rec = read_recording(baxter_bag)
    base = batch.parameters("force", kb)
    along_z = replace(base, direction=(0.0, 0.0, 1.0))
    whole = batch.run("force", rec, along_z)
    assert rec.labels is not None
    start, end = batch.label_window(rec.labels, "move_to_place_hover")
    carried = batch.run("force", batch.clip(rec, start, end), along_z)
    held = (whole.t >= start) & (whole.t < end)
    assert np.median(whole.value[held]) > 6.0  # the weight, not tared
    assert abs(np.median(carried.value[carried.available])) < 0.5  # tared at activation


def test_baxter_detect_and_calibrate_commands(
    baxter_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    done = slipkb(capsys, "detect", "--bag", str(baxter_bag), "--detector", "force", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["detector"] == "force_slip_detector" and out["frames"] > 2500
    assert all(e["kind"] in ("slip_up", "slip_down") for e in out["events"])
    done = slipkb(capsys, "calibrate", "--bag", str(baxter_bag), "--detector", "force",
                  "--direction", "0,0,1", "--during", "move_to_place_hover", "--json")
    assert done.returncode == 0, done.stderr
    cal = json.loads(done.stdout)
    floor = cal["floors"][0]
    assert floor["parameter"] == "threshold" and floor["floor"] > 0
    assert cal["alarms_at_recommended"] == 0
    assert cal["window"]["start"] == pytest.approx(16.2, abs=0.1)
    # No tactile topic in this bag: a clear error, not a traceback.
    done = slipkb(capsys, "detect", "--bag", str(baxter_bag), "--detector", "tactile")
    assert done.returncode == 2 and "/tag_multimodal" in done.stderr
    assert "Traceback" not in done.stderr


def test_baxter_prototypes_learn(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "baxter.ttl"
    maps = [f"--map={phase}=move_arm" for phase in
            ("move_to_pick_hover", "move_to_pick", "lift", "move_to_place_hover",
             "move_to_place")]
    done = slipkb(capsys, "prototypes", "learn", "--bag", str(baxter_bag), "--label-topic",
                  "/tag_multimodal", "--map", "idle=hold", *maps, "--out", str(out))
    assert done.returncode == 0, done.stderr
    slip = Namespace("https://slipkb.org/ns#")
    graph = Graph().parse(out, format="turtle")
    assert len(set(graph.subjects(RDF.type, slip.Prototype))) == 6
    assert len(set(graph.subjects(RDF.type, slip.Dimension))) == 17


@pytest.mark.parametrize("fmt", ["ros1", "ros2"])
def test_sdh2_recording_survives_a_write_read_round_trip(
    sdh2_bag: Path, tmp_path: Path, fmt: str
) -> None:
    rec = read_recording(sdh2_bag)
    target = tmp_path / ("copy.bag" if fmt == "ros1" else "copy")
    copy = read_recording(write_bag(target, rec, format=fmt))
    assert rec.tactile is not None and copy.tactile is not None
    np.testing.assert_allclose(copy.tactile.t, rec.tactile.t, rtol=0, atol=1e-9)
    for a, b in zip(copy.tactile.pads, rec.tactile.pads, strict=True):
        np.testing.assert_array_equal(a, b)
    if fmt == "ros1":
        np.testing.assert_array_equal(copy.tactile.seq, rec.tactile.seq)


def test_unknown_baxter_tag_is_a_located_label_error(baxter_bag: Path, tmp_path: Path) -> None:
    """A Tag_MultiModal bag (the real bag's own definition) whose tag names no phase."""
    with Reader(baxter_bag) as reader:
        conn = reader.connections[0]
        definition, md5 = conn.msgdef.data, conn.digest
        raws = [raw for _, (_, _, raw) in zip(range(5), reader.messages(), strict=False)]
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, MULTIMODAL_TYPE))
    path = tmp_path / "tags.bag"
    with Writer(path) as writer:
        out = writer.add_connection("/tag_multimodal", MULTIMODAL_TYPE, msgdef=definition,
                                    md5sum=md5)
        for i, raw in enumerate(raws):
            msg: Any = store.deserialize_ros1(raw, MULTIMODAL_TYPE)
            msg.tag = 9 if i == 3 else 0
            writer.write(out, 10**18 + i * 10**7, store.serialize_ros1(msg, MULTIMODAL_TYPE))
    with pytest.raises(LabelError) as err:
        read_recording(path)
    text = str(err.value)
    assert "topic /tag_multimodal, message 3" in text and "tag 9" in text
    assert "0 (idle)" in text and "5 (lift)" in text
