"""Threshold calibration: the noise floor of a no-slip recording and the recommended threshold.

``slipkb calibrate``'s output is in ``test_cli_detect.py``; on the real recordings in
``test_real_recordings.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from slipkb.detectors.algorithms.params import ForceParameters
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.calibration.thresholds import calibrate, round_up
from slipkb.detectors.io.recordings import read_recording, write_bag
from slipkb.ontology.errors import RecordingError


@pytest.mark.parametrize("value", [0.42, 1.0, 1.2, 9.83e-5, 123.4, 0.001])
def test_round_up_never_rounds_down(value: float) -> None:
    rounded = round_up(value)
    assert rounded >= value
    assert rounded <= value * 1.1 + 1e-12


def test_calibrate_names_the_bag_when_the_tare_outlasts_the_recording(
    tmp_path: Path, sim_trial: Recording
) -> None:
    path = write_bag(tmp_path / "short_wrench.bag", sim_trial)
    recording = read_recording(path, require=("wrench",), streams=("wrench",))
    assert recording.wrench is not None
    too_long = ForceParameters(tare_samples=len(recording.wrench) + 1)
    with pytest.raises(RecordingError, match=r"short_wrench.bag: no slip_force values"):
        calibrate("force", recording, too_long)
