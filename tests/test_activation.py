"""One owner of activation (§3.3 of the paper): the hub decides what to activate and deactivate
from what the worker acknowledged (names and parameters); the worker obeys the push and
re-activates nothing the push did not ask for.

Real parts throughout: the real :class:`Worker` on the simulated world, the real :class:`Hub`
with its worker sessions, in process (the sockets add nothing here; ``test_service_ws.py`` and
``test_service_e2e.py`` cover the wire).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import pytest
from kb_fixtures import copy_kb
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import open_source
from slipkb.ontology.algorithms import controller_parameters, detector_parameters
from slipkb.ontology.protocol import (
    Ack,
    ActiveState,
    DecisionMessage,
    Hello,
    MotionChange,
    Selected,
    SensorsChange,
)
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.hub import Hub

SENSORS = ["tactile_sensor", "wrench_sensor"]
CONTROLLER = "tighten_on_slip_controller"
FORCE_THRESHOLD = '[ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 1.5 ]'


def make(snapshot: Any, spec: str = "sim:hold") -> Worker:
    worker = Worker("r1", open_source(spec, kb=snapshot.kb), snapshot.kb)
    worker.setup()
    return worker


def push(
    snapshot: Any,
    seq: int,
    detector: str | None,
    activate: Sequence[str],
    deactivate: Sequence[str] = (),
    controller: str | None = CONTROLLER,
) -> DecisionMessage:
    """A decision as the hub would push it, with the lists given (the hub's to decide)."""
    kb = snapshot.kb
    return DecisionMessage(
        decision_seq=seq,
        motion="hold",
        task="carry",
        sensors=SENSORS,
        detector=None
        if detector is None
        else Selected(name=detector, parameters=detector_parameters(kb.detector(detector), kb)),
        controller=None
        if controller is None
        else Selected(name=controller, parameters=controller_parameters(kb.controller(controller))),
        activate=list(activate),
        deactivate=list(deactivate),
        strategy="ranked",
        kb_hash="0" * 12,
        reason="test",
    )


def run(worker: Worker, seconds: float) -> list[Any]:
    out: list[Any] = []
    for _ in range(round(seconds / worker.step_dt)):
        worker.step()
        out += worker.drain()
    return out


def samples_after(worker: Worker, n: int) -> list[tuple[float, float, str]]:
    """The detector outputs the worker saw after its first ``n``."""
    return [(s.t, s.value, s.state) for s in list(worker.samples)[n:]]


def as_json(parameters: Any) -> dict[str, Any]:
    """Parameter values as they come back over the wire (tuples as lists)."""
    return dict(json.loads(json.dumps(dict(parameters))))


# --- the worker obeys ---------------------------------------------------------------------------


@pytest.mark.parametrize("detector", ["force_slip_detector", "tactile_slip_detector"])
def test_the_same_decision_again_with_nothing_to_activate_keeps_the_detectors_state(
    snapshot: Any, detector: str
) -> None:
    # Three workers on the same deterministic world: one is told nothing more, one gets the
    # same decision again with activate=[], one is told to activate the detector again.
    untouched, repeated, reactivated = make(snapshot), make(snapshot), make(snapshot)
    for worker in (untouched, repeated, reactivated):
        worker.push(push(snapshot, 1, detector, [detector, CONTROLLER]))
        run(worker, 1.0)  # the force detector's tare (25 samples) is long done
    running, controller = repeated.detector, repeated.controller
    t = len(repeated.samples)
    assert t == len(untouched.samples) == len(reactivated.samples)
    repeated.push(push(snapshot, 2, detector, []))
    reactivated.push(push(snapshot, 2, detector, [detector]))
    acks = [m for m in run(repeated, 0.5) if isinstance(m, Ack)]
    run(untouched, 0.5)
    run(reactivated, 0.5)

    # Nothing re-activated: the same objects, their history (tare, flow) kept, so the signal
    # is exactly the one of the worker that was told nothing.
    assert repeated.detector is running and repeated.controller is controller
    assert repeated.activations == {detector: 1}
    assert samples_after(repeated, t) == samples_after(untouched, t)
    assert [(a.decision_seq, a.detector) for a in acks] == [(2, detector)]
    assert any("(kept active)" in e.text for e in repeated.timeline if e.kind == "decision")
    # Asked to, the worker builds it afresh even though it runs it: the hub owns the decision.
    assert reactivated.activations == {detector: 2}
    assert reactivated.detector is not None
    assert samples_after(reactivated, t) != samples_after(untouched, t)
    if detector == "force_slip_detector":  # taring again: 0.0 until 25 samples came
        assert [v for _, v, _ in samples_after(reactivated, t)][:5] == [0.0] * 5
        assert 0.0 not in [v for _, v, _ in samples_after(repeated, t)]


def test_the_worker_stops_what_deactivate_names_and_nothing_else(snapshot: Any) -> None:
    worker = make(snapshot)
    worker.push(push(snapshot, 1, "force_slip_detector", ["force_slip_detector", CONTROLLER]))
    run(worker, 0.1)
    controller = worker.controller
    # Another detector, the controller kept (the hub lists only the detector).
    worker.push(
        push(snapshot, 2, "tactile_slip_detector", ["tactile_slip_detector"],
             ["force_slip_detector"])
    )
    run(worker, 0.1)
    assert worker.detector_name == "tactile_slip_detector"
    assert worker.controller_name == CONTROLLER
    # No detector admissible: the hub deactivates it; the controller keeps running as it was.
    controller = worker.controller
    worker.push(push(snapshot, 3, None, [], ["tactile_slip_detector"]))
    acks = [m for m in run(worker, 0.1) if isinstance(m, Ack)]
    assert worker.detector is None and worker.controller is controller
    assert acks[-1].detector is None and acks[-1].controller == CONTROLLER
    assert acks[-1].detector_parameters is None
    assert worker.activations == {"force_slip_detector": 1, "tactile_slip_detector": 1}


def test_a_decision_that_asks_nothing_leaves_a_mismatch_to_the_ack(snapshot: Any) -> None:
    # The worker never decides by comparing names: a push that names a detector without
    # asking to activate it activates nothing, and the ack tells the hub what really runs.
    worker = make(snapshot)
    worker.push(push(snapshot, 1, "force_slip_detector", []))
    acks = [m for m in run(worker, 0.1) if isinstance(m, Ack)]
    assert worker.detector is None and worker.activations == {}
    assert acks == [Ack(decision_seq=1, detector=None, controller=None)]
    assert any("without asking to activate" in e.text for e in worker.timeline)


def test_a_detector_it_cannot_build_keeps_what_runs_and_the_ack_says_so(snapshot: Any) -> None:
    worker = make(snapshot)
    worker.push(push(snapshot, 1, "force_slip_detector", ["force_slip_detector", CONTROLLER]))
    run(worker, 0.1)
    running = worker.detector
    bad = push(snapshot, 2, "tactile_slip_detector", ["tactile_slip_detector"],
               ["force_slip_detector"])
    assert bad.detector is not None
    broken = bad.model_copy(
        update={"detector": bad.detector.model_copy(update={"parameters": {"threshold": "high"}})}
    )
    worker.push(broken)
    acks = [m for m in run(worker, 0.1) if isinstance(m, Ack)]
    assert worker.detector is running  # not stopped although deactivate named it
    force = as_json(detector_parameters(snapshot.kb.detector("force_slip_detector"), snapshot.kb))
    assert [(a.decision_seq, a.detector, a.detector_parameters) for a in acks] == [
        (2, "force_slip_detector", force)
    ]
    assert any("cannot apply decision #2" in e.text for e in worker.timeline)


# --- the hub decides, from what the worker acknowledged -----------------------------------------


class Link:
    """A real worker and the real hub joined in process, as ``clients/worker_link`` joins them
    over a socket: the hub's pushes go to the worker, the worker's messages to the hub."""

    def __init__(self, hub: Hub, worker: Worker, robot: str = "r1") -> None:
        self.hub, self.worker, self.robot = hub, worker, robot
        self.pushed: list[DecisionMessage] = []
        self.session: WorkerSession = self.connect()
        self.deliver()

    def connect(self, hello: Hello | None = None) -> WorkerSession:
        self.worker.discard_pending()
        self.session = self.hub.attach_worker(
            self.robot, hello or self.worker.hello(), register=True
        )
        return self.session

    def reconnect(self, hello: Hello | None = None) -> list[DecisionMessage]:
        """A new connection saying ``hello`` (default: the worker's own); what it was sent."""
        self.hub.detach_worker(self.session)
        self.connect(hello)
        return self.deliver()

    def deliver(self) -> list[DecisionMessage]:
        new = []
        while not self.session.outbox.empty():
            item = self.session.outbox.get_nowait()
            if item.message is not None:
                new.append(item.message)
                self.worker.push(item.message)
        self.pushed += new
        return new

    def run(self, seconds: float, contexts: bool = True) -> None:
        """Step the worker; its acks reach the hub, and its context changes if ``contexts``
        (else the contexts stay those the test said hello with)."""
        for _ in range(round(seconds / self.worker.step_dt)):
            self.worker.step()
            for message in self.worker.drain():
                if isinstance(message, Ack):
                    self.hub.on_ack(self.session, message)
                elif not contexts:
                    continue
                elif isinstance(message, MotionChange):
                    self.hub.on_motion(self.session, message)
                elif isinstance(message, SensorsChange):
                    self.hub.on_sensors(self.session, message)
            self.deliver()


def test_a_reconnect_activates_nothing_the_worker_acknowledged_running(snapshot: Any) -> None:
    hub = Hub(snapshot)
    hub.set_task("r1", "carry")
    worker = make(snapshot)
    link = Link(hub, worker)
    # Past the grasp and the lift (their commands and the monitor's reports): the robot holds,
    # so the 0.2 s after the reconnect bring no motion change of their own.
    link.run(3.2)
    first, last = link.pushed[0], link.pushed[-1]
    assert first.activate  # a fresh worker: everything decided is activated
    state = hub.robot("r1")
    acked = state.acknowledged
    assert acked is not None and state.decision is not None
    kb = snapshot.kb
    # The hub keeps what the worker said it runs, names and parameters.
    assert (acked.detector, acked.detector_parameters) == (
        state.decision.detector,
        as_json(detector_parameters(kb.detector(state.decision.detector), kb)),
    )
    running, activations = worker.detector, dict(worker.activations)

    # The channel drops; the level-triggered hello says what runs; the full decision comes
    # again (a push for another reason) and asks nothing to be (de)activated.
    (resync,) = link.reconnect()
    assert resync.decision_seq > last.decision_seq
    assert (resync.activate, resync.deactivate) == ([], [])
    link.run(0.2)
    assert worker.detector is running and worker.activations == activations


def test_after_a_reconnect_only_what_differs_is_activated(snapshot: Any) -> None:
    kb = snapshot.kb
    contexts = [
        (m.name, snapshot.decide(m.name, "carry", SENSORS)) for m in kb.motion_contexts
    ]
    pairs = [
        (a, b)
        for a, da in contexts
        for b, db in contexts
        if da.detector and db.detector and da.detector != db.detector
        and da.controller == db.controller is not None
    ]
    if not pairs:
        pytest.skip("no two motion contexts of carry share the controller with other detectors")
    (m1, m2) = pairs[0]
    hub = Hub(snapshot)
    hub.set_task("r1", "carry")
    worker = make(snapshot)
    link = Link(hub, worker, "r1")
    link.reconnect(worker.hello().model_copy(update={"motion": m1}))
    link.run(0.05, contexts=False)
    before = snapshot.decide(m1, "carry", SENSORS)
    after = snapshot.decide(m2, "carry", SENSORS)
    assert worker.detector_name == before.detector
    # Back after a reconnect in another motion context: the detector differs, the controller
    # (same name, same parameters) does not.
    (resync,) = link.reconnect(worker.hello().model_copy(update={"motion": m2}))
    assert resync.activate == [after.detector]
    assert resync.deactivate == [before.detector]


def test_a_hello_without_parameters_gets_everything_activated(snapshot: Any) -> None:
    # What runs with unknown parameters is not "what the decision asks": it is activated.
    expected = snapshot.decide("hold", "carry", SENSORS)
    hub = Hub(snapshot)
    hub.set_task("r1", "carry")
    active = ActiveState(
        decision_seq=3, detector=expected.detector, controller=expected.controller
    )
    session = hub.attach_worker(
        "r1", Hello(motion="hold", sensors=SENSORS, active=active), register=True
    )
    message = session.outbox.get_nowait().message
    assert message is not None
    assert message.activate == [expected.detector, expected.controller]
    assert message.deactivate == []


def test_a_new_threshold_re_activates_the_detector_that_runs(
    snapshot: Any, tmp_path: Any
) -> None:
    root = copy_kb(tmp_path)
    robot_ttl = root / "ontology" / "care_o_bot3.ttl"
    text = robot_ttl.read_text()
    assert text.count(FORCE_THRESHOLD) == 1, "the force threshold is stated differently now"
    robot_ttl.write_text(text.replace(FORCE_THRESHOLD, FORCE_THRESHOLD.replace("1.5", "2.5")))
    edited = load_snapshot(root)
    motion = next(
        (m.name for m in snapshot.kb.motion_contexts
         if snapshot.decide(m.name, "carry", SENSORS).detector == "force_slip_detector"),
        None,
    )
    if motion is None:
        pytest.skip("carry selects the force detector in no motion context")
    hub = Hub(snapshot)
    hub.set_task("r1", "carry")
    worker = make(snapshot)
    link = Link(hub, worker)
    link.reconnect(worker.hello().model_copy(update={"motion": motion}))
    link.run(0.05, contexts=False)
    assert worker.activations == {"force_slip_detector": 1}

    assert hub.swap_snapshot(edited) == ["r1"]
    (swapped,) = link.deliver()
    # Same name, other parameters: not what runs, so the hub activates it (and only it).
    assert swapped.activate == ["force_slip_detector"] and swapped.deactivate == []
    link.run(0.05, contexts=False)
    assert worker.activations == {"force_slip_detector": 2}
    acked = hub.robot("r1").acknowledged
    assert acked is not None and acked.detector_parameters is not None
    assert acked.detector_parameters["threshold"] == 2.5
