"""Bad input to the detectors: a SignalError/ParameterError that says what, where, what is valid."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest
from slipkb.clients.cli.detect import load_kb
from slipkb.detectors.algorithms import batch
from slipkb.detectors.algorithms.force import ForceSlipDetector, force_signal, tared_force_signal
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
    ParameterError,
    TactileParameters,
    motion_space,
)
from slipkb.detectors.algorithms.streams import JointStream, Recording, TactileStream
from slipkb.detectors.algorithms.tactile import TactileSlipDetector, slip_tactile, tactile_trace
from slipkb.detectors.io.recordings import TACTILE_TOPIC, read_recording, write_bag
from slipkb.ontology.errors import RecordingError, SignalError, SlipkbError
from slipkb.ontology.model import ConceptualSpace, Detector, Domain, Prototype
from slipkb.service.engine.snapshot import Snapshot

SHAPES = [(14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6)]


def frames(n: int = 5) -> list[np.ndarray]:
    return [np.full((n, *s), 100.0) for s in SHAPES]


def test_force_of_the_wrong_shape() -> None:
    with pytest.raises(
        SignalError, match=r"wrench force: shape \(4, 2\), expected \(n_samples, 3\)"
    ):
        force_signal(np.zeros((4, 2)))
    with pytest.raises(SignalError, match="sample 0: 2 values, expected 3"):
        ForceSlipDetector().update(0.0, [1.0, 2.0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_force_names_the_sample(bad: float) -> None:
    force = np.zeros((40, 3))
    force[31, 1] = bad
    with pytest.raises(SignalError, match=r"sample 31 has a non-finite reading .* \(axis y\)"):
        tared_force_signal(force, ForceParameters(tare_samples=25))
    force[31, 1] = 0.0
    force[3, 2] = bad  # inside the tare window
    with pytest.raises(SignalError, match=r"sample 3 .*axis z"):
        tared_force_signal(force, ForceParameters(tare_samples=25))
    det = ForceSlipDetector()
    for _ in range(3):
        det.update(0.0, [0.0, 0.0, 0.0])
    with pytest.raises(SignalError, match="sample 3 has a non-finite reading"):
        det.update(0.1, [0.0, 0.0, bad])


def test_non_finite_tactile_names_pad_frame_and_cell() -> None:
    pads = frames()
    pads[3][2, 7, 4] = np.nan
    with pytest.raises(
        SignalError, match=r"tactile pad 3 \(finger1_distal\): frame 2 .* at row 7, col 4"
    ):
        slip_tactile(pads, 4095.0, layout=TactileParameters().pads)
    det = TactileSlipDetector()
    det.update(0.0, 0, [p[0] for p in pads])
    det.update(0.03, 1, [p[1] for p in pads])
    with pytest.raises(SignalError, match=r"pad 3 \(finger1_distal\): frame 2 .*row 7, col 4"):
        det.update(0.06, 2, [p[2] for p in pads])


def test_a_pad_whose_size_changes_mid_stream() -> None:
    det = TactileSlipDetector()
    pads = frames()
    det.update(0.0, 0, [p[0] for p in pads])
    later = [p[1] for p in pads]
    later[1] = np.zeros((14, 6))
    with pytest.raises(
        SignalError,
        match=r"pad 1 \(thumb_distal\): frame 1 has shape \(14, 6\), expected \(13, 6\)",
    ):
        det.update(0.03, 1, later)


def test_a_pad_of_the_wrong_size_or_count_in_a_batch() -> None:
    pads = frames()
    pads[4] = np.zeros((5, 13, 6))
    stream = TactileStream(np.arange(5) / 30, np.arange(5), tuple(pads), ("p",) * 6)
    with pytest.raises(
        SignalError,
        match=r"pad 4 \(finger2_proximal\): array shape \(5, 13, 6\), expected \(5, 14, 6\)",
    ):
        tactile_trace(stream)
    five = TactileStream(np.arange(5) / 30, np.arange(5), tuple(frames()[:5]), ("p",) * 5)
    with pytest.raises(SignalError, match=r"has 5 pads .* the tactile sensor has 6"):
        tactile_trace(five)
    with pytest.raises(SignalError, match=r"frame 0: 5 pads, expected 6"):
        TactileSlipDetector().update(0.0, 0, [p[0] for p in frames()[:5]])


def test_time_going_backwards_is_refused() -> None:
    t = np.array([0.0, 0.033, 0.02, 0.1, 0.13])
    stream = TactileStream(t, np.arange(5), tuple(frames()), ("p",) * 6)
    with pytest.raises(SignalError, match=r"time goes backwards at frame 2"):
        tactile_trace(stream)


def test_non_finite_joint_velocities_are_named() -> None:
    space = ConceptualSpace(
        "s",
        (Domain("arm", ("a1", "a2")),),
        (
            Prototype("hold", "hold", MappingProxyType({})),
            Prototype("r", "move_arm", MappingProxyType({"a1": 1.0})),
        ),
    )
    mon = MotionMonitor(motion_space(space))
    vel = np.zeros((6, 2))
    vel[4, 1] = np.nan
    with pytest.raises(SignalError, match=r"sample 4 has non-finite values for \['a2'\]"):
        mon.classify(JointStream(np.arange(6) * 0.1, ("a1", "a2"), vel, vel))
    with pytest.raises(SignalError, match=r"non-finite velocities for \['a2'\]"):
        mon.update(0.0, [0.0, np.inf])
    with pytest.raises(SignalError, match=r"shape \(3,\), expected \(2,\)"):
        mon.update(0.0, [0.0, 0.0, 0.0])
    with pytest.raises(SignalError, match=r"shape \(6, 3\), expected \(n_samples, 2\)"):
        mon.nearest(np.zeros((6, 3)))


def detector(name: str, **params: object) -> Detector:
    """The shipped force detector's graph with ``params``."""
    return Detector(
        name=name,
        components=("wrench_sensor", "force_projection"),
        connections=(),
        output_component="force_projection",
        output_port="force_projection_out",
        output_type="signed_slip_signal",
        sensors=frozenset({"wrench_sensor"}),
        parameters=MappingProxyType(params),
    )


GOOD = {
    "threshold": 1.5,
    "direction": (1.0, 0.0, 0.0),
    "grasp_rotation": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "tare_samples": 25,
}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"threshold": None}, "parameter 'threshold' is missing"),
        ({"threshold": -1.0}, "parameter 'threshold' must be finite and > 0 N"),
        ({"threshold": "high"}, "parameter 'threshold' must be a number"),
        ({"direction": (0.0, 0.0, 0.0)}, "'direction' must be a list of 3 numbers, not all 0"),
        ({"direction": (1.0, 0.0)}, "parameter 'direction' must be a list of 3 numbers"),
        (
            {"grasp_rotation": ((2.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))},
            r"'grasp_rotation' must be a 3x3 row-major rotation matrix \(orthonormal, determinant",
        ),
        ({"grasp_rotation": (1.0, 0.0, 0.0)}, "must be a 3x3 row-major rotation matrix"),
        ({"tare_samples": -3}, "parameter 'tare_samples' must be finite and >= 0"),
        ({"tare_samples": 2.5}, "parameter 'tare_samples' must be an integer"),
    ],
)
def test_bad_parameters_name_the_detector_and_the_parameter(
    change: dict[str, object], message: str, snapshot: Snapshot
) -> None:
    params = {**GOOD, **change}
    params = {k: v for k, v in params.items() if v is not None}
    with pytest.raises(ParameterError, match=message) as info:
        ForceParameters.from_detector(detector("force_slip_detector", **params), snapshot.kb)
    assert str(info.value).startswith("detector force_slip_detector: ")
    assert isinstance(info.value, SlipkbError)


def test_bad_tactile_parameters() -> None:
    with pytest.raises(ParameterError, match="full_scale must be a finite number > 0"):
        TactileParameters(full_scale=0.0)
    with pytest.raises(ParameterError, match="pads is empty"):
        TactileParameters(pads=())
    with pytest.raises(ParameterError, match="stale_after"):
        CombinedParameters(force=ForceParameters(stale_after=-1.0))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_every_kind_of_non_finite_tactile_reading_is_refused(bad: float) -> None:
    pads = frames()
    pads[0][4, 0, 0] = bad
    with pytest.raises(SignalError, match=r"pad 0 \(thumb_proximal\): frame 4 .*row 0, col 0"):
        slip_tactile(pads, 4095.0, layout=TactileParameters().pads)
    det = TactileSlipDetector()
    for k in range(4):
        det.update(k / 30, k, [p[k] for p in pads])
    with pytest.raises(SignalError, match=r"pad 0 \(thumb_proximal\): frame 4 .*row 0, col 0"):
        det.update(4 / 30, 4, [p[4] for p in pads])


def test_empty_streams_give_empty_results_not_errors() -> None:
    from slipkb.detectors.algorithms.combined import combined_trace
    from slipkb.detectors.algorithms.force import force_trace
    from slipkb.detectors.algorithms.streams import WrenchStream

    no_frames = TactileStream(
        np.zeros(0),
        np.zeros(0, dtype=np.int64),
        tuple(np.zeros((0, *s)) for s in SHAPES),
        ("p",) * 6,
    )
    no_wrench = WrenchStream(
        np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    )
    assert tactile_trace(no_frames).value.shape == (0,)
    assert force_trace(no_wrench).events == []
    some = TactileStream(np.arange(3) / 30, np.arange(3), tuple(frames(3)), ("p",) * 6)
    trace = combined_trace(some, no_wrench)
    assert not trace.available.any() and trace.events == []


def test_a_pad_layout_mismatch_names_the_bag_and_topic(
    tmp_path: Path, sim_trial: Recording
) -> None:
    tac = sim_trial.tactile
    assert tac is not None
    four = replace(tac, pads=tac.pads[:4], pad_names=tac.pad_names[:4])
    path = write_bag(tmp_path / "four_pads.bag", replace(sim_trial, tactile=four))
    recording = read_recording(path, require=("tactile",), streams=("tactile",))
    params = batch.parameters("tactile", load_kb(None))
    with pytest.raises(RecordingError, match=rf"four_pads.bag, topic {TACTILE_TOPIC}: tactile "
                       r"stream has 4 pads .* the tactile sensor has 6"):
        batch.run("tactile", recording, params)
