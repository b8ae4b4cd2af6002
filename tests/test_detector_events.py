"""Slip events: rising edges, hold-off, signed kinds; the stream gate equals the batch rule."""

from __future__ import annotations

import dataclasses

import numpy as np
from slipkb.detectors.algorithms.events import (
    EventGate,
    events_from_states,
    signed_states,
    state_of,
    unsigned_states,
)


def run_gate(t: np.ndarray, value: np.ndarray, threshold: float, signed: bool, hold: float):
    gate = EventGate(hold)
    out = []
    for ti, v in zip(t.tolist(), value.tolist(), strict=True):
        event = gate.update(ti, state_of(v, threshold, signed), v)
        if event:
            out.append(event)
    return out


def test_one_slip_is_one_event_and_the_hold_off_swallows_a_dip() -> None:
    t = np.arange(12) * 0.1
    value = np.array([0, 2, 3, 0.5, 2, 2, 0, 0, 0, 2, 0, 0], dtype=float)
    states = unsigned_states(value, 1.0)
    events = events_from_states(t, states, value, hold_off=0.25)
    # edges at 0.1, 0.4 (0.3 s later: kept), 0.9; with hold-off 0.35 the 0.4 edge is swallowed
    assert [(round(e.t, 3), e.kind, e.value) for e in events] == [
        (0.1, "slip", 2.0),
        (0.4, "slip", 2.0),
        (0.9, "slip", 2.0),
    ]
    assert [round(e.t, 3) for e in events_from_states(t, states, value, 0.35)] == [0.1, 0.9]
    assert run_gate(t, value, 1.0, False, 0.35) == events_from_states(t, states, value, 0.35)


def test_signed_kinds_positive_is_up() -> None:
    t = np.arange(8) * 0.5
    value = np.array([0, 2, 2, -2, -2, 0, 1.5, -1.5])
    states = signed_states(value, 1.5)
    events = events_from_states(t, states, value, hold_off=0.25)
    assert [e.kind for e in events] == ["slip_up", "slip_down", "slip_up", "slip_down"]
    assert run_gate(t, value, 1.5, True, 0.25) == events
    assert events[0].to_json() == {"t": 0.5, "kind": "slip_up", "value": 2.0}
    across = dataclasses.replace(events[0], across_gap=True, gap_seconds=0.4, gap_frames=11)
    assert across.to_json() == {
        "t": 0.5,
        "kind": "slip_up",
        "value": 2.0,
        "across_gap": True,
        "gap_seconds": 0.4,
        "gap_frames": 11,
    }


def test_random_signals_gate_equals_batch() -> None:
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.01, 0.05, 500))
    value = rng.normal(0, 1.5, 500)
    for signed in (False, True):
        states = signed_states(value, 1.0) if signed else unsigned_states(value, 1.0)
        assert run_gate(t, value, 1.0, signed, 0.1) == events_from_states(t, states, value, 0.1)
