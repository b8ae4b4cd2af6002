"""The detector registry: names, the protocol, and a contract every registered detector keeps."""

from __future__ import annotations

import numpy as np
import pytest
from slipkb.detectors.algorithms import batch, registry
from slipkb.detectors.algorithms.frames import SlipOutput, TactileFrame, WrenchSample
from slipkb.detectors.algorithms.params import CombinedParameters
from slipkb.detectors.algorithms.registry import (
    DETECTORS,
    SlipDetector,
    build_detector,
    resolve_detector_name,
    run_detector,
)
from slipkb.detectors.algorithms.streams import Recording, TactileStream, WrenchStream
from slipkb.ontology.errors import ParameterError, RecordingError, UnknownNameError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.snapshot import Snapshot

SHAPES = [(14, 6), (13, 6), (14, 6), (13, 6), (14, 6), (13, 6)]


@pytest.fixture(scope="module")
def kb(snapshot: Snapshot) -> KnowledgeBase:
    return snapshot.kb


def recording(seed: int = 0) -> Recording:
    """3 s: 30 Hz tactile with a patch sliding during 1-1.5 s, 50 Hz wrench pushed +-3 N."""
    rng = np.random.default_rng(seed)
    t_tac = np.arange(0.0, 3.0, 1 / 30) + rng.uniform(0, 0.003, 90)
    pads = [rng.integers(0, 30, (len(t_tac), *s)).astype(float) for s in SHAPES]
    for k, tk in enumerate(t_tac):
        row = 2 + (k % 8) if 1.0 <= tk < 1.5 else 2
        pads[2][k, row : row + 3, 1:4] += 2500.0
    t_w = np.arange(0.0, 3.0, 1 / 50)
    force = rng.normal(0, 0.1, (len(t_w), 3)) + np.array([0.0, 0.0, -5.0])
    force[(t_w >= 1.0) & (t_w < 1.3), 0] += 3.0
    force[(t_w >= 1.3) & (t_w < 1.5), 0] -= 3.0
    return Recording(
        tactile=TactileStream(
            t_tac, np.arange(len(t_tac)), tuple(pads), tuple(f"p{i}" for i in range(6))
        ),
        wrench=WrenchStream(t_w, np.arange(len(t_w)), force, np.zeros_like(force)),
        source="synthetic",
    )


def samples(rec: Recording) -> list[WrenchSample | TactileFrame]:
    assert rec.tactile is not None and rec.wrench is not None
    items: list[tuple[float, int, WrenchSample | TactileFrame]] = [
        (float(t), 0, WrenchSample(float(t), i, rec.wrench.force[i]))
        for i, t in enumerate(rec.wrench.t)
    ]
    items += [
        (float(t), 1, TactileFrame(float(t), k, [p[k] for p in rec.tactile.pads]))
        for k, t in enumerate(rec.tactile.t)
    ]
    items.sort(key=lambda x: (x[0], x[1]))
    return [x[2] for x in items]


def test_every_detector_of_the_knowledge_base_is_registered(kb: KnowledgeBase) -> None:
    assert {d.name for d in kb.detectors} == set(DETECTORS)


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_built_from_the_knowledge_base_it_keeps_the_protocol(name: str, kb: KnowledgeBase) -> None:
    spec = DETECTORS[name]
    det = build_detector(name, kb.detector(name), kb)
    assert isinstance(det, SlipDetector)
    assert det.name == spec.name == name
    assert det.output_type == spec.output_type == kb.detector(name).output_type
    params = spec.parameters(kb.detector(name), kb)
    assert params == spec.parameters(kb.detector(name), kb)  # frozen, reproducible


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_stream_equals_batch_for_every_registered_detector(name: str, kb: KnowledgeBase) -> None:
    rec = recording()
    trace = run_detector(name, rec, detector=kb.detector(name), kb=kb)
    det = build_detector(name, kb.detector(name), kb)
    outs = [o for o in (det.feed(s) for s in samples(rec)) if o is not None]
    assert all(isinstance(o, SlipOutput) for o in outs)
    assert len(outs) == len(trace.t)
    np.testing.assert_allclose([o.t for o in outs], trace.t)
    np.testing.assert_allclose([o.value for o in outs], trace.value, rtol=1e-9, atol=1e-12)
    assert [o.available for o in outs] == trace.available.tolist()
    assert [o.event for o in outs if o.event] == trace.events
    assert trace.events, "the synthetic slip must be seen"
    det.reset()
    again = [o for o in (det.feed(s) for s in samples(rec)) if o is not None]
    assert [o.value for o in again] == [o.value for o in outs]


def test_events_carry_the_kind_of_their_detector(kb: KnowledgeBase) -> None:
    rec = recording()
    kinds = {
        name: {e.kind for e in run_detector(name, rec, detector=kb.detector(name), kb=kb).events}
        for name in DETECTORS
    }
    assert kinds["tactile_slip_detector"] == {"slip"}
    assert kinds["force_slip_detector"] <= {"slip_up", "slip_down"}
    assert kinds["combined_slip_detector"] == {"slip_up", "slip_down"}


def test_names_and_aliases() -> None:
    assert resolve_detector_name("force") == "force_slip_detector"
    assert resolve_detector_name("tactile") == "tactile_slip_detector"
    assert resolve_detector_name("combined") == "combined_slip_detector"
    assert resolve_detector_name("combined_slip_detector") == "combined_slip_detector"
    with pytest.raises(UnknownNameError) as info:
        resolve_detector_name("vision")
    message = str(info.value)
    assert "unknown detector 'vision'" in message
    for valid in [*DETECTORS, "force", "tactile", "combined"]:
        assert valid in message


def test_defaults_without_a_knowledge_base() -> None:
    for name in DETECTORS:
        assert isinstance(build_detector(name), SlipDetector)


def test_a_missing_stream_and_a_mismatched_detector(kb: KnowledgeBase) -> None:
    rec = recording()
    no_wrench = Recording(tactile=rec.tactile, source="bag.bag")
    with pytest.raises(RecordingError, match=r"bag.bag: no wrench stream .*combined_slip_detector"):
        run_detector("combined", no_wrench)
    with pytest.raises(ParameterError, match="force_slip_detector given to the tactile"):
        build_detector("tactile", kb.detector("force_slip_detector"), kb)
    with pytest.raises(ParameterError, match="parameters need the knowledge base"):
        build_detector("tactile", kb.detector("tactile_slip_detector"))


def test_threshold_override(kb: KnowledgeBase) -> None:
    rec = recording()
    low = run_detector("tactile", rec, threshold=1e-9)
    high = run_detector("tactile", rec, threshold=1e3)
    assert len(low.events) > len(high.events) == 0
    combined = run_detector("combined", rec, threshold=1e3)
    assert combined.events == []


def test_thresholds_are_replaced_by_one_function() -> None:
    assert batch.with_thresholds is registry.with_thresholds
    base = CombinedParameters()
    forced = registry.with_thresholds(base, force=2.5)
    assert forced.force.threshold == 2.5 and forced.tactile == base.tactile
    tactile = registry.with_thresholds(base, tactile=0.02)
    assert tactile.tactile.threshold == 0.02 and tactile.force == base.force


def test_run_detector_threshold_of_the_combined_detector_is_the_tactile_one(
    sim_trial: Recording,
) -> None:
    silent = registry.run_detector("combined", sim_trial, threshold=1e3)
    assert not silent.events
    default = registry.run_detector("combined", sim_trial)
    np.testing.assert_array_equal(silent.signals["force"], default.signals["force"])
