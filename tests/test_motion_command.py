"""Commanded motion contexts on the service's side: ``PUT``/``DELETE /v1/robots/{robot}/motion``,
the hub's push of the commanded decision before the worker reports anything, the command
forwarded to the worker, the worker's later reports taking over, and the refusals."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from slipkb.ontology.errors import UnknownNameError
from slipkb.ontology.model import MotionArbitration
from slipkb.ontology.protocol import (
    MAX_COMMAND_SECONDS,
    CommandInfo,
    DecisionMessage,
    Hello,
    MotionChange,
    MotionCommandMessage,
)
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.robots import UnknownRobotError
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings

SENSORS = ["tactile_sensor", "wrench_sensor"]
PROBLEM = "application/problem+json"


def outbox(session: WorkerSession) -> list[DecisionMessage | MotionCommandMessage]:
    """What the worker would be sent, in order, as the protocol's models."""
    out: list[DecisionMessage | MotionCommandMessage] = []
    while not session.outbox.empty():
        item = session.outbox.get_nowait()
        assert item.kind in ("decision", "command"), item
        data = json.loads(item.text)
        model = DecisionMessage if data["type"] == "decision" else MotionCommandMessage
        out.append(model.model_validate(data))
    return out


def connected(hub: Hub, robot: str = "cob3", task: str = "carry") -> WorkerSession:
    hub.set_task(robot, task)
    session = hub.attach_worker(robot, Hello(motion="hold", confidence=0.9, sensors=SENSORS))
    outbox(session)  # the hello's full decision
    return session


def with_precedence(snapshot: Any, precedence: str) -> Any:
    """``snapshot`` whose knowledge base's arbitration has ``precedence`` (the rest shared)."""
    kb = dataclasses.replace(
        snapshot.kb,
        motion_arbitration=dataclasses.replace(
            snapshot.kb.motion_arbitration, precedence=precedence
        ),
    )

    class Shadow:
        def __getattr__(self, name: str) -> Any:
            return getattr(snapshot, name)

        @property
        def kb(self) -> Any:
            return kb

    return Shadow()


# --- the hub ------------------------------------------------------------------------------------


def test_a_command_is_pushed_at_once_then_forwarded(snapshot: Any) -> None:
    assert snapshot.kb.motion_arbitration.precedence == "command"  # the packaged rule
    hub = Hub(snapshot)
    session = connected(hub)
    state = hub.command_motion("cob3", "move_base", 3.2, "planner")
    decision, command = outbox(session)
    # The decision comes first, with the commanded motion, before the worker said anything.
    assert isinstance(decision, DecisionMessage)
    expected = snapshot.decide("move_base", "carry", SENSORS)
    assert (decision.motion, decision.detector and decision.detector.name) == (
        "move_base", expected.detector)
    assert decision.reason == (
        "motion move_base commanded by planner for 3.2 s; not yet confirmed by the monitor; "
        + expected.explanation.summary
    )
    assert command == MotionCommandMessage(motion="move_base", duration=3.2, source="planner")
    view = state.to_json()
    assert (view["motion"], view["motion_source"]) == ("move_base", "command")
    assert view["motion_note"] == "move_base commanded by planner for 3.2 s; not yet confirmed " \
        "by the monitor"
    assert view["command"]["state"] == "pending" and view["command"]["source"] == "planner"
    assert view["decision"]["explanation"]["summary"] == decision.reason


def test_the_workers_reports_take_over_and_a_contradiction_falls_back(snapshot: Any) -> None:
    hub = Hub(snapshot)
    session = connected(hub)
    hub.command_motion("cob3", "move_base", 3.2)
    outbox(session)
    held = CommandInfo(motion="move_base", duration=3.2, source="planner", t=12.4,
                       state="confirmed")
    note = "move_base commanded by planner at t=12.40 s for 3.2 s; confirmed by the monitor at " \
        "t=12.70 s"
    # Confirmed: same motion, so nothing to push; the robot shows the worker's words.
    pushed = hub.on_motion(session, MotionChange(motion="move_base", confidence=0.8, t=12.7,
                                                 source="command", note=note, command=held))
    assert not pushed and outbox(session) == []
    state = hub.robot("cob3").to_json()
    assert (state["motion_source"], state["motion_note"]) == ("command", note)
    assert state["command"]["state"] == "confirmed"
    assert state["decision"]["explanation"]["summary"].startswith(f"motion {note}; ")
    # Contradicted: the worker's arbiter gives the context back to the monitor.
    back = "from the motion monitor: move_base commanded by planner at t=12.40 s for 3.2 s was " \
        "contradicted (the monitor reports move_arm) at t=13.00 s"
    contradicted = held.model_copy(update={"state": "contradicted"})
    assert hub.on_motion(session, MotionChange(motion="move_arm", confidence=0.7, t=13.0,
                                               source="monitor", note=back,
                                               command=contradicted))
    (decision,) = outbox(session)
    assert isinstance(decision, DecisionMessage)
    assert decision.motion == "move_arm"
    assert decision.reason.startswith(f"motion move_arm {back}; ")
    state = hub.robot("cob3").to_json()
    assert (state["motion"], state["motion_source"], state["motion_note"]) == (
        "move_arm", "monitor", back)
    assert state["command"]["state"] == "contradicted"


def test_a_report_without_the_command_is_authoritative_too(snapshot: Any) -> None:
    # The worker's reports say what holds, also one that crossed the command on the wire (or
    # a worker that takes no commands): the service runs no arbitration clock of its own.
    hub = Hub(snapshot)
    session = connected(hub)
    hub.command_motion("cob3", "move_base", 3.2)
    outbox(session)
    assert hub.on_motion(session, MotionChange(motion="move_arm", confidence=0.6))
    (decision,) = outbox(session)
    assert isinstance(decision, DecisionMessage) and decision.motion == "move_arm"
    state = hub.robot("cob3")
    assert (state.motion, state.motion_source, state.command) == ("move_arm", "monitor", None)
    # The service still holds the command for a worker that attaches later; a cancel tells
    # this one and returns to what its monitor said.
    state = hub.cancel_motion("cob3")
    assert outbox(session) == [MotionCommandMessage(motion=None, duration=None)]
    assert state.motion == "move_arm" and state.command is not None
    assert state.command.state == "ended"


def test_cancel_returns_to_the_monitor_and_tells_the_worker(snapshot: Any) -> None:
    hub = Hub(snapshot)
    session = connected(hub)
    hub.command_motion("cob3", "move_base", 3.2)
    outbox(session)
    state = hub.cancel_motion("cob3").to_json()
    decision, cancel = outbox(session)
    assert isinstance(decision, DecisionMessage) and decision.motion == "hold"
    assert decision.reason.startswith(
        "motion hold from the motion monitor (move_base commanded by planner for 3.2 s; "
        "ended: cancelled); ")
    assert cancel == MotionCommandMessage(motion=None, duration=None)
    assert (state["motion"], state["motion_source"], state["confidence"]) == (
        "hold", "monitor", 0.9)
    assert state["command"]["state"] == "ended"
    # Nothing to cancel: nothing changes, nothing is sent.
    assert hub.cancel_motion("cob3").to_json() == hub.robot("cob3").to_json()
    assert outbox(session) == []


def test_without_a_worker_the_command_waits_for_one(snapshot: Any) -> None:
    hub = Hub(snapshot)
    hub.set_task("cob3", "carry")
    state = hub.command_motion("cob3", "move_base", 60.0)
    assert (state.motion, state.motion_source) == ("move_base", "command")
    assert state.decision is not None and state.decision.motion == "move_base"
    session = hub.attach_worker("cob3", Hello(motion="hold", confidence=0.9, sensors=SENSORS))
    decision, command = outbox(session)
    assert isinstance(decision, DecisionMessage) and decision.motion == "move_base"
    assert isinstance(command, MotionCommandMessage)
    assert command.motion == "move_base" and command.duration is not None
    assert 0 < command.duration <= 60.0  # what is left of it
    # A worker that holds it already (its hello says so) is not sent it again.
    held = CommandInfo(motion="move_base", duration=60.0, source="planner", t=1.0,
                       state="confirmed")
    again = hub.attach_worker("cob3", Hello(motion="move_base", confidence=1.0, sensors=SENSORS,
                                            source="command", note="held", command=held))
    assert [type(m) for m in outbox(again)] == [DecisionMessage]
    assert hub.robot("cob3").motion_note == "held"


def test_a_run_out_command_is_not_forwarded(snapshot: Any) -> None:
    hub = Hub(snapshot)
    hub.set_task("cob3", "carry")
    hub.command_motion("cob3", "move_base", 1.0)
    record = hub._robots.get("cob3")
    assert record.commanded is not None
    # Issued long ago by the service's monotonic clock.
    record.commanded = dataclasses.replace(record.commanded, issued=record.commanded.issued - 5)
    session = hub.attach_worker("cob3", Hello(motion="hold", confidence=0.9, sensors=SENSORS))
    (decision,) = outbox(session)
    assert isinstance(decision, DecisionMessage) and decision.motion == "hold"
    assert hub.robot("cob3").motion_source == "monitor"


def test_with_monitor_precedence_the_command_is_only_forwarded(snapshot: Any) -> None:
    hub = Hub(with_precedence(snapshot, "monitor"))
    session = connected(hub)
    state = hub.command_motion("cob3", "move_base", 3.2)
    (command,) = outbox(session)
    assert isinstance(command, MotionCommandMessage) and command.motion == "move_base"
    assert (state.motion, state.motion_source) == ("hold", "monitor")
    assert state.motion_note is not None and "lets only the monitor" in state.motion_note
    assert state.decision is not None
    assert state.decision.explanation.summary.startswith("motion hold from the motion monitor (")


def test_unknown_robot_and_motion_change_nothing(snapshot: Any) -> None:
    hub = Hub(snapshot)
    with pytest.raises(UnknownRobotError):
        hub.command_motion("nobody", "move_base", 1.0)
    session = connected(hub)
    with pytest.raises(UnknownNameError) as caught:
        hub.command_motion("cob3", "fly", 1.0)
    assert "move_base" in caught.value.valid
    assert outbox(session) == []
    assert hub.robot("cob3").motion == "hold" and hub.robot("cob3").command is None
    # A worker's command names a known motion context too.
    bad = CommandInfo(motion="fly", duration=1.0, source="planner", t=1.0, state="pending")
    with pytest.raises(UnknownNameError):
        hub.on_motion(session, MotionChange(motion="move_base", confidence=1.0,
                                            source="command", command=bad))
    assert hub.robot("cob3").motion == "hold"


def test_motion_events_say_source_and_note(snapshot: Any) -> None:
    hub = Hub(snapshot)
    connected(hub)
    sub = hub.subscribe("cob3")
    hub.command_motion("cob3", "move_base", 3.2)
    events = []
    while not sub.queue.empty():
        event = sub.queue.get_nowait()
        assert event is not None
        events.append(event)
    motion = next(e for e in events if e.type == "motion")
    assert motion.data["source"] == "command"
    assert motion.data["note"].startswith("move_base commanded by planner")
    assert motion.data["command"]["motion"] == "move_base"
    json.dumps(motion.data, allow_nan=False)  # JSON for the event streams


# --- the HTTP routes ----------------------------------------------------------------------------


@pytest.fixture
def client(snapshot: Any) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(), loader=lambda _: snapshot)) as c:
        yield c


def test_put_motion_pushes_to_the_connected_worker_at_once(client: TestClient) -> None:
    assert client.put("/v1/robots/cob3/task", json={"task": "carry"}).status_code == 200
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(Hello(motion="hold", confidence=0.9, sensors=SENSORS).model_dump())
        assert ws.receive_json()["motion"] == "hold"
        response = client.put("/v1/robots/cob3/motion",
                              json={"motion": "move_base", "duration": 3.2})
        assert response.status_code == 200, response.text
        assert response.json()["motion_source"] == "command"
        decision = ws.receive_json()
        assert (decision["type"], decision["motion"]) == ("decision", "move_base")
        assert "commanded by planner" in decision["reason"]
        command = ws.receive_json()
        assert command == {"type": "command", "motion": "move_base", "duration": 3.2,
                           "source": "planner"}
        response = client.delete("/v1/robots/cob3/motion")
        assert response.status_code == 200, response.text
        assert response.json()["motion"] == "hold"
        assert ws.receive_json()["motion"] == "hold"
        assert ws.receive_json() == {"type": "command", "motion": None, "duration": None,
                                     "source": "planner"}
    state = client.get("/v1/robots/cob3").json()
    assert state["command"]["state"] == "ended" and state["motion_source"] == "monitor"


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"motion": "fly", "duration": 1.0}, "motion"),
        ({"motion": "move_base", "duration": 0}, "duration"),
        ({"motion": "move_base", "duration": -1}, "duration"),
        ({"motion": "move_base", "duration": MAX_COMMAND_SECONDS + 1}, "duration"),
        ({"motion": "move_base"}, "duration"),
        ({"duration": 1.0}, "motion"),
        ({"motion": "move_base", "duration": 1.0, "source": "command"}, "source"),
        ({"motion": "move_base", "duration": 1.0, "source": "no spaces"}, "source"),
        ({"motion": "move_base", "duration": 1.0, "by": "planner"}, "by"),
    ],
)
def test_bad_motion_bodies_are_422_problems_naming_the_field(
    client: TestClient, body: dict[str, Any], field: str
) -> None:
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    before = client.get("/v1/robots/cob3").json()
    response = client.put("/v1/robots/cob3/motion", json=body)
    assert response.status_code == 422, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    errors = response.json()["errors"]
    assert [e["field"] for e in errors] == [field]
    if field == "motion" and "motion" in body:
        assert "move_base" in errors[0]["valid"]
    assert client.get("/v1/robots/cob3").json() == before


def test_motion_of_an_unknown_robot_is_404(client: TestClient) -> None:
    for response in (
        client.put("/v1/robots/ghost/motion", json={"motion": "move_base", "duration": 1.0}),
        client.delete("/v1/robots/ghost/motion"),
    ):
        assert response.status_code == 404, response.text
        assert response.json()["title"] == "Unknown robot"
    assert client.get("/v1/robots").json()["robots"] == []  # nothing registered by it


def test_openapi_lists_the_motion_contexts(client: TestClient, snapshot: Any) -> None:
    document = client.get("/openapi.json").json()
    schema = document["components"]["schemas"]["MotionRequest"]
    assert schema["properties"]["motion"]["enum"] == sorted(
        m.name for m in snapshot.kb.motion_contexts)
    put = document["paths"]["/v1/robots/{robot}/motion"]["put"]
    assert {"404", "422", "401", "403", "429"} <= set(put["responses"])
    assert "delete" in document["paths"]["/v1/robots/{robot}/motion"]


def test_the_default_arbitration_is_the_packaged_one(snapshot: Any) -> None:
    # The hub follows the knowledge base's rule; this file's tests assume the packaged one.
    assert snapshot.kb.motion_arbitration.precedence == MotionArbitration().precedence
