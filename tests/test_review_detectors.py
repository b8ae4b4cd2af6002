"""Regressions found in the review of the detector side (bad input a user meets, one source)."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from slipkb.clients.cli import main
from slipkb.clients.cli.detect import load_kb
from slipkb.detectors.algorithms import batch, registry
from slipkb.detectors.algorithms.params import CombinedParameters, TactileParameters
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.io import bagtypes
from slipkb.detectors.io.recordings import TACTILE_TOPIC, WRENCH_TOPIC, read_recording, write_bag
from slipkb.detectors.sim import simulator
from slipkb.detectors.sim.simulator import simulate_trial, trial_specs
from slipkb.ontology.errors import RecordingError


@pytest.fixture(scope="module")
def trial() -> Recording:
    return simulate_trial(trial_specs(1, 0)[0])


@pytest.mark.parametrize("stream, topic, bad", [("tactile", TACTILE_TOPIC, np.nan),
                                                ("wrench", WRENCH_TOPIC, np.inf)])
def test_write_bag_names_a_non_finite_time(
    tmp_path: Path, trial: Recording, stream: str, topic: str, bad: float
) -> None:
    s = getattr(trial, stream)
    t = s.t.copy()
    t[5] = bad
    broken = replace(trial, **{stream: replace(s, t=t)})
    target = tmp_path / "broken.bag"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no numpy "invalid value in cast"
        with pytest.raises(RecordingError, match=rf"topic {topic}, message 5: sample time t = "
                           rf"{bad} is not a finite"):
            write_bag(target, broken)
    assert not target.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv",
    [
        # (a source that fails at once, so that without the check the call ends, not hangs)
        ["worker", "--robot", "r", "--service", "http://127.0.0.1:9", "--source",
         "bag:/nonexistent/none.bag", "--fast", "--duration", "nan"],
        ["worker", "--robot", "r", "--service", "http://127.0.0.1:9", "--source", "sim:hold",
         "--duration", "-1"],
        ["demo", "--timeout", "nan"],
    ],
)
def test_run_lengths_must_be_finite_positive_seconds(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    # NaN never compares greater: a NaN duration or timeout would run without end.
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "expected a finite number of seconds > 0" in capsys.readouterr().err


def test_a_pad_layout_mismatch_names_the_bag_and_topic(tmp_path: Path, trial: Recording) -> None:
    tac = trial.tactile
    assert tac is not None
    four = replace(tac, pads=tac.pads[:4], pad_names=tac.pad_names[:4])
    path = write_bag(tmp_path / "four_pads.bag", replace(trial, tactile=four))
    recording = read_recording(path, require=("tactile",), streams=("tactile",))
    params = batch.parameters("tactile", load_kb(None))
    with pytest.raises(RecordingError, match=rf"four_pads.bag, topic {TACTILE_TOPIC}: tactile "
                       r"stream has 4 pads .* the tactile sensor has 6"):
        batch.run("tactile", recording, params)


def test_thresholds_are_replaced_by_one_function() -> None:
    assert batch.with_thresholds is registry.with_thresholds
    base = CombinedParameters()
    forced = registry.with_thresholds(base, force=2.5)
    assert forced.force.threshold == 2.5 and forced.tactile == base.tactile
    tactile = registry.with_thresholds(base, tactile=0.02)
    assert tactile.tactile.threshold == 0.02 and tactile.force == base.force


def test_run_detector_threshold_of_the_combined_detector_is_the_tactile_one(
    trial: Recording,
) -> None:
    silent = registry.run_detector("combined", trial, threshold=1e3)
    assert not silent.events
    default = registry.run_detector("combined", trial)
    np.testing.assert_array_equal(silent.signals["force"], default.signals["force"])


def test_the_sdh2_pad_layout_has_one_source() -> None:
    layout = TactileParameters().pads
    assert bagtypes.SDH2_PAD_NAMES == tuple(p.name for p in layout) == simulator.PAD_NAMES
    assert tuple(p.shape for p in layout) == simulator.PAD_SHAPES


def test_calibrate_names_the_bag_when_the_tare_outlasts_the_recording(
    tmp_path: Path, trial: Recording
) -> None:
    from slipkb.detectors.algorithms.params import ForceParameters
    from slipkb.detectors.calibration.thresholds import calibrate

    path = write_bag(tmp_path / "short_wrench.bag", trial)
    recording = read_recording(path, require=("wrench",), streams=("wrench",))
    assert recording.wrench is not None
    too_long = ForceParameters(tare_samples=len(recording.wrench) + 1)
    with pytest.raises(RecordingError, match=r"short_wrench.bag: no slip_force values"):
        calibrate("force", recording, too_long)
