"""``slipkb detect`` and ``slipkb calibrate`` on small bags with known slips."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from slipkb.clients.cli import main
from slipkb.detectors.algorithms.streams import Labels, Recording, TactileStream, WrenchStream
from slipkb.detectors.calibration.thresholds import round_up
from slipkb.detectors.io.recordings import SDH2_PAD_NAMES, read_recording, write_bag

SHAPES = ((14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6))
RATE = 50.0


def wrench_bag(path: Path, fx: np.ndarray, labels: Labels | None = None) -> Path:
    n = len(fx)
    force = np.zeros((n, 3))
    force[:, 0] = fx
    wrench = WrenchStream(np.arange(n) / RATE, np.arange(n, dtype=np.int64), force,
                          np.zeros((n, 3)), "lwr_7_link")
    return write_bag(path, Recording(start_ns=10**18, wrench=wrench, labels=labels))


def slipping_fx() -> np.ndarray:
    """4 s at 50 Hz: a held object (+2 N, tared away), slip up +3 N at 1 s, down -3 N at 2.5 s."""
    fx = np.full(200, 2.0)
    fx[50:60] += 3.0
    fx[125:135] -= 3.0
    return fx


def tactile_bag(path: Path, *, moving: bool) -> Path:
    """3 s at 30 Hz: a 2x2 pressure blob on pad 0, still or moving one row per frame."""
    n = 90
    pads = [np.zeros((n, r, c)) for r, c in SHAPES]
    for k in range(n):
        row = (k // 3) % 12 if moving and 30 <= k < 60 else 4
        pads[0][k, row : row + 2, 2:4] = 2000.0
    tactile = TactileStream(np.arange(n) / 30.0, np.arange(n, dtype=np.int64), tuple(pads),
                            SDH2_PAD_NAMES)
    return write_bag(path, Recording(start_ns=10**18, tactile=tactile))


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, object]:
    # These bags are noiseless, so their constant stretches look frozen to the health check.
    assert main([*argv, "--json", "--ignore-health"]) == 0
    return json.loads(capsys.readouterr().out)


def test_force_detect_finds_the_two_slips_with_their_direction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    out = run_json(capsys, "detect", "--bag", str(bag), "--detector", "force")
    assert out["detector"] == "force_slip_detector"
    assert out["threshold"] == 1.5  # the shipped knowledge base's value
    assert out["frames"] == 200 and out["dropped_frames"] == 0
    events = out["events"]
    assert isinstance(events, list)
    assert [(e["kind"], e["t"]) for e in events] == [("slip_up", 1.0), ("slip_down", 2.5)]
    assert events[0]["value"] == pytest.approx(3.0) and events[1]["value"] == pytest.approx(-3.0)


def test_threshold_option_overrides_the_knowledge_base(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    out = run_json(capsys, "detect", "--bag", str(bag), "--detector", "force_slip_detector",
                   "--threshold", "3.5")
    assert out["threshold"] == 3.5 and out["events"] == []


def test_no_tare_reads_the_weight_as_a_slip(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    out = run_json(capsys, "detect", "--bag", str(bag), "--detector", "force",
                   "--tare-samples", "0")
    events = out["events"]
    assert isinstance(events, list)
    assert events[0] == {"t": 0.0, "kind": "slip_up", "value": 2.0}


def test_detect_prints_a_table_of_events(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    assert main(["detect", "--bag", str(bag), "--detector", "force", "--ignore-health"]) == 0
    text = capsys.readouterr().out
    assert "force_slip_detector" in text and "200 frames" in text and "threshold 1.5" in text
    assert "2 slip events" in text
    assert "     1.000  slip_up" in text and "     2.500  slip_down" in text


def test_tactile_detect_fires_on_a_moving_blob_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    still = run_json(capsys, "detect", "--bag", str(tactile_bag(tmp_path / "s.bag",
                                                                moving=False)),
                     "--detector", "tactile")
    assert still["events"] == [] and still["signal_max"] == 0.0
    moving = run_json(capsys, "detect", "--bag", str(tactile_bag(tmp_path / "m.bag",
                                                                 moving=True)),
                      "--detector", "tactile")
    events = moving["events"]
    assert isinstance(events, list) and events
    assert all(e["kind"] == "slip" and 1.0 <= e["t"] < 2.1 for e in events)


def test_window_activates_the_detector_at_its_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    labels = Labels(np.array([0.0, 2.0]), ("carry", "place"))
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx(), labels)
    out = run_json(capsys, "detect", "--bag", str(bag), "--detector", "force",
                   "--during", "place")
    events = out["events"]
    assert isinstance(events, list)
    assert [e["kind"] for e in events] == ["slip_down"]
    assert out["window"] == {"start": 2.0, "end": None}
    assert main(["detect", "--bag", str(bag), "--detector", "force", "--during", "lift"]) == 2
    assert "no label 'lift'" in capsys.readouterr().err


def test_calibrate_reports_floor_recommendation_and_alarms(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(5)
    fx = np.concatenate([np.zeros(25), rng.uniform(-0.3, 0.3, 175)])
    fx[100] = 0.42  # the largest noise value
    bag = wrench_bag(tmp_path / "noise.bag", fx)
    out = run_json(capsys, "calibrate", "--bag", str(bag), "--detector", "force")
    floor = out["floors"][0]  # type: ignore[index]
    assert floor["floor"] == pytest.approx(0.42) and floor["at"] == pytest.approx(2.0)
    assert floor["samples"] == 175  # the 25 tare samples are not counted
    assert floor["recommended"] == pytest.approx(4.2) == round_up(0.42 * 10)
    assert floor["shipped"] == 1.5
    assert out["alarms_at_shipped"] == 0 and out["alarms_at_recommended"] == 0
    low = run_json(capsys, "calibrate", "--bag", str(bag), "--detector", "force",
                   "--margin", "0.5")
    assert low["floors"][0]["recommended"] == pytest.approx(0.63)  # type: ignore[index]


def test_calibrate_counts_alarms_at_the_shipped_threshold(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    assert main(["calibrate", "--bag", str(bag), "--detector", "force", "--ignore-health"]) == 0
    text = capsys.readouterr().out
    assert "noise floor (largest) 3 " in text
    assert "recommended threshold = floor x (1 + 9) -> 30" in text
    assert "alarms at the shipped threshold: 2; at the recommended: 0" in text


def test_unknown_detector_lists_the_valid_names(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    assert main(["detect", "--bag", str(bag), "--detector", "optical"]) == 2
    err = capsys.readouterr().err
    assert "unknown detector 'optical'" in err and "force_slip_detector" in err


def test_missing_stream_names_the_topics_of_the_bag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    assert main(["detect", "--bag", str(bag), "--detector", "tactile"]) == 2
    err = capsys.readouterr().err
    assert "/dsa_controller/tactile_data" in err
    assert "/wrench (geometry_msgs/WrenchStamped, 200 messages)" in err


def test_combined_takes_its_two_thresholds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = wrench_bag(tmp_path / "slip.bag", slipping_fx())
    assert main(["detect", "--bag", str(bag), "--detector", "combined", "--threshold", "2"]) == 2
    assert "--force-threshold" in capsys.readouterr().err


def test_missing_bag_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", "--bag", str(tmp_path / "nope.bag"), "--detector", "force"]) == 2
    assert "nope.bag: no such file or folder" in capsys.readouterr().err


def test_calibrate_combined_reports_both_thresholds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    still = tactile_bag(tmp_path / "still.bag", moving=False)
    rec = read_recording(still)
    fx = np.zeros(150)
    fx[100] = -0.8  # after the 25 tare samples: the force floor
    n = len(fx)
    force = np.zeros((n, 3))
    force[:, 0] = fx
    wrench = WrenchStream(np.arange(n) / RATE, np.arange(n, dtype=np.int64), force,
                          np.zeros((n, 3)))
    bag = write_bag(tmp_path / "both.bag", Recording(start_ns=rec.start_ns,
                                                     tactile=rec.tactile, wrench=wrench))
    out = run_json(capsys, "calibrate", "--bag", str(bag), "--detector", "combined")
    floors = {f["parameter"]: f for f in out["floors"]}  # type: ignore[attr-defined]
    assert set(floors) == {"tactile_threshold", "force_threshold"}
    assert floors["tactile_threshold"]["floor"] == 0.0  # a still blob: no flow
    assert floors["force_threshold"]["floor"] == pytest.approx(0.8)
    assert floors["force_threshold"]["recommended"] == pytest.approx(8.0)
    assert out["alarms_at_shipped"] == 0
