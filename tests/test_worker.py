"""The worker runtime without a network: lifecycle, changes only, decisions between steps."""

from __future__ import annotations

import itertools
import json

import pytest
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import RecordingSource, open_source
from slipkb.ontology.algorithms import controller_parameters, detector_parameters
from slipkb.ontology.errors import WorkerError
from slipkb.ontology.protocol import (
    Ack,
    ControllerAction,
    DecisionMessage,
    MotionChange,
    Selected,
    SensorsChange,
    SlipMessage,
)
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.messages import DecisionMessages
from slipkb.service.fleet.robots import RobotRecord


def decision(snapshot, seq, motion, task, sensors=None, activate=None) -> DecisionMessage:
    """A decision for this context (built from the real engine) asking to activate
    ``activate`` (default: its detector and controller, what a fresh worker needs)."""
    kb = snapshot.kb
    d = snapshot.decide(motion, task, sensors)
    return DecisionMessage(
        decision_seq=seq,
        motion=motion,
        task=task,
        sensors=sorted(d.sensors),
        detector=Selected(name=d.detector, parameters=dict(kb.detector(d.detector).parameters))
        if d.detector
        else None,
        controller=Selected(
            name=d.controller, parameters=dict(kb.controller(d.controller).parameters)
        )
        if d.controller
        else None,
        activate=[n for n in (d.detector, d.controller) if n] if activate is None else activate,
        deactivate=[],
        strategy=d.strategy,
        kb_hash=d.kb_hash,
        reason=d.explanation.summary,
    )


class Service:
    """The service's side without a network: its own decision messages and worker session,
    so ``activate``/``deactivate`` are the hub's (computed from what was sent and acked)."""

    def __init__(self, snapshot) -> None:
        self.snapshot = snapshot
        self.messages = DecisionMessages(snapshot.kb)
        self.robot = RobotRecord("r1", session=WorkerSession("r1", 1))

    def decision(self, seq, motion, task, sensors=None) -> DecisionMessage:
        self.robot.decision_seq = seq
        encoded = self.messages.encoded(self.robot, self.snapshot.decide(motion, task, sensors))
        session = self.robot.session
        session.send(encoded, None)
        while not session.outbox.empty():  # the connection's sender would take it
            session.outbox.get_nowait()
        return encoded.message

    def receive(self, messages) -> None:
        for message in messages:
            if isinstance(message, Ack):
                self.robot.acked = self.robot.session.acknowledge(message, self.robot.acked)


def make(snapshot, spec="sim:carry", **kw) -> Worker:
    worker = Worker("r1", open_source(spec, kb=snapshot.kb), snapshot.kb, **kw)
    worker.setup()
    return worker


def closed_loop(worker: Worker, snapshot, task: str, steps: int) -> list:
    """Answer every change like the service would (the engine's decision); returns messages."""
    service = Service(snapshot)
    sent, seq, motion, sensors = [], 0, None, None
    for _ in range(steps):
        if worker.done:
            break
        worker.step()
        out = worker.drain()
        service.receive(out)
        for message in out:
            sent.append(message)
            if isinstance(message, MotionChange | SensorsChange):
                motion = message.motion if isinstance(message, MotionChange) else motion
                sensors = message.sensors if isinstance(message, SensorsChange) else sensors
                seq += 1
                worker.push(service.decision(seq, motion, task, sensors))
    return sent


# --- lifecycle ----------------------------------------------------------------------------------


def test_lifecycle(snapshot):
    worker = Worker("r1", open_source("sim:carry", kb=snapshot.kb), snapshot.kb)
    with pytest.raises(WorkerError, match="setup"):
        worker.step()
    worker.setup()
    with pytest.raises(WorkerError, match="ready"):
        worker.setup()
    hello = worker.hello()
    assert hello.active is None
    assert hello.sensors == ["tactile_sensor", "wrench_sensor"]
    worker.step()
    assert worker.t == pytest.approx(0.01)
    worker.activate("force_slip_detector")
    assert worker.detector_name == "force_slip_detector"
    worker.deactivate("tactile_slip_detector")  # not the active one: nothing happens
    assert worker.detector_name == "force_slip_detector"
    worker.deactivate()
    assert worker.detector is None
    worker.shutdown()
    assert worker.done
    with pytest.raises(WorkerError):
        worker.step()


def test_unknown_source_spec_says_what_is_valid(snapshot):
    with pytest.raises(WorkerError, match=r"SCHEME:ARGUMENT with scheme bag or csv or sim"):
        open_source("camera:front", kb=snapshot.kb)


def test_a_decision_naming_an_unknown_detector_is_refused(snapshot):
    worker = make(snapshot)
    with pytest.raises(WorkerError, match="known: combined_slip_detector"):
        worker.activate("vision_slip_detector")


# --- motion: only changes -----------------------------------------------------------------------


def test_only_motion_context_changes_are_sent(snapshot):
    worker = make(snapshot)
    sent = []
    for _ in range(900):  # 9 s: grasp, lift, hold, drive, drive back, stop, drive ...
        worker.step()
        sent += worker.drain()
    changes = [m for m in sent if isinstance(m, MotionChange)]
    # A message when the context, who set it or its command's state changes; never twice the
    # same (the world's commands bring "pending", "confirmed", "ended" of the same motion).
    keys = [(m.motion, m.source, m.command.state if m.command else None) for m in changes]
    assert all(a != b for a, b in itertools.pairwise(keys))
    motions = [motion for motion, _ in itertools.groupby(m.motion for m in changes)]
    assert motions[:5] == ["hold", "grasp", "move_arm", "hold", "move_base"]
    assert len(keys) < 24  # 450 joint-state samples, a handful of changes
    assert worker.motion == motions[-1]


# --- decisions ----------------------------------------------------------------------------------


def test_decisions_are_applied_between_steps_and_acknowledged(snapshot):
    worker = make(snapshot)
    worker.step()
    worker.drain()
    worker.push(decision(snapshot, 1, "hold", "carry"))
    assert worker.detector_name is None  # queued, not applied
    assert worker.drain() == []
    worker.step()
    expected = snapshot.decide("hold", "carry")
    assert worker.detector_name == expected.detector
    assert worker.controller_name == expected.controller
    acks = [m for m in worker.drain() if isinstance(m, Ack)]
    kb = snapshot.kb
    # What runs, with the parameters as the wire carries them, so the hub's view is exact.
    assert [a.model_dump(mode="json") for a in acks] == [
        {
            "type": "ack",
            "decision_seq": 1,
            "detector": expected.detector,
            "controller": expected.controller,
            "detector_parameters": json.loads(
                json.dumps(detector_parameters(kb.detector(expected.detector), kb))
            ),
            "controller_parameters": json.loads(
                json.dumps(controller_parameters(kb.controller(expected.controller)))
            ),
        }
    ]
    hello = worker.hello()
    assert hello.active is not None
    assert (hello.active.decision_seq, hello.active.detector) == (1, expected.detector)


def test_an_active_detector_is_not_activated_again(snapshot):
    worker = make(snapshot)
    service = Service(snapshot)
    first = snapshot.decide("hold", "carry").detector
    other = snapshot.decide("move_base", "carry").detector
    assert first != other
    # Same detector for hold/carry and grasp/carry (the paper's ranks): kept, not re-activated.
    same = snapshot.decide("grasp", "carry").detector
    assert same == first
    for seq, motion in enumerate(["hold", "grasp", "move_base", "hold"], start=1):
        worker.push(service.decision(seq, motion, "carry"))
        worker.step()
        service.receive(worker.drain())
    assert worker.activations == {first: 2, other: 1}
    assert worker.decision_seq == 4


def test_an_older_decision_is_ignored_and_not_acknowledged(snapshot):
    worker = make(snapshot)
    worker.push(decision(snapshot, 5, "move_base", "carry"))
    worker.push(decision(snapshot, 3, "hold", "hand_over"))
    worker.step()
    assert worker.decision_seq == 5
    assert worker.detector_name == snapshot.decide("move_base", "carry").detector
    assert [m.decision_seq for m in worker.drain() if isinstance(m, Ack)] == [5]


def test_a_decision_the_worker_cannot_run_keeps_what_runs_and_says_so(snapshot):
    worker = make(snapshot)
    worker.push(decision(snapshot, 1, "hold", "carry"))
    worker.step()
    running = worker.detector_name
    bad = decision(snapshot, 2, "move_base", "carry")
    assert bad.detector is not None and bad.detector.name != running
    broken = bad.model_copy(
        update={"detector": bad.detector.model_copy(update={"parameters": {"threshold": "high"}})}
    )
    worker.drain()
    worker.push(broken)
    worker.step()
    assert worker.detector_name == running
    acks = [m for m in worker.drain() if isinstance(m, Ack)]
    assert [(a.decision_seq, a.detector) for a in acks] == [(2, running)]
    assert any("cannot apply decision #2" in e.text for e in worker.timeline)


# --- the closed loop ----------------------------------------------------------------------------


def test_the_selected_controller_keeps_the_object_that_a_fixed_grip_drops(snapshot):
    alone = make(snapshot)  # no service: the grasp's initial grip only
    while not alone.done:
        alone.step()
    assert alone.source.world.state.outcome == "dropped"

    worker = make(snapshot)
    sent = closed_loop(worker, snapshot, "carry", 3000)
    world = worker.source.world
    assert world.state.outcome == "held"
    assert world.state.slips, "the bumps made it slip"
    slips = [m for m in sent if isinstance(m, SlipMessage)]
    actions = [m for m in sent if isinstance(m, ControllerAction)]
    assert slips and slips[0].detector == "tactile_slip_detector"
    assert any(a.action == "tighten" for a in actions)
    assert worker.grip > 0.3


def test_hand_over_releases_when_the_person_pulls(snapshot):
    worker = make(snapshot, "sim:hand_over")
    world = worker.source.world
    service = Service(snapshot)
    task = "pick"
    seq, motion = 0, None
    for _ in range(2000):
        if worker.done:
            break
        worker.step()
        out = worker.drain()
        service.receive(out)
        for message in out:
            if isinstance(message, MotionChange):
                motion = message.motion
                seq += 1
                worker.push(service.decision(seq, motion, task))
        if world.waiting_for and motion == "hold":  # a planner: next task when still
            task = world.waiting_for
            seq += 1
            worker.push(service.decision(seq, motion, task))
    assert world.state.outcome == "handed_over"
    assert worker.controller_name == "hand_over_controller"
    assert any(e.kind == "action" and e.data["action"] == "release" for e in worker.timeline)


# --- sensors ------------------------------------------------------------------------------------


def test_a_stopped_stream_is_reported_unavailable_and_available_again(snapshot):
    worker = make(snapshot, "sim:hold?stop=wrench_sensor@2.0-3.0", stale_after=0.3)
    changes = []
    while worker.t < 4.0:
        worker.step()
        changes += [(m.t, m.sensors) for m in worker.drain() if isinstance(m, SensorsChange)]
    assert len(changes) == 2
    (t_lost, lost), (t_back, back) = changes
    # the last frame before the stop is at 1.98 s; stale 0.3 s later
    assert lost == ["tactile_sensor"] and 2.27 <= t_lost <= 2.31
    assert back == ["tactile_sensor", "wrench_sensor"] and 3.0 <= t_back <= 3.05
    assert worker.hello().sensors == back


# --- replay -------------------------------------------------------------------------------------


def test_a_recording_is_replayed_open_loop_in_time_order(snapshot):
    from slipkb.detectors.sim.simulator import simulate_trial, trial_specs

    spec = next(s for s in trial_specs(trials=1) if s.action == "move_base")
    recording = simulate_trial(spec)
    source = RecordingSource(recording, spec="bag:simulated")
    assert source.sensors == ("tactile_sensor", "wrench_sensor")
    worker = Worker("r1", source, snapshot.kb)
    worker.setup()
    worker.push(decision(snapshot, 1, "hold", "carry"))
    sent = []
    while not worker.done:
        worker.step()
        sent += worker.drain()
    motions = [m.motion for m in sent if isinstance(m, MotionChange)]
    assert "move_base" in motions
    assert worker.t >= source.end


@pytest.mark.real_data
def test_the_real_sdh2_recording_replays_through_the_tactile_detector(snapshot, sdh2_bag):
    source = open_source(f"bag:{sdh2_bag}", kb=snapshot.kb)
    assert source.sensors == ("tactile_sensor",)
    worker = Worker("r1", source, snapshot.kb)
    worker.setup()
    worker.push(decision(snapshot, 1, "hold", "carry", ["tactile_sensor"]))
    sent = []
    while not worker.done:
        worker.step()
        sent += worker.drain()
    assert worker.activations == {"tactile_slip_detector": 1}
    assert len(worker.samples) > 250  # 286 frames, the first has no previous frame
    assert not [m for m in sent if isinstance(m, SlipMessage)]  # nothing slips in it


@pytest.mark.real_data
def test_a_recording_of_another_robot_is_refused_with_a_clear_message(snapshot, baxter_bag):
    worker = Worker("r1", open_source(f"bag:{baxter_bag}", kb=snapshot.kb), snapshot.kb)
    worker.setup()
    with pytest.raises(WorkerError, match=r"bag:.*joint state at t=.*needs a knowledge base"):
        for _ in range(500):
            worker.step()
