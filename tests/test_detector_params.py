"""Detector parameters as the ontology states them, and the paper's defaults without one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from slipkb.detectors.algorithms.params import (
    IDENTITY,
    CombinedParameters,
    ForceParameters,
    TactileParameters,
    defaults,
)
from slipkb.detectors.io import bagtypes
from slipkb.detectors.sim import simulator
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.snapshot import Snapshot


@pytest.fixture(scope="module")
def kb(snapshot: Snapshot) -> KnowledgeBase:
    return snapshot.kb


def test_defaults_are_the_paper_values() -> None:
    params = defaults()
    assert params.force.threshold == 1.5
    assert params.force.direction == (1.0, 0.0, 0.0)
    assert params.force.grasp_rotation == IDENTITY
    assert params.tactile.full_scale == 4095.0
    assert [(p.name, p.rows, p.cols) for p in params.tactile.pads] == [
        ("thumb_proximal", 14, 6),
        ("thumb_distal", 13, 6),
        ("finger1_proximal", 14, 6),
        ("finger1_distal", 13, 6),
        ("finger2_proximal", 14, 6),
        ("finger2_distal", 13, 6),
    ]


def test_the_shipped_knowledge_base_feeds_every_detector(kb: KnowledgeBase) -> None:
    force = ForceParameters.from_detector(kb.detector("force_slip_detector"), kb)
    assert force.threshold == 1.5 and force.direction == (1.0, 0.0, 0.0)
    assert force.tare_samples == kb.detector("force_slip_detector").parameters["tare_samples"]
    tactile = TactileParameters.from_detector(kb.detector("tactile_slip_detector"), kb)
    sensor_pads = sorted(kb.sensor("tactile_sensor").pads, key=lambda p: p.index)
    assert [(p.name, p.rows, p.cols) for p in tactile.pads] == [
        (p.name, p.rows, p.cols) for p in sensor_pads
    ]
    assert tactile.threshold == kb.detector("tactile_slip_detector").parameters["threshold"]
    combined = CombinedParameters.from_detector(kb.detector("combined_slip_detector"), kb)
    cparams = kb.detector("combined_slip_detector").parameters
    assert combined.force.threshold == cparams["force_threshold"]
    assert combined.tactile.threshold == cparams["tactile_threshold"]
    assert combined.tactile.pads == tactile.pads


def test_the_sensor_frame_axis_is_r_transpose_d() -> None:
    rz = ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    params = ForceParameters(grasp_rotation=rz)
    np.testing.assert_allclose(params.axis, np.asarray(rz).T @ np.array([1.0, 0.0, 0.0]))


def test_optional_stale_after_and_hold_off_are_read(kb: KnowledgeBase) -> None:
    detector = kb.detector("force_slip_detector")
    extended = dataclasses.replace(
        detector, parameters={**detector.parameters, "stale_after": 0.5, "hold_off": 1.0}
    )
    params = ForceParameters.from_detector(extended, kb)
    assert (params.stale_after, params.hold_off) == (0.5, 1.0)


def test_the_sdh2_pad_layout_has_one_source() -> None:
    layout = TactileParameters().pads
    assert bagtypes.SDH2_PAD_NAMES == tuple(p.name for p in layout) == simulator.PAD_NAMES
    assert tuple(p.shape for p in layout) == simulator.PAD_SHAPES
