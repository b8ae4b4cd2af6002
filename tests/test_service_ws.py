"""The push channel in-process: hello, pushes, acks, the §3.3 rule, and bad workers closed."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from slipkb.ontology.algorithms import controller_parameters, detector_parameters
from slipkb.ontology.protocol import Ack, ActiveState, Hello, MotionChange, SensorsChange
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings
from starlette.websockets import WebSocketDisconnect

ALL_SENSORS = ["tactile_sensor", "wrench_sensor"]


@pytest.fixture
def client(snapshot: Any) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(), loader=lambda _: snapshot)) as c:
        yield c


# Well-formed messages are built with the protocol's models, as a real worker builds them;
# the malformed ones the tests send are written out by hand on purpose.
def hello(
    motion: str | None = "hold",
    sensors: list[str] | None = None,
    active: dict[str, Any] | None = None,
) -> dict[str, Any]:
    return Hello(
        motion=motion,
        confidence=0.9,
        sensors=ALL_SENSORS if sensors is None else sensors,
        active=ActiveState.model_validate(active) if active is not None else None,
    ).model_dump(mode="json")


def ack(message: dict[str, Any]) -> dict[str, Any]:
    return Ack(
        decision_seq=message["decision_seq"],
        detector=message["detector"]["name"] if message["detector"] else None,
        controller=message["controller"]["name"] if message["controller"] else None,
        detector_parameters=message["detector"]["parameters"] if message["detector"] else None,
        controller_parameters=(
            message["controller"]["parameters"] if message["controller"] else None
        ),
    ).model_dump(mode="json")


def eventually(client: TestClient, robot: str, check: Any) -> dict[str, Any]:
    """The robot's state once ``check(state)`` holds (the worker's messages are asynchronous)."""
    for _ in range(200):  # bounded: 2 s
        state = dict(client.get(f"/v1/robots/{robot}").json())
        if check(state):
            return state
        time.sleep(0.01)
    raise AssertionError(f"robot {robot} never reached the expected state: {state}")


def motion_pair(snapshot: Any, task: str) -> tuple[str, str]:
    """Two motion contexts with different detectors for ``task``."""
    by_detector: dict[str | None, str] = {}
    for m in snapshot.kb.motion_contexts:
        by_detector.setdefault(snapshot.decide(m.name, task).detector, m.name)
    assert len(by_detector) >= 2, f"every motion context gets the same detector for {task}"
    first, second = list(by_detector.values())[:2]
    return first, second


def test_hello_gets_the_full_current_decision(client: TestClient, snapshot: Any) -> None:
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello("move_base"))
        message = ws.receive_json()
    expected = snapshot.decide("move_base", "carry", ALL_SENSORS)
    assert message["type"] == "decision"
    assert message["decision_seq"] >= 1
    assert (message["motion"], message["task"]) == ("move_base", "carry")
    assert message["detector"]["name"] == expected.detector
    assert message["controller"]["name"] == expected.controller
    detector = snapshot.kb.detector(expected.detector)
    # the typed values the worker runs with, defaults filled in
    resolved = detector_parameters(detector, snapshot.kb)
    assert message["detector"]["parameters"].keys() == resolved.keys()
    assert message["activate"] == [expected.detector, expected.controller]  # nothing active yet
    assert message["deactivate"] == []
    assert message["strategy"] == "ranked"
    assert message["kb_hash"] == snapshot.kb_hash
    # Where the motion context came from leads the reason (docs/api-contract.md).
    assert message["reason"] == (
        f"motion move_base from the motion monitor; {expected.explanation.summary}")


def test_no_decision_before_a_task_then_the_task_is_pushed(
    client: TestClient, snapshot: Any
) -> None:
    with client.websocket_connect("/v1/robots/r1/worker") as ws:
        ws.send_json(hello("hold"))
        state = eventually(client, "r1", lambda s: s["worker_connected"])
        assert state["decision"] is None
        client.put("/v1/robots/r1/task", json={"task": "pick"})
        message = ws.receive_json()
        assert (message["motion"], message["task"]) == ("hold", "pick")
        assert message["detector"]["name"] == snapshot.decide("hold", "pick", ALL_SENSORS).detector


def test_motion_change_pushes_decisions_with_increasing_numbers(
    client: TestClient, snapshot: Any
) -> None:
    first, second = motion_pair(snapshot, "carry")
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello(first))
        m1 = ws.receive_json()
        ws.send_json(ack(m1))
        ws.send_json(MotionChange(motion=second, confidence=0.7, t=1.0).model_dump(mode="json"))
        m2 = ws.receive_json()
        ws.send_json(MotionChange(motion=first, confidence=0.8, t=2.0).model_dump(mode="json"))
        m3 = ws.receive_json()
        assert m1["decision_seq"] < m2["decision_seq"] < m3["decision_seq"]
        assert m2["motion"] == second
        assert m2["detector"]["name"] == snapshot.decide(second, "carry", ALL_SENSORS).detector
        assert m2["deactivate"] == [m1["detector"]["name"]]
        # m3 goes back to the first detector, which the worker runs no more after m2.
        assert m3["activate"] == [m1["detector"]["name"]]
        ws.send_json(ack(m2))
        ws.send_json(ack(m3))
        state = eventually(
            client,
            "cob3",
            lambda s: (s["acknowledged"] or {}).get("decision_seq") == m3["decision_seq"],
        )
    assert state["motion"] == first
    assert state["decision_seq"] == m3["decision_seq"]


def test_never_activates_what_the_worker_acknowledged_as_active(
    client: TestClient, snapshot: Any
) -> None:
    expected = snapshot.decide("move_base", "carry", ALL_SENSORS)
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    kb = snapshot.kb
    active = {
        "decision_seq": 41,
        "detector": expected.detector,
        "controller": expected.controller,
        "detector_parameters": detector_parameters(kb.detector(expected.detector), kb),
        "controller_parameters": controller_parameters(kb.controller(expected.controller)),
    }
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        # A worker that survived a service restart with the right detector already running.
        ws.send_json(hello("move_base", active=active))
        message = ws.receive_json()
    assert message["decision_seq"] > 41  # decision numbers only grow for the worker
    assert message["activate"] == []
    assert message["deactivate"] == []
    assert message["detector"]["name"] == expected.detector


def test_sensor_loss_gets_a_decision_without_that_sensor(client: TestClient, snapshot: Any) -> None:
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello("move_base"))
        ws.receive_json()
        ws.send_json(SensorsChange(sensors=["tactile_sensor"], t=3.0).model_dump(mode="json"))
        message = ws.receive_json()
    assert message["sensors"] == ["tactile_sensor"]
    if message["detector"] is not None:
        needs = snapshot.kb.detector(message["detector"]["name"]).sensors
        assert needs <= {"tactile_sensor"}


def test_garbage_is_closed_with_a_reason_and_others_keep_working(
    client: TestClient, snapshot: Any
) -> None:
    first, second = motion_pair(snapshot, "pick")
    client.put("/v1/robots/good/task", json={"task": "pick"})
    client.put("/v1/robots/bad/task", json={"task": "pick"})
    with client.websocket_connect("/v1/robots/good/worker") as good:
        good.send_json(hello(first))
        good.receive_json()
        with client.websocket_connect("/v1/robots/bad/worker") as bad:
            bad.send_json(hello(first))
            bad.receive_json()
            bad.send_text("{this is not json")
            with pytest.raises(WebSocketDisconnect) as closed:
                bad.receive_json()
        assert closed.value.code == 1008
        assert "bad message" in closed.value.reason
        good.send_json(MotionChange(motion=second, confidence=1.0).model_dump(mode="json"))
        assert good.receive_json()["motion"] == second
    eventually(client, "bad", lambda s: not s["worker_connected"])


@pytest.mark.parametrize(
    ("send", "reason"),
    [
        ({"type": "motion", "motion": "fly", "confidence": 0.5}, "unknown motion context 'fly'"),
        ({"type": "motion", "motion": "hold", "confidence": 7}, "confidence"),
        ({"type": "teleport"}, "bad message"),
        ({"type": "ack", "decision_seq": 999, "detector": None, "controller": None}, "never sent"),
    ],
)
def test_bad_messages_close_1008_with_reason(
    client: TestClient, send: dict[str, Any], reason: str
) -> None:
    client.put("/v1/robots/cob3/task", json={"task": "pick"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello("hold"))
        ws.receive_json()
        ws.send_json(send)
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 1008
    assert reason in closed.value.reason


def test_out_of_order_ack_is_closed(client: TestClient, snapshot: Any) -> None:
    first, second = motion_pair(snapshot, "pick")
    client.put("/v1/robots/cob3/task", json={"task": "pick"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello(first))
        m1 = ws.receive_json()
        ws.send_json(MotionChange(motion=second, confidence=1.0).model_dump(mode="json"))
        m2 = ws.receive_json()
        ws.send_json(ack(m2))
        ws.send_json(ack(m1))  # older than what was acknowledged
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 1008
    assert "out of order" in closed.value.reason
    acknowledged = client.get("/v1/robots/cob3").json()["acknowledged"]
    assert acknowledged["decision_seq"] == m2["decision_seq"]


def test_first_message_must_be_hello(client: TestClient) -> None:
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(MotionChange(motion="hold", confidence=1.0).model_dump(mode="json"))
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 1008
    assert "hello" in closed.value.reason


def test_a_second_worker_replaces_the_first(client: TestClient) -> None:
    client.put("/v1/robots/cob3/task", json={"task": "pick"})
    with client.websocket_connect("/v1/robots/cob3/worker") as old:
        old.send_json(hello("hold"))
        m_old = old.receive_json()
        with client.websocket_connect("/v1/robots/cob3/worker") as new:
            new.send_json(hello("hold"))
            m_new = new.receive_json()
            with pytest.raises(WebSocketDisconnect) as closed:
                old.receive_json()
            assert closed.value.code == 4000
            assert "replaced" in closed.value.reason
            assert m_new["decision_seq"] > m_old["decision_seq"]
            eventually(client, "cob3", lambda s: s["worker_connected"])


def test_strategy_swap_pushes_only_changed_decisions(client: TestClient, snapshot: Any) -> None:
    spec = "fixed:force_slip_detector"
    client.put("/v1/robots/cob3/task", json={"task": "carry"})
    with client.websocket_connect("/v1/robots/cob3/worker") as ws:
        ws.send_json(hello("move_base"))
        m1 = ws.receive_json()
        ws.send_json(ack(m1))
        change = client.put("/v1/strategy", json={"strategy": spec}).json()
        new = snapshot.decide("move_base", "carry", ALL_SENSORS, spec)
        if new.detector != m1["detector"]["name"] or new.controller != m1["controller"]["name"]:
            assert change["changed"] == ["cob3"]
            m2 = ws.receive_json()
            assert m2["strategy"] == spec
            assert m2["decision_seq"] == m1["decision_seq"] + 1
        else:
            assert change["changed"] == []
    assert client.get("/v1/robots/cob3").json()["decision"]["strategy"] == spec
    text = client.get("/metrics").text
    assert "slipkb_push_latency_seconds_count" in text
