"""What a worker says is checked, over a real socket: names against the served knowledge base,
numbers finite and in range, binary and oversized frames refused, and nothing shown raw.

The service runs on uvicorn in a thread (:class:`ServiceThread`); the workers are real
WebSocket clients (``websockets``), the robot views and streams are read over HTTP (httpx).
Each refusal is a close code with a reason that names the field; the robot's state stays as
it was.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from slipkb.ontology.protocol import MAX_HELLO_SEQ, MAX_MESSAGE_BYTES, MAX_SEQ, Hello
from slipkb.service.http.server import ServerOptions, ServiceThread
from slipkb.service.http.settings import Settings
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

SENSORS = ["tactile_sensor", "wrench_sensor"]


@pytest.fixture(scope="module")
def service(snapshot: Any) -> Iterator[ServiceThread]:
    settings = Settings(host="127.0.0.1", port=0, heartbeat_seconds=0.2)
    with ServiceThread(settings, snapshot=snapshot, options=ServerOptions(log_level="error")) as s:
        yield s


def hello(**fields: Any) -> dict[str, Any]:
    return {**Hello(motion="hold", confidence=0.9, sensors=SENSORS).model_dump(mode="json"),
            **fields}


async def connected(service: ServiceThread, robot: str) -> ClientConnection:
    """A worker for ``robot`` that said hello and got its decision (the robot has a task)."""
    httpx.put(f"{service.url}/v1/robots/{robot}/task", json={"task": "pick"}).raise_for_status()
    ws = await connect(f"ws://{service.host}:{service.port}/v1/robots/{robot}/worker")
    await ws.send(json.dumps(hello()))
    first = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
    assert first["type"] == "decision"
    return ws


async def closed_with(ws: ClientConnection) -> tuple[int, str]:
    """The close code and reason the service ends ``ws`` with (after any queued messages)."""
    with pytest.raises(ConnectionClosed) as closed:
        for _ in range(100):  # bounded: the close follows at most a few pushes
            await asyncio.wait_for(ws.recv(), timeout=10)
    received = closed.value.rcvd
    assert received is not None, "the service dropped the connection without a close frame"
    return received.code, received.reason


def refuse_after_hello(service: ServiceThread, robot: str, frame: str | bytes) -> tuple[int, str]:
    async def scenario() -> tuple[int, str]:
        ws = await connected(service, robot)
        await ws.send(frame)
        return await closed_with(ws)

    return asyncio.run(scenario())


def refuse_hello(service: ServiceThread, robot: str, frame: str | bytes) -> tuple[int, str]:
    async def scenario() -> tuple[int, str]:
        ws = await connect(f"ws://{service.host}:{service.port}/v1/robots/{robot}/worker")
        await ws.send(frame)
        return await closed_with(ws)

    return asyncio.run(scenario())


def robot_view(service: ServiceThread, robot: str) -> dict[str, Any]:
    answer = httpx.get(f"{service.url}/v1/robots/{robot}")
    answer.raise_for_status()
    return dict(answer.json())


SCRIPT = "<script>alert(1)</script>"


@pytest.mark.parametrize(
    ("message", "field"),
    [
        ({"type": "ack", "decision_seq": 1, "detector": SCRIPT, "controller": None},
         "ack.detector"),
        ({"type": "ack", "decision_seq": 1, "detector": "x" * 10_000, "controller": None},
         "ack.detector"),
        ({"type": "ack", "decision_seq": 1, "detector": "no_such_detector", "controller": None},
         "detector: unknown detector 'no_such_detector'; valid: "),
        ({"type": "ack", "decision_seq": 1, "detector": None, "controller": "no_such_thing"},
         "controller: unknown controller 'no_such_thing'; valid: "),
        ({"type": "slip", "detector": "made_up", "kind": "slip_down", "value": 1.0, "t": 1.0},
         "detector: unknown detector 'made_up'"),
        ({"type": "action", "controller": "made_up", "action": "tighten", "t": 1.0},
         "controller: unknown controller 'made_up'"),
        ({"type": "action", "controller": "place_controller", "action": SCRIPT, "t": 1.0},
         "action.action"),
        ({"type": "motion", "motion": SCRIPT, "confidence": 0.5}, "motion.motion"),
        ({"type": "sensors", "sensors": ["tactile_sensor"] * 65}, "sensors.sensors"),
        ({"type": "ack", "decision_seq": 2**63, "detector": None, "controller": None},
         f"less than or equal to {MAX_SEQ}"),
        ({"type": "ack", "decision_seq": -1, "detector": None, "controller": None},
         "ack.decision_seq"),
        ({"type": "motion", "motion": "hold", "confidence": 1.5}, "motion.confidence"),
        ({"type": "motion", "motion": "hold", "confidence": 0.5, "t": -1.0}, "motion.t"),
        ({"type": "motion", "motion": "hold", "confidence": 0.5, "t": 1e300}, "motion.t"),
        ({"type": "action", "controller": "place_controller", "action": "tighten", "grip": 2.0,
          "t": 1.0}, "action.grip"),
        ({"type": "slip", "detector": "force_slip_detector", "kind": "slip_down",
          "value": 1e12, "t": 1.0}, "slip.value"),
    ],
    ids=lambda v: v if isinstance(v, str) else str(v.get("type")),
)
def test_a_bad_name_or_number_is_closed_1008_naming_the_field(
    service: ServiceThread, message: dict[str, Any], field: str
) -> None:
    robot = "bad-" + str(abs(hash(json.dumps(message))) % 10**9)
    code, reason = refuse_after_hello(service, robot, json.dumps(message))
    assert code == 1008
    assert field in reason
    assert len(reason.encode()) <= 123
    assert "<" not in reason and "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx" not in reason
    # Nothing of the refused message was kept.
    state = robot_view(service, robot)
    assert state["acknowledged"] is None
    assert state["motion"] == "hold"


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_nan_and_infinity_are_refused_and_never_reach_the_stream(
    service: ServiceThread, number: str
) -> None:
    robot = f"nan-{number.strip('-').lower()}-{number.startswith('-')}"
    slip = (
        '{"type": "slip", "detector": "force_slip_detector", "kind": "slip_down", '
        f'"value": {number}, "t": 1.0}}'
    )
    fine = json.dumps(
        {"type": "slip", "detector": "force_slip_detector", "kind": "slip_down", "value": -2.5,
         "t": 2.0}
    )

    async def scenario() -> tuple[tuple[int, str], list[str]]:
        async with (
            httpx.AsyncClient(base_url=service.url, timeout=10) as http,
            http.stream("GET", f"/v1/robots/{robot}/events?limit=6") as stream,
        ):
            lines = stream.aiter_lines()
            ws = await connected(service, robot)
            await ws.send(fine)
            await ws.send(slip)
            refusal = await closed_with(ws)
            data = [line async for line in lines if line.startswith("data: ")]
        return refusal, data

    (code, reason), data = asyncio.run(scenario())
    assert code == 1008
    assert "slip.value" in reason and "finite" in reason
    events = [json.loads(line[len("data: "):]) for line in data]  # strict: NaN would not parse
    # task, worker connected, its motion, decision, the fine slip, worker gone: the bad slip is
    # not there.
    slips = [e for e in events if e.get("kind") == "slip_down"]
    assert [e["value"] for e in slips] == [-2.5]
    for line in data:
        json.loads(line[len("data: "):], parse_constant=_no_constant)


def _no_constant(name: str) -> None:
    raise AssertionError(f"the stream carried {name}, which is not JSON")


def test_binary_frames_are_closed_1003(service: ServiceThread) -> None:
    code, reason = refuse_after_hello(service, "binary-late", json.dumps(hello()).encode())
    assert code == 1003
    assert "binary" in reason


def test_a_binary_hello_is_closed_1003(service: ServiceThread) -> None:
    code, reason = refuse_hello(service, "binary-hello", json.dumps(hello()).encode())
    assert code == 1003
    assert "binary" in reason


@pytest.mark.parametrize("pad", [" ", "é"], ids=["ascii", "two-bytes-each"])
def test_an_oversized_message_is_closed_1009(service: ServiceThread, pad: str) -> None:
    padded = json.dumps({"type": "motion", "motion": "hold", "confidence": 0.5, "t": 1.0})
    # Over the limit in bytes; with two-byte characters, under it in characters.
    frame = padded[:-1] + ', "x": "' + pad * (MAX_MESSAGE_BYTES // len(pad.encode())) + '"}'
    code, reason = refuse_after_hello(service, f"too-big-{len(pad.encode())}", frame)
    assert code == 1009
    assert str(MAX_MESSAGE_BYTES) in reason


@pytest.mark.parametrize(
    ("active", "field"),
    [
        ({"decision_seq": 3, "detector": SCRIPT, "controller": None}, "hello.active.detector"),
        ({"decision_seq": 3, "detector": "made_up", "controller": None},
         "active.detector: unknown detector 'made_up'"),
        ({"decision_seq": 3, "detector": None, "controller": "made_up"},
         "active.controller: unknown controller 'made_up'"),
        ({"decision_seq": MAX_HELLO_SEQ + 1, "detector": None, "controller": None},
         "hello.active"),
        ({"decision_seq": 2**63, "detector": None, "controller": None},
         "hello.active.decision_seq"),
    ],
    ids=["script", "unknown-detector", "unknown-controller", "no-room", "2**63"],
)
def test_a_hello_with_a_bad_active_state_is_refused(
    service: ServiceThread, active: dict[str, Any], field: str
) -> None:
    robot = "hello-" + str(abs(hash(json.dumps(active))) % 10**9)
    code, reason = refuse_hello(service, robot, json.dumps(hello(active=active)))
    assert code == 1008
    assert field in reason
    assert "<" not in reason
    assert httpx.get(f"{service.url}/v1/robots/{robot}").status_code == 404  # nothing created


def test_what_the_worker_input_quotes_is_escaped(service: ServiceThread) -> None:
    # An extra field's key and a bad type are the worker's own text: escaped, never raw.
    _, reason = refuse_hello(service, "escaped-key", json.dumps({**hello(), "<b>\n": 1}))
    assert "<b>\\n" in reason and "\n" not in reason
    _, reason = refuse_hello(service, "escaped-type", json.dumps({"type": SCRIPT}))
    assert "type must be one of" in reason and "<" not in reason


def test_the_highest_hello_number_still_leaves_room(service: ServiceThread) -> None:
    async def scenario() -> dict[str, Any]:
        robot = "top"
        httpx.put(f"{service.url}/v1/robots/{robot}/task", json={"task": "pick"})
        ws = await connect(f"ws://{service.host}:{service.port}/v1/robots/{robot}/worker")
        active = {"decision_seq": MAX_HELLO_SEQ, "detector": None, "controller": None}
        await ws.send(json.dumps(hello(active=active)))
        first = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
        await ws.close()
        return dict(first)

    first = asyncio.run(scenario())
    assert first["decision_seq"] == MAX_HELLO_SEQ + 1 <= MAX_SEQ


# --- in the hub: names the service itself sent stay acceptable across a knowledge-base swap ---


class _Without:
    """The served knowledge base as a later revision that lost one detector would list it
    (decisions unchanged: only the names the hub checks against)."""

    def __init__(self, snapshot: Any, detector: str) -> None:
        import dataclasses

        self._snapshot = snapshot
        kept = tuple(d for d in snapshot.kb.detectors if d.name != detector)
        self.kb = dataclasses.replace(snapshot.kb, detectors=kept)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._snapshot, name)


def test_what_the_service_sent_is_no_stranger_after_a_swap(snapshot: Any) -> None:
    from slipkb.ontology.errors import UnknownNameError
    from slipkb.ontology.protocol import Ack, ActiveState
    from slipkb.service.fleet.hub import Hub

    hub = Hub(snapshot)
    hub.set_task("r1", "pick")
    session = hub.attach_worker("r1", Hello(motion="hold", sensors=SENSORS), register=True)
    sent = session.outbox.get_nowait().message
    assert sent is not None and sent.detector is not None
    detector = sent.detector.name
    controller = sent.controller.name if sent.controller is not None else None
    hub.swap_snapshot(_Without(snapshot, detector))
    # The ack of what was sent before the swap is taken, although the new list lacks it ...
    hub.on_ack(session, Ack(decision_seq=sent.decision_seq, detector=detector,
                            controller=controller))
    # ... and so is a reconnecting worker that still runs it ...
    active = ActiveState(decision_seq=sent.decision_seq, detector=detector, controller=controller)
    hub.attach_worker("r1", Hello(motion="hold", sensors=SENSORS, active=active))
    # ... but not on a robot that never ran it.
    with pytest.raises(UnknownNameError, match=f"unknown detector '{detector}'") as refused:
        hub.attach_worker("r2", Hello(motion="hold", sensors=SENSORS, active=active), register=True)
    assert [bad.field for bad in refused.value.names] == ["active.detector"]  # type: ignore[attr-defined]


def test_a_nan_that_got_through_anyway_is_sent_as_null() -> None:
    from slipkb.service.http.sse import sse

    text = sse("slip", {"robot": "r", "value": float("nan"), "more": [float("inf"), 1.5]}, 3)
    data = json.loads(text.split("data: ", 1)[1], parse_constant=_no_constant)
    assert data == {"robot": "r", "value": None, "more": [None, 1.5]}
