"""Across gaps: frames dropped on purpose from simulated slips and from the real SDH-2 recording.

The rule (tactile.py, "Dropped frames and stopped sensors (across gaps)"; docs/detectors.md,
"Across gaps"): after dropped frames or a pause the first frame after the gap is compared with
the last one before it, an event there is marked ``across_gap`` with the gap's length, and a
stop longer than ``max_gap_seconds`` is stale (the flow history restarts, as before).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from cli_runner import slipkb
from slipkb.detectors.algorithms.combined import CombinedSlipDetector, combined_trace
from slipkb.detectors.algorithms.events import SlipEvent
from slipkb.detectors.algorithms.frames import SlipOutput, SlipTrace, TactileFrame, WrenchSample
from slipkb.detectors.algorithms.params import CombinedParameters, TactileParameters
from slipkb.detectors.algorithms.registry import DETECTORS, build_detector, run_detector
from slipkb.detectors.algorithms.streams import Recording, TactileStream
from slipkb.detectors.algorithms.tactile import TactileSlipDetector, segment_gaps, tactile_trace
from slipkb.detectors.io.recordings import read_recording, write_bag
from slipkb.detectors.sim.simulator import SLIP_ACTIONS, action_segment, simulate_trial, trial_specs
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.snapshot import Snapshot

#: Burst lengths, 1 to 50 frames (the SDH-2 drops tens of frames at a time).
BURSTS = (1, 2, 3, 5, 8, 13, 20, 30, 40, 50)
PARAMS = TactileParameters()
#: A slip the detector sees with a margin when no frame is dropped: its largest slip_tactile in
#: the action is at least this many thresholds. Slips at the very edge of the threshold (1.04x)
#: are missed across a gap as often as between two frames (see test_slips_at_the_edge...).
MARGIN = 1.5


def drop(stream: TactileStream, start: int, count: int) -> TactileStream:
    """The stream without frames ``start .. start + count - 1``; seq and stamps are kept, so
    the header seq steps by ``count + 1`` there, as a publisher's dropped frames do."""
    if start < 2 or start + count >= len(stream):
        raise ValueError(f"burst {start}+{count} leaves no two frames before and one after it")
    keep = np.ones(len(stream), dtype=bool)
    keep[start : start + count] = False
    return TactileStream(
        stream.t[keep], stream.seq[keep], tuple(p[keep] for p in stream.pads), stream.pad_names
    )


@dataclasses.dataclass(frozen=True)
class SlipTrial:
    name: str
    recording: Recording
    first: int  # tactile frame of the first event inside the action, no frame dropped
    peak: float  # largest slip_tactile in the action / threshold, no frame dropped


@cache
def slip_trials() -> tuple[SlipTrial, ...]:
    """Every slip_down / slip_up trial of two seeded runs whose slip the detector sees."""
    out = []
    for spec in trial_specs(2, 0, actions=SLIP_ACTIONS):
        rec = simulate_trial(spec)
        assert rec.tactile is not None
        trace = tactile_trace(rec.tactile, PARAMS)
        start, end = action_segment(rec)
        seen = [e for e in trace.events if start <= e.t <= end]
        if not seen:
            continue
        inside = (trace.t >= start) & (trace.t <= end)
        first = int(np.searchsorted(trace.t, seen[0].t))
        out.append(
            SlipTrial(spec.name, rec, first, float(trace.value[inside].max() / PARAMS.threshold))
        )
    return tuple(out)


def clear_slips() -> list[SlipTrial]:
    trials = [s for s in slip_trials() if s.peak >= MARGIN]
    assert len(trials) >= 15  # of 24 trials: the test cannot pass on an empty set
    return trials


def placements(first: int, burst: int) -> dict[str, int]:
    """Where a burst covers the jump the detector saw at frame ``first`` (it happened between
    frames ``first - 2`` and ``first``): ending just before it, or centred on it."""
    return {"ends_at_the_slip": first - burst, "around_the_slip": first - burst // 2}


@pytest.mark.parametrize("burst", BURSTS)
def test_a_slip_inside_a_gap_raises_an_event_on_the_first_frame_after_it(burst: int) -> None:
    checked = 0
    for trial in clear_slips():
        tac = trial.recording.tactile
        assert tac is not None
        whole = tactile_trace(tac, PARAMS)
        for where, start in placements(trial.first, burst).items():
            if start < 2:
                continue  # the burst would begin before the recording's second frame
            trace = tactile_trace(drop(tac, start, burst), PARAMS)
            after = float(tac.t[start + burst])
            events = {e.t: e for e in trace.events}
            assert after in events, (trial.name, where, burst, trace.events)
            event = events[after]
            assert event.across_gap, (trial.name, where)
            assert event.gap_frames == burst
            assert event.gap_seconds == after - float(tac.t[start - 1])
            # frames before the gap are untouched: the same events there as without drops
            before = float(tac.t[start])
            assert [e for e in trace.events if e.t < before] == [
                e for e in whole.events if e.t < before
            ]
            assert trace.stats["across_gaps"] == 1 and trace.stats["stale_resets"] == 0
            assert trace.stats["dropped_frames"] == burst
            assert_stream_equals_batch(drop(tac, start, burst), trace, TactileSlipDetector(PARAMS))
            checked += 1
    assert checked >= 15


@pytest.mark.parametrize("burst", [1, 13, 50])
def test_the_combined_detector_sees_a_slip_inside_a_tactile_gap(burst: int) -> None:
    # The SDH-2 and the wrist's force sensor are separate devices: the tactile stream drops
    # frames, the wrench goes on.
    params = CombinedParameters()
    checked = 0
    for trial in clear_slips():
        rec = trial.recording
        assert rec.tactile is not None and rec.wrench is not None
        whole = combined_trace(rec.tactile, rec.wrench, params)
        low, high = action_segment(rec)
        seen = [e for e in whole.events if low <= e.t <= high]
        if not seen:
            continue  # the combined detector misses this slip without drops too
        first = int(np.searchsorted(whole.t, seen[0].t))
        start = first - burst // 2
        if start < 2:
            continue
        gapped = drop(rec.tactile, start, burst)
        trace = combined_trace(gapped, rec.wrench, params)
        det = CombinedSlipDetector(params)
        outs = [det.feed(x) for x in samples(dataclasses.replace(rec, tactile=gapped))]
        assert_outputs_equal([o for o in outs if o is not None], trace)
        after = float(rec.tactile.t[start + burst])
        at = [e for e in trace.events if e.t == after]
        assert at, (trial.name, burst, trace.events)
        assert at[0].kind == seen[0].kind
        assert at[0].across_gap and at[0].gap_frames == burst
        checked += 1
    assert checked >= 10


def test_a_pause_without_dropped_frames_is_compared_across() -> None:
    # A publisher that numbers only what it sends (or ROS 2, no seq): the gap shows in time only.
    trial = clear_slips()[0]
    tac = trial.recording.tactile
    assert tac is not None
    burst = 10
    start = trial.first - burst // 2
    gapped = drop(tac, start, burst)
    paused = dataclasses.replace(gapped, seq=np.arange(len(gapped), dtype=np.int64))
    trace = tactile_trace(paused, PARAMS)
    after = float(tac.t[start + burst])
    event = next(e for e in trace.events if e.t == after)
    assert event.across_gap and event.gap_frames == 0
    assert event.gap_seconds == after - float(tac.t[start - 1])
    assert trace.stats["pauses"] == trace.stats["across_gaps"] == 1
    assert trace.stats["dropped_frames"] == 0
    np.testing.assert_array_equal(trace.value, tactile_trace(gapped, PARAMS).value)


@pytest.mark.parametrize("burst", [20, 50])
def test_a_stop_longer_than_max_gap_seconds_is_stale_not_compared(burst: int) -> None:
    trial = clear_slips()[0]
    tac = trial.recording.tactile
    assert tac is not None
    start = trial.first - burst // 2
    gapped = drop(tac, start, burst)
    k = start  # the first frame after the gap, in the gapped stream
    dt = float(gapped.t[k] - gapped.t[k - 1])
    short = dataclasses.replace(PARAMS, max_gap_seconds=dt * 0.99)
    trace = tactile_trace(gapped, short)
    assert trace.stats["stale_resets"] == 1 and trace.stats["across_gaps"] == 0
    assert trace.stats["gaps"] == 1 and trace.stats["dropped_frames"] == burst
    # a first frame again: nothing compared across the stop, the next frame neither
    assert trace.value[k] == trace.value[k + 1] == 0.0
    assert trace.gaps is not None and not trace.gaps.across.any()
    assert not any(e.across_gap for e in trace.events)
    # within the limit the same gap is compared, and the slip is seen right after it
    assert tactile_trace(gapped, PARAMS).value[k] >= PARAMS.threshold


def test_slips_at_the_edge_of_the_threshold_are_what_a_gap_can_miss() -> None:
    # What the comparison over a gap gives up, measured rather than hidden: the net
    # displacement over the gap, where part of a jump can be undone within it (the elastomer's
    # shear relaxes after break-away). Only slips that barely cross without drops are missed.
    missed = []
    for trial in slip_trials():
        tac = trial.recording.tactile
        assert tac is not None
        for burst in BURSTS:
            for start in placements(trial.first, burst).values():
                if start < 2:
                    continue
                trace = tactile_trace(drop(tac, start, burst), PARAMS)
                if float(tac.t[start + burst]) not in {e.t for e in trace.events}:
                    missed.append(trial)
    assert all(t.peak < 1.1 for t in missed), sorted({(t.name, t.peak) for t in missed})


def real_tactile(path: Path) -> TactileStream:
    recording = read_recording(path, require=("tactile",))
    assert recording.tactile is not None
    return recording.tactile


@pytest.mark.real_data
def test_the_same_drops_on_the_real_no_slip_recording_raise_no_alarm(sdh2_bag: Path) -> None:
    tac = real_tactile(sdh2_bag)
    largest = 0.0
    runs = 0
    for burst in BURSTS:
        for start in range(2, len(tac) - burst - 1, 9):
            trace = tactile_trace(drop(tac, start, burst), PARAMS)
            assert trace.events == [], (burst, start, trace.events)
            assert trace.stats["across_gaps"] == 1 and trace.stats["stale_resets"] == 0
            largest = max(largest, float(trace.value.max()))
            runs += 1
    assert runs > 250
    # every burst's largest value stays below the threshold (docs/detectors.md gives 6.9x
    # over every burst and position; here every ninth position)
    assert PARAMS.threshold / largest > 5.0


@pytest.mark.real_data
def test_bursts_all_through_the_real_recording_raise_no_alarm(sdh2_bag: Path) -> None:
    tac = real_tactile(sdh2_bag)
    rng = np.random.default_rng(7)
    keep = np.ones(len(tac), dtype=bool)
    k = 3
    while k < len(tac) - 60:
        burst = int(rng.integers(1, 51))
        keep[k : k + burst] = False
        k += burst + int(rng.integers(3, 20))
    gapped = TactileStream(
        tac.t[keep], tac.seq[keep], tuple(p[keep] for p in tac.pads), tac.pad_names
    )
    trace = tactile_trace(gapped, PARAMS)
    assert trace.stats["across_gaps"] >= 5
    assert trace.events == []
    assert_stream_equals_batch(gapped, trace, TactileSlipDetector(PARAMS))


# --- batch == streaming with gaps ----------------------------------------------------------------


def assert_stream_equals_batch(
    tac: TactileStream, trace: SlipTrace, det: TactileSlipDetector
) -> list[SlipOutput]:
    outs = []
    for k in range(len(tac)):
        out = det.feed(TactileFrame(float(tac.t[k]), int(tac.seq[k]), [p[k] for p in tac.pads]))
        assert out is not None
        outs.append(out)
    assert_outputs_equal(outs, trace)
    for key, value in det.stats.items():
        assert trace.stats[key] == value, key
    return outs


def assert_events_equal(streamed: list[SlipEvent], batch: list[SlipEvent]) -> None:
    """Equal events; values to the last bits (the two paths sum the pads in another order)."""
    assert [dataclasses.replace(e, value=0.0) for e in streamed] == [
        dataclasses.replace(e, value=0.0) for e in batch
    ]
    np.testing.assert_allclose([e.value for e in streamed], [e.value for e in batch], rtol=1e-9)


def assert_outputs_equal(outs: list[SlipOutput], trace: SlipTrace) -> None:
    np.testing.assert_allclose([o.value for o in outs], trace.value, rtol=1e-9, atol=1e-18)
    assert [o.available for o in outs] == trace.available.tolist()
    assert_events_equal([o.event for o in outs if o.event], trace.events)
    assert trace.gaps is not None
    assert [o.across_gap for o in outs] == trace.gaps.across.tolist()
    assert [o.gap_seconds for o in outs] == trace.gaps.seconds.tolist()
    assert [o.gap_frames for o in outs] == trace.gaps.frames.tolist()


def gapped_recording(trial: SlipTrial, seed: int) -> Recording:
    """The trial with tactile bursts of 1-13 frames dropped (in a seeded order), then a pause
    (0.6 s, seq goes on) and a stop over ``max_gap_seconds`` (2.5 s). The wrench loses what falls
    inside the dropped bursts too (one link for the whole hand), so the combined detector meets
    both a wrench that goes on and one that stops with the tactile stream."""
    rec = trial.recording
    tac, wrench = rec.tactile, rec.wrench
    assert tac is not None and wrench is not None
    rng = np.random.default_rng(seed)
    keep = np.ones(len(tac), dtype=bool)
    k = 2
    for burst in rng.permutation([1, 2, 3, 5, 8, 13]).tolist():
        keep[k : k + burst] = False
        k += burst + int(rng.integers(2, 5))
    kept = np.flatnonzero(keep)
    lost = np.zeros(len(wrench), dtype=bool)
    bursts = [(a, b) for a, b in itertools.pairwise(kept.tolist()) if b - a > 1]
    for before, after in bursts[::2]:  # every other burst: the wrench goes on in the others
        lost |= (wrench.t > tac.t[before]) & (wrench.t < tac.t[after])
    pause_at, stop_at = float(tac.t[k + 4]), float(tac.t[k + 10])
    assert k + 12 < len(tac)

    def shifted(t: np.ndarray) -> np.ndarray:
        return np.asarray(t + 0.6 * (t >= pause_at) + 2.5 * (t >= stop_at))

    return Recording(
        tactile=TactileStream(
            shifted(tac.t)[keep], tac.seq[keep], tuple(p[keep] for p in tac.pads), tac.pad_names
        ),
        wrench=dataclasses.replace(
            wrench,
            t=shifted(wrench.t)[~lost],
            seq=wrench.seq[~lost],
            force=wrench.force[~lost],
            torque=wrench.torque[~lost],
        ),
        source=f"{rec.source} with gaps",
    )


def samples(rec: Recording) -> list[WrenchSample | TactileFrame]:
    """Time order, wrench before tactile at equal times (the stream contract)."""
    assert rec.tactile is not None and rec.wrench is not None
    items: list[tuple[float, int, WrenchSample | TactileFrame]] = [
        (float(t), 0, WrenchSample(float(t), int(rec.wrench.seq[i]), rec.wrench.force[i]))
        for i, t in enumerate(rec.wrench.t)
    ]
    items += [
        (
            float(t),
            1,
            TactileFrame(float(t), int(rec.tactile.seq[k]), [p[k] for p in rec.tactile.pads]),
        )
        for k, t in enumerate(rec.tactile.t)
    ]
    items.sort(key=lambda x: (x[0], x[1]))
    return [x[2] for x in items]


@pytest.fixture(scope="module")
def kb(snapshot: Snapshot) -> KnowledgeBase:
    return snapshot.kb


@pytest.mark.parametrize("name", sorted(DETECTORS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stream_equals_batch_with_gaps_for_every_registered_detector(
    name: str, seed: int, kb: KnowledgeBase
) -> None:
    trial = clear_slips()[seed * 5]
    rec = gapped_recording(trial, seed)
    assert rec.tactile is not None
    gaps = segment_gaps(rec.tactile.t, rec.tactile.seq, PARAMS.stale_after, PARAMS.max_gap_seconds)
    assert gaps.stats["across_gaps"] == 7 and gaps.stats["pauses"] == 1
    assert gaps.stats["stale_resets"] == 1
    trace = run_detector(name, rec, detector=kb.detector(name), kb=kb)
    det = build_detector(name, kb.detector(name), kb)
    outs = [o for o in (det.feed(s) for s in samples(rec)) if o is not None]
    assert len(outs) == len(trace.t)
    np.testing.assert_allclose([o.t for o in outs], trace.t)
    if trace.gaps is None:  # the force detector compares no samples: nothing is across a gap
        assert not any(o.across_gap for o in outs)
        np.testing.assert_allclose([o.value for o in outs], trace.value, rtol=1e-9, atol=1e-12)
        assert_events_equal([o.event for o in outs if o.event], trace.events)
        return
    assert_outputs_equal(outs, trace)
    assert trace.gaps.across.sum() >= gaps.stats["across_gaps"]
    if isinstance(det, TactileSlipDetector | CombinedSlipDetector):
        tactile = det if isinstance(det, TactileSlipDetector) else det.tactile
        for key, value in tactile.stats.items():
            assert trace.stats[key] == value, key


def test_gap_marks_span_the_two_frames_whose_comparison_reaches_over_the_gap() -> None:
    t = np.arange(12) / 30.0
    seq = np.arange(12, dtype=np.int64)
    seq[4:] += 2  # two frames dropped before frame 4
    seq[5:] += 1  # and one more before frame 5
    t[4:] += 2 / 30
    t[5:] += 1 / 30
    t[9:] += 3.0  # stale before frame 9
    gaps = segment_gaps(t, seq, 0.25, 2.0)
    marks = gaps.marks()
    assert np.flatnonzero(gaps.across).tolist() == [4, 5]
    assert np.flatnonzero(marks.across).tolist() == [4, 5, 6]
    assert marks.frames.tolist()[4:7] == [2, 3, 1]
    np.testing.assert_allclose(marks.seconds[4:7], [3 / 30, 5 / 30, 2 / 30])
    assert not marks.across[9] and not marks.across[10]
    assert gaps.stats["stale_resets"] == 1


def test_max_gap_seconds_comes_from_the_knowledge_base(kb: KnowledgeBase) -> None:
    for name in ("tactile_slip_detector", "combined_slip_detector"):
        assert kb.detector(name).parameters["max_gap_seconds"] == 2.0
    tactile = TactileParameters.from_detector(kb.detector("tactile_slip_detector"), kb)
    combined = CombinedParameters.from_detector(kb.detector("combined_slip_detector"), kb)
    assert tactile.max_gap_seconds == combined.tactile.max_gap_seconds == 2.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError, match="max_gap_seconds must be a finite number > 0"):
            TactileParameters(max_gap_seconds=bad)


# --- what a user reads --------------------------------------------------------------------------


def test_detect_on_a_bag_with_dropped_frames_marks_the_event(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A real bag (rosbags writes it, the CLI reads it back): the header seq of the tactile
    # messages steps over the dropped burst, as a publisher's would.
    trial = clear_slips()[0]
    tac = trial.recording.tactile
    assert tac is not None
    burst = 13
    start = trial.first - burst // 2
    gapped = drop(tac, start, burst)
    bag = write_bag(
        tmp_path / "dropped.bag", dataclasses.replace(trial.recording, tactile=gapped)
    )
    read_back = read_recording(bag, require=("tactile",))
    assert read_back.tactile is not None
    np.testing.assert_array_equal(read_back.tactile.seq, gapped.seq)
    after = float(tac.t[start + burst])
    gap = after - float(tac.t[start - 1])

    run = slipkb(capsys, "detect", "--bag", str(bag), "--detector", "tactile", "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    event = next(e for e in out["events"] if e.get("across_gap"))
    assert all(set(e) == {"t", "kind", "value"} for e in out["events"] if e is not event)
    assert event["t"] == pytest.approx(after, abs=1e-9)
    assert event["gap_frames"] == burst
    assert event["gap_seconds"] == pytest.approx(gap, abs=1e-9)
    assert out["stats"]["across_gaps"] == 1 and out["dropped_frames"] == burst

    run = slipkb(capsys, "detect", "--bag", str(bag), "--detector", "tactile")
    assert run.returncode == 0, run.stderr
    assert f"across a gap ({burst} frames dropped, {gap:.3f} s)" in run.stdout
