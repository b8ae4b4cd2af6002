"""The planner's clients (sync and async) against the real app in-process."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from slipkb.clients import (
    AsyncPlannerClient,
    ClientError,
    DecisionResult,
    PlannerClient,
    ProblemError,
    ServiceUnavailable,
)
from slipkb.ontology.protocol import ControllerAction, Hello, SlipMessage
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings

BASE = "http://slipkb.test"


@pytest.fixture
def app(snapshot: Any) -> FastAPI:
    return create_app(Settings(heartbeat_seconds=0.05), loader=lambda _: snapshot)


@pytest.fixture
def client(app: FastAPI) -> Iterator[PlannerClient]:
    with TestClient(app, base_url=BASE) as http:
        yield PlannerClient(BASE, http=http)


def test_sync_client_covers_every_endpoint(client: PlannerClient, snapshot: Any) -> None:
    assert client.health() == {"status": "ok"}
    assert client.ready()["kb_hash"] == snapshot.kb_hash
    assert {m["name"] for m in client.motion_contexts()} == {
        m.name for m in snapshot.kb.motion_contexts
    }
    assert {t["name"] for t in client.task_contexts()} == {
        t.name for t in snapshot.kb.task_contexts
    }
    assert {d["name"] for d in client.detectors()} == {d.name for d in snapshot.kb.detectors}
    assert {c["name"] for c in client.controllers()} == {c.name for c in snapshot.kb.controllers}
    strategies = client.strategies()
    assert strategies.current == "ranked"
    assert "expected_cost" in strategies.names

    result = client.decide("move_base", "carry", sensors=["wrench_sensor", "tactile_sensor"])
    expected = snapshot.decide("move_base", "carry", ["wrench_sensor", "tactile_sensor"])
    assert isinstance(result, DecisionResult)
    assert (result.detector, result.controller) == (expected.detector, expected.controller)
    assert result.summary == expected.explanation.summary
    assert result.raw == {**expected.to_json(), "kb_revision": None}  # the packaged KB: no history
    assert len(result.candidates) == len(expected.explanation.candidates)

    state = client.set_task("cob3", "carry")
    assert (state.robot, state.task, state.decision) == ("cob3", "carry", None)
    assert client.robot("cob3") == state
    assert [r.robot for r in client.robots()] == ["cob3"]

    reload = client.reload_kb()
    assert reload.kb_hash == reload.previous_kb_hash == snapshot.kb_hash  # nothing was edited
    assert reload.changed == ()

    change = client.set_strategy("expected_cost")
    assert (change.previous, change.strategy) == ("ranked", "expected_cost")
    assert client.decide("move_base", "carry").strategy == "expected_cost"


def test_problems_become_errors_that_name_the_field_and_valid_values(
    client: PlannerClient, snapshot: Any
) -> None:
    with pytest.raises(ProblemError) as caught:
        client.decide("fly", "carry")
    assert caught.value.status == 422
    assert caught.value.fields["motion"] == sorted(m.name for m in snapshot.kb.motion_contexts)
    assert "motion" in str(caught.value) and "move_base" in str(caught.value)
    with pytest.raises(ProblemError) as caught:
        client.robot("nobody")
    assert caught.value.status == 404
    with pytest.raises(ProblemError) as caught:
        client.set_strategy("coin_flip")
    assert "ranked" in str(caught.value)


def test_unreachable_service_is_service_unavailable() -> None:
    def refuse(request: httpx.Request) -> httpx.Response:
        raise httpx.ConnectError("connection refused", request=request)

    client = PlannerClient(BASE, http=httpx.Client(transport=httpx.MockTransport(refuse)))
    with pytest.raises(ServiceUnavailable) as caught:
        client.health()
    assert isinstance(caught.value, ClientError)
    assert isinstance(caught.value.__cause__, httpx.ConnectError)
    assert "slipkb serve" in str(caught.value)


# The stream asks for no read timeout; Starlette's TestClient warns that it ignores timeouts.
@pytest.mark.filterwarnings("ignore:You should not use the 'timeout' argument")
def test_sync_events_stream_state_then_changes(client: PlannerClient, app: FastAPI) -> None:
    client.set_task("cob3", "pick")
    hub = app.state.runtime.hub

    def later() -> None:
        for _ in range(200):  # bounded: wait until the stream is subscribed
            if hub.subscribers("cob3"):
                break
            time.sleep(0.01)
        client.set_task("cob3", "carry")

    thread = threading.Thread(target=later)
    thread.start()
    events = list(client.events("cob3", limit=1))
    thread.join(timeout=5)
    assert [e.type for e in events] == ["state", "task"]
    assert events[0].data["task"] == "pick"
    assert events[1].data["task"] == "carry"
    assert events[1].id is not None


@pytest.mark.filterwarnings("ignore:You should not use the 'timeout' argument")
def test_sync_fleet_events_stream_the_fleet_then_each_robots_changes(
    client: PlannerClient, app: FastAPI
) -> None:
    client.set_task("cob3", "pick")
    hub = app.state.runtime.hub

    def later() -> None:
        for _ in range(200):  # bounded: wait until the stream is subscribed
            if hub.fleet_subscribers():
                break
            time.sleep(0.01)
        client.set_task("r2", "carry")

    thread = threading.Thread(target=later)
    thread.start()
    events = list(client.fleet_events(limit=2))
    thread.join(timeout=5)
    assert [e.type for e in events] == ["state", "registered", "task"]
    assert events[0].data["robot"] is None
    assert [r["robot"] for r in events[0].data["robots"]] == ["cob3"]
    assert (events[2].data["robot"], events[2].data["task"]) == ("r2", "carry")


def test_async_client_and_event_subscription(app: FastAPI, snapshot: Any) -> None:
    async def scenario() -> list[Any]:
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport) as http:
                client = AsyncPlannerClient(BASE, http=http)
                assert (await client.ready())["status"] == "ready"
                result = await client.decide("grasp", "pick")
                assert result.detector == snapshot.decide("grasp", "pick").detector
                assert len(await client.detectors()) == len(snapshot.kb.detectors)
                await client.set_task("cob3", "pick")
                hub = app.state.runtime.hub
                session = hub.attach_worker(
                    "cob3", Hello(motion="grasp", sensors=["wrench_sensor", "tactile_sensor"])
                )

                async def follow() -> list[Any]:
                    return [e async for e in client.events("cob3", limit=3)]

                follower = asyncio.create_task(follow())
                for _ in range(200):
                    if hub.subscribers("cob3"):
                        break
                    await asyncio.sleep(0.01)
                # Names of the knowledge base: the hub refuses a worker's made-up ones.
                hub.on_slip(session, SlipMessage(
                    detector="force_slip_detector", kind="slip_down", value=-2.0, t=1.0
                ))
                hub.on_action(
                    session,
                    ControllerAction(
                        controller="tighten_on_slip_controller", action="tighten", grip=0.7,
                        t=1.1,
                    ),
                )
                await client.set_task("cob3", "carry")
                events = await asyncio.wait_for(follower, timeout=10)
                assert (await client.robot("cob3")).decision is not None
                with pytest.raises(ProblemError):
                    await client.set_task("cob3", "juggle")
                return events

    events = asyncio.run(scenario())
    assert [e.type for e in events] == ["state", "slip", "action", "task"]
    assert events[0].data["worker_connected"] is True
    assert events[1].data["kind"] == "slip_down"
    assert events[2].data["grip"] == pytest.approx(0.7)


def test_announce_and_cancel_a_motion(client: PlannerClient, snapshot: Any) -> None:
    client.set_task("cob3", "carry")
    state = client.announce_motion("cob3", "move_base", 3.2, source="base_controller")
    assert (state.motion, state.motion_source) == ("move_base", "command")
    assert state.motion_note == (
        "move_base commanded by base_controller for 3.2 s; not yet confirmed by the monitor")
    assert state.command is not None
    assert (state.command.motion, state.command.duration, state.command.source,
            state.command.state) == ("move_base", 3.2, "base_controller", "pending")
    assert state.decision is not None and state.decision.motion == "move_base"
    assert state.decision.summary.startswith("motion move_base commanded by base_controller")
    assert client.robot("cob3") == state
    cancelled = client.cancel_motion("cob3")
    assert cancelled.command is not None and cancelled.command.state == "ended"
    assert cancelled.motion is None  # no monitor has reported a context yet
    with pytest.raises(ProblemError) as caught:
        client.announce_motion("cob3", "fly", 1.0)
    assert caught.value.status == 422
    assert caught.value.fields["motion"] == sorted(m.name for m in snapshot.kb.motion_contexts)
    with pytest.raises(ProblemError) as caught:
        client.announce_motion("nobody", "move_base", 1.0)
    assert caught.value.status == 404


def test_async_announce_and_cancel(app: FastAPI) -> None:
    async def scenario() -> tuple[Any, Any]:
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport) as http:
                client = AsyncPlannerClient(BASE, http=http)
                await client.set_task("cob3", "pick")
                announced = await client.announce_motion("cob3", "grasp", 0.8)
                return announced, await client.cancel_motion("cob3")

    announced, cancelled = asyncio.run(scenario())
    assert (announced.motion, announced.motion_source) == ("grasp", "command")
    assert announced.command is not None and announced.command.source == "planner"
    assert cancelled.command is not None and cancelled.command.state == "ended"
