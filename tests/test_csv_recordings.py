"""CSV recordings: the layout of docs/recordings.md, windows, tares, errors, bag round trips."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_runner import slipkb
from slipkb.detectors.io import csvfile
from slipkb.detectors.io.csvfile import read_csv_windows, write_csv
from slipkb.detectors.io.recordings import read_recording, read_windows
from slipkb.detectors.sources.spec import open_source
from slipkb.ontology.errors import CsvError, RecordingError
from uci_windows import SAMPLES, uci_file, uci_to_csv

DETECTORS = ("force", "tactile", "combined")


def write(path: Path, *lines: str) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def detect_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    done = slipkb(capsys, "detect", *argv, "--json")
    assert done.returncode == 0, done.stderr
    out: dict[str, Any] = json.loads(done.stdout)
    return out


def same_events(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert [e["kind"] for e in a] == [e["kind"] for e in b]
    assert [e["t"] for e in a] == pytest.approx([e["t"] for e in b], abs=1e-9)
    assert [e["value"] for e in a] == pytest.approx([e["value"] for e in b], rel=1e-12)


# --- round trips: a bag converted to CSV gives the bag's events ---------------------------------


@pytest.fixture(scope="module")
def simulated_bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``slipkb simulate --trials 1``: one bag per action, object and grasp."""
    import contextlib
    import io

    from slipkb.clients.cli import main

    out = tmp_path_factory.mktemp("bags")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["simulate", "--out", str(out), "--trials", "1", "--seed", "4"]) == 0
    return out


@pytest.mark.parametrize("action", ["slip_up", "slip_down", "move_base", "grasp"])
def test_a_simulated_bag_converted_to_csv_gives_the_same_events(
    simulated_bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], action: str
) -> None:
    bag = next(simulated_bags.glob(f"{action}__*.bag"))
    csv_path = tmp_path / "trial.csv"
    done = slipkb(capsys, "convert", "--bag", str(bag), "--out", str(csv_path))
    assert done.returncode == 0, done.stderr
    assert "tactile, wrench, joints, labels" in done.stdout
    fired = 0
    for detector in DETECTORS:
        from_bag = detect_json(capsys, "--bag", str(bag), "--detector", detector)
        from_csv = detect_json(capsys, "--csv", str(csv_path), "--detector", detector)
        assert from_csv["csv"] == str(csv_path) and "windows" not in from_csv
        assert from_bag["frames"] == from_csv["frames"] > 0
        assert from_bag["signal_max"] == pytest.approx(from_csv["signal_max"], rel=1e-12)
        same_events(from_bag["events"], from_csv["events"])
        fired += len(from_bag["events"])
    if action.startswith("slip"):
        assert fired > 0  # the comparison is not between two empty lists


def test_the_streams_read_back_exactly(sim_trial: Any, tmp_path: Path) -> None:
    path = tmp_path / "trial.csv"
    write_csv(sim_trial, path)
    back = read_recording(f"csv:{path}")
    assert back.tactile is not None and sim_trial.tactile is not None
    for ours, theirs in zip(back.tactile.pads, sim_trial.tactile.pads, strict=True):
        np.testing.assert_array_equal(ours, theirs)
    assert back.tactile.pad_names == sim_trial.tactile.pad_names
    np.testing.assert_array_equal(back.tactile.seq, sim_trial.tactile.seq)
    assert back.wrench is not None and back.joints is not None and back.labels is not None
    np.testing.assert_array_equal(back.wrench.force, sim_trial.wrench.force)
    np.testing.assert_array_equal(back.joints.velocity, sim_trial.joints.velocity)
    assert back.joints.names == sim_trial.joints.names
    assert back.labels.names == sim_trial.labels.names
    np.testing.assert_allclose(back.wrench.t, sim_trial.wrench.t - sim_trial.wrench.t.min()
                               + back.wrench.t.min(), atol=1e-12)


@pytest.mark.real_data
def test_the_real_sdh2_bag_converted_to_csv_gives_the_same_result(
    sdh2_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv_path = tmp_path / "sdh2.csv"
    assert slipkb(capsys, "convert", "--bag", str(sdh2_bag), "--out", str(csv_path)).returncode == 0
    from_bag = detect_json(capsys, "--bag", str(sdh2_bag), "--detector", "tactile")
    from_csv = detect_json(capsys, "--csv", str(csv_path), "--detector", "tactile")
    assert from_bag["frames"] == from_csv["frames"] == 286
    assert from_csv["signal_max"] == pytest.approx(from_bag["signal_max"], rel=1e-12)
    assert from_csv["dropped_frames"] == from_bag["dropped_frames"]
    same_events(from_bag["events"], from_csv["events"])
    # Events too: the same recording at a threshold low enough to fire.
    low = ("--threshold", str(from_bag["signal_max"] / 3))
    a = detect_json(capsys, "--bag", str(sdh2_bag), "--detector", "tactile", *low)
    b = detect_json(capsys, "--csv", str(csv_path), "--detector", "tactile", *low)
    assert a["events"]
    same_events(a["events"], b["events"])


def test_the_worker_replays_a_csv_as_it_replays_the_bag(sim_trial: Any, tmp_path: Path) -> None:
    from slipkb.detectors.io.recordings import write_bag

    bag = write_bag(tmp_path / "trial.bag", sim_trial)
    csv_path = tmp_path / "trial.csv"
    write_csv(read_recording(bag), csv_path)
    from_bag, from_csv = open_source(f"bag:{bag}"), open_source(f"csv:{csv_path}")
    assert from_csv.spec == f"csv:{csv_path}"
    assert from_csv.sensors == from_bag.sensors == ("tactile_sensor", "wrench_sensor")
    a, b = list(from_bag.frames(1e9)), list(from_csv.frames(1e9))
    # A CSV file carries no motion commands (docs/recordings.md); the bag gives its own.
    commands = [f for f in a if type(f).__name__ == "MotionCommand"]
    assert tuple(commands) == read_recording(bag).commands
    assert len(commands) == len(sim_trial.commands)
    a = [f for f in a if type(f).__name__ != "MotionCommand"]
    assert [type(f).__name__ for f in a] == [type(f).__name__ for f in b]
    assert [f.t for f in a] == pytest.approx([f.t for f in b], abs=1e-9)


# --- windows, missing cells, tares --------------------------------------------------------------


def windowed(tmp_path: Path) -> Path:
    """Two windows of 15 samples, a held weight of 2 N along x, a slip of +3 N in window b."""
    lines = ["window,label,t,fx,fy,fz,tx,ty,tz"]
    for name, label in (("a", "normal"), ("b", "slipping")):
        for k in range(SAMPLES):
            fx = 2.0 + (3.0 if name == "b" and k >= 10 else 0.0)
            lines.append(f"{name},{label},{k * 0.021:.3f},{fx},0,0,0,0,0")
    return write(tmp_path / "windows.csv", *lines)


def test_detect_reports_events_per_window_and_tares_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = windowed(tmp_path)
    out = detect_json(capsys, "--csv", str(path), "--detector", "force", "--tare-samples", "5")
    assert [w["name"] for w in out["windows"]] == ["a", "b"]
    assert [w["label"] for w in out["windows"]] == ["normal", "slipping"]
    assert [w["frames"] for w in out["windows"]] == [SAMPLES, SAMPLES]
    assert out["windows"][0]["events"] == []  # the 2 N weight is tared away in each window
    assert out["windows"][1]["events"] == [{"t": pytest.approx(0.21), "kind": "slip_up",
                                            "value": pytest.approx(3.0)}]
    assert out["events"] == [{"window": "b", **out["windows"][1]["events"][0]}]
    # In seconds: 0.1 s is the samples at 0, 21, ..., 84 ms: 5 of them.
    seconds = detect_json(capsys, "--csv", str(path), "--detector", "force",
                          "--tare-seconds", "0.1")
    assert [w["tare_samples"] for w in seconds["windows"]] == [5, 5]
    assert seconds["events"] == out["events"]
    # No tare: the weight itself reads as a slip in both windows.
    raw = detect_json(capsys, "--csv", str(path), "--detector", "force", "--tare-samples", "0")
    assert [e["window"] for e in raw["events"]] == ["a", "b"]


def test_a_tare_as_long_as_a_window_is_an_error_that_says_what_fits(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = windowed(tmp_path)
    done = slipkb(capsys, "detect", "--csv", str(path), "--detector", "force")  # the KB's 25
    assert done.returncode == 2
    assert "window a" in done.stderr and "25 wrench samples" in done.stderr
    assert "0 to 14 samples" in done.stderr and "Traceback" not in done.stderr
    done = slipkb(capsys, "detect", "--csv", str(path), "--detector", "force",
                  "--tare-seconds", "1")
    assert done.returncode == 2 and "covers all 15" in done.stderr


def test_an_empty_cell_means_no_sample_of_that_stream(tmp_path: Path) -> None:
    path = write(
        tmp_path / "mixed.csv",
        "t,fx,fy,fz,tx,ty,tz,tactile.p.0.0,tactile.p.0.1,j1,label",
        "0.00,1,2,3,4,5,6,,,,hold",
        "0.01,,,,,,,10,20,0.5,",
        "0.02,1,2,3,4,5,6,,,,",
        "0.03,,,,,,,11,21,0.7,slip",
    )
    (window,) = read_csv_windows(path)
    rec = window.recording
    assert window.name is None and window.label is None  # two labels: no window label
    assert rec.wrench is not None and list(rec.wrench.t) == [0.0, 0.02]
    assert rec.tactile is not None and rec.tactile.pad_names == ("p",)
    assert rec.tactile.pads[0].shape == (2, 1, 2)
    assert rec.joints is not None and rec.joints.names == ("j1",)
    np.testing.assert_allclose(rec.joints.velocity[:, 0], [10.0, 10.0])  # from positions
    assert rec.labels is not None and rec.labels.names == ("hold", "slip")
    assert list(rec.labels.t) == [0.0, pytest.approx(0.03)]


def test_one_window_file_is_one_recording_and_many_windows_are_refused_there(
    tmp_path: Path,
) -> None:
    path = windowed(tmp_path)
    assert len(read_windows(f"csv:{path}")) == 2
    with pytest.raises(RecordingError, match=r"holds 2 windows \(a, b\)"):
        read_recording(path)


# --- every parse error names file, line, column and what is valid -------------------------------

HEADER = "t,fx,fy,fz,tx,ty,tz"
BAD = [
    ("no t", ["x,fx,fy,fz,tx,ty,tz", "0,1,2,3,4,5,6"], r"line 1: no column 't'"),
    ("partial wrench header", ["t,fx,fy", "0,1,2"], r"line 1: wrench columns fx, fy without "
     r"fz, tx, ty, tz"),
    ("repeated column", ["t,fx,fx", "0,1,1"], r"line 1, column 3 \(fx\): column name 'fx' "
     r"repeated"),
    ("empty column name", ["t,,fx", "0,1,1"], r"line 1, column 2: empty column name"),
    ("bad tactile name", ["t,tactile.p.x.0", "0,1"], r"line 1, column 2 \(tactile.p.x.0\): "
     r".*tactile.<pad>.<row>.<col>"),
    ("pad not a grid", ["t,tactile.p.0.0,tactile.p.1.1", "0,1,2"], r"pad 'p' is not a full "
     r"grid: 2 x 2 cells expected, 2 missing \(tactile.p.0.1"),
    ("velocity for some joints", ["t,a,b,a.velocity", "0,1,2,3"], r"joints b have no "
     r".velocity column"),
    ("five of six", [HEADER, "0,1,2,3,4,5,6", "0.1,1,2,,4,5,6"], r"line 3, column 4 \(fz\): "
     r"empty while column 2 \(fx\) of the same wrench sample is filled"),
    ("not a number", [HEADER, "0,1,2,abc,4,5,6"], r"line 2, column 4 \(fz\): 'abc' is not a "
     r"finite number"),
    ("nan", [HEADER, "0,1,2,nan,4,5,6"], r"line 2, column 4 \(fz\): 'nan' is not a finite"),
    ("back in time", [HEADER, "1,1,2,3,4,5,6", "0.5,1,2,3,4,5,6"], r"line 3, column 1 \(t\): "
     r"t = 0.5 s goes back in time \(previous row 1 s\)"),
    ("two samples at one time", [HEADER, "0,1,2,3,4,5,6", "0,1,2,3,4,5,6"], r"line 3, "
     r"column 1 \(t\): a second wrench sample at t = 0 s"),
    ("cell count", [HEADER, "0,1,2,3"], r"line 2: 4 cells, the header has 7 columns"),
    ("window again", ["window,t,fx,fy,fz,tx,ty,tz", "a,0,1,2,3,4,5,6", "b,0,1,2,3,4,5,6",
                      "a,0.1,1,2,3,4,5,6"], r"line 4, column 1 \(window\): window 'a' appears "
     r"again after other rows \(it started on line 2\)"),
    ("empty window", ["window,t,fx,fy,fz,tx,ty,tz", ",0,1,2,3,4,5,6"], r"line 2, column 1 "
     r"\(window\): empty window"),
    ("no rows", [HEADER], r"line 2: no data rows after the header"),
]


@pytest.mark.parametrize(("lines", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_csv_is_a_located_error(tmp_path: Path, lines: list[str], message: str) -> None:
    path = write(tmp_path / "bad.csv", *lines)
    with pytest.raises(CsvError, match=message) as caught:
        read_csv_windows(path)
    assert str(caught.value).startswith(f"{path}: ")


def test_an_empty_or_binary_file_is_a_located_error(tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_bytes(b"")
    with pytest.raises(CsvError, match=r"empty.csv: the file is empty"):
        read_csv_windows(empty)
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"t,fx\n\xff\xfe\x00,1\n")
    with pytest.raises(CsvError, match=r"binary.csv: not UTF-8 text"):
        read_csv_windows(binary)
    with pytest.raises(CsvError, match=r"missing.csv: no such file"):
        read_csv_windows(tmp_path / "missing.csv")


def test_sizes_are_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(csvfile, "MAX_ROWS", 2)
    path = write(tmp_path / "long.csv", HEADER, *(f"{k},1,2,3,4,5,6" for k in range(3)))
    with pytest.raises(CsvError, match=r"line 4: more than 2 data rows"):
        read_csv_windows(path)
    monkeypatch.setattr(csvfile, "MAX_COLUMNS", 5)
    with pytest.raises(CsvError, match=r"line 1: 7 columns; at most 5"):
        read_csv_windows(path)


def test_the_cli_prints_a_csv_error_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path / "bad.csv", HEADER, "0,1,2,x,4,5,6")
    done = slipkb(capsys, "detect", "--csv", str(path), "--detector", "force")
    assert done.returncode == 2
    assert "bad.csv: line 2, column 4 (fz): 'x' is not a finite number" in done.stderr
    assert "Traceback" not in done.stderr


# --- evaluate over CSV windows ------------------------------------------------------------------


def test_evaluate_takes_csv_windows_as_trials(
    simulated_bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows: list[str] = []
    header = ""
    for i, bag in enumerate(sorted(simulated_bags.glob("*__paper_cup__two_finger__00.bag"))):
        single = tmp_path / f"{i}.csv"
        write_csv(read_recording(bag), single)
        lines = single.read_text().splitlines()
        header = "window," + lines[0]
        rows += [f"{bag.stem},{line}" for line in lines[1:]]
    path = write(tmp_path / "trials.csv", header, *rows)
    done = slipkb(capsys, "evaluate", "--csv", str(path), "--out", str(tmp_path / "ev"),
                  "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "7 recorded trials" in done.stdout
    assert "move base                        0/1       1/1" in done.stdout


# --- the UCI windows (real wrench data, labelled per window) ------------------------------------


@pytest.mark.real_data
@pytest.mark.parametrize("name", ["lp1.data", "lp4.data"])
def test_uci_windows_as_csv_run_through_detect(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / f"{name}.csv"
    labels = uci_to_csv(uci_file(name), path)
    assert len(labels) == {"lp1.data": 88, "lp4.data": 117}[name]
    out = detect_json(capsys, "--csv", str(path), "--detector", "force", "--tare-samples", "3")
    assert [w["name"] for w in out["windows"]] == list(labels)
    assert [w["label"] for w in out["windows"]] == list(labels.values())
    assert {w["frames"] for w in out["windows"]} == {SAMPLES}
    assert {w["tare_samples"] for w in out["windows"]} == {3}
    # Every event is inside its window's 15 samples (time restarts per window).
    assert all(0.0 <= e["t"] <= (SAMPLES - 1) * 0.021 + 1e-9 for e in out["events"])
    fired = {e["window"] for e in out["events"]}
    assert fired and fired != set(labels)


def test_velocities_without_positions_round_trip(tmp_path: Path) -> None:
    path = write(tmp_path / "vel.csv", "t,a.velocity,b.velocity", "0,1,2", "0.1,3,4")
    rec = read_recording(path)
    assert rec.joints is not None and np.isnan(rec.joints.position).all()
    out = tmp_path / "again.csv"
    write_csv(rec, out)
    assert out.read_text().splitlines()[0] == "t,a.velocity,b.velocity"
    again = read_recording(out)
    assert again.joints is not None
    np.testing.assert_array_equal(again.joints.velocity, rec.joints.velocity)


def test_an_unknown_label_names_its_line(tmp_path: Path) -> None:
    from slipkb.ontology.errors import LabelError

    path = write(tmp_path / "l.csv", "t,fx,fy,fz,tx,ty,tz,label", "0,1,2,3,4,5,6,hold",
                 "0.1,1,2,3,4,5,6,slipp")
    with pytest.raises(LabelError, match=r"l.csv: line 3, column 8 \(label\): label 'slipp'"):
        read_csv_windows(path, known_actions=("hold", "slip_up"))


@pytest.mark.real_data
def test_the_real_baxter_bag_converted_to_csv_gives_the_same_events(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv_path = tmp_path / "baxter.csv"
    done = slipkb(capsys, "convert", "--bag", str(baxter_bag), "--out", str(csv_path))
    assert done.returncode == 0 and "(wrench, joints, labels)" in done.stdout
    from_bag = detect_json(capsys, "--bag", str(baxter_bag), "--detector", "force")
    from_csv = detect_json(capsys, "--csv", str(csv_path), "--detector", "force")
    assert from_bag["frames"] == from_csv["frames"] == 2841
    assert len(from_bag["events"]) == 85  # the 1.5 N threshold under this sensor's noise
    same_events(from_bag["events"], from_csv["events"])
