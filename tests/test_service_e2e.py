"""End to end over real loopback sockets: ``slipkb serve`` as a subprocess, the planner client,
a real WebSocket worker (``websockets``), a service restart that the worker converges across,
and ``POST /v1/kb/reload`` reading a knowledge base edited on disk."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from kb_fixtures import copy_kb
from processes import Service, serving
from slipkb.clients import AsyncPlannerClient, PlannerClient
from slipkb.ontology.protocol import Ack, ActiveState, Hello, MotionChange, SlipMessage
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

pytestmark = pytest.mark.e2e

SENSORS = ["tactile_sensor", "wrench_sensor"]


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    with serving(tmp_path / "serve.log", "--state", str(tmp_path / "robots.json")) as svc:
        yield svc


@pytest.fixture
def planner(service: Service) -> Iterator[PlannerClient]:
    with PlannerClient(service.url) as client:
        yield client


# Well-formed messages are built with the protocol's models, as a real worker builds them.
def hello(motion: str, active: dict[str, Any] | None = None) -> str:
    state = ActiveState.model_validate(active) if active is not None else None
    return Hello(motion=motion, confidence=0.9, sensors=SENSORS, active=state).model_dump_json()


async def receive(ws: Any) -> dict[str, Any]:
    return dict(json.loads(await asyncio.wait_for(ws.recv(), timeout=10)))


async def subscribers_become(service: Service, n: int) -> bool:
    async with httpx.AsyncClient(timeout=5) as http:
        for _ in range(100):  # bounded: 5 s
            if f"slipkb_event_subscribers {n}.0" in (await http.get(f"{service.url}/metrics")).text:
                return True
            await asyncio.sleep(0.05)
    return False


def ack(message: dict[str, Any]) -> str:
    return Ack(
        decision_seq=message["decision_seq"],
        detector=(message["detector"] or {}).get("name"),
        controller=(message["controller"] or {}).get("name"),
        detector_parameters=(message["detector"] or {}).get("parameters"),
        controller_parameters=(message["controller"] or {}).get("parameters"),
    ).model_dump_json()


def test_planner_and_worker_over_real_sockets_and_a_restart(
    service: Service, planner: PlannerClient
) -> None:
    assert planner.health() == {"status": "ok"}
    planner.set_task("cob3", "carry")
    expected = planner.decide("move_base", "carry", sensors=SENSORS)

    async def first_life() -> dict[str, Any]:
        async with (
            AsyncPlannerClient(service.url) as events_client,
            connect(f"{service.ws_url}/v1/robots/cob3/worker") as ws,
        ):
            await ws.send(hello("move_base"))
            m1 = await receive(ws)
            assert m1["detector"]["name"] == expected.detector
            assert m1["controller"]["name"] == expected.controller
            await ws.send(ack(m1))

            async def follow() -> list[Any]:
                return [e async for e in events_client.events("cob3", limit=3)]

            follower = asyncio.create_task(follow())
            assert await subscribers_become(service, 1)  # the stream is open
            slip = SlipMessage(detector=m1["detector"]["name"], kind="slip_down", value=-2.5, t=4.2)
            await ws.send(slip.model_dump_json())
            await ws.send(MotionChange(motion="hold", confidence=0.8).model_dump_json())
            m2 = await receive(ws)
            assert m2["decision_seq"] == m1["decision_seq"] + 1
            assert m2["motion"] == "hold"
            events = await asyncio.wait_for(follower, timeout=10)
            assert [e.type for e in events] == ["state", "slip", "motion", "decision"]
            assert events[1].data["kind"] == "slip_down"
            assert (events[2].data["motion"], events[2].data["source"]) == ("hold", "monitor")
            assert events[3].data["decision_seq"] == m2["decision_seq"]
            await ws.send(ack(m2))
            # The event stream ended with its limit: the service dropped the subscription.
            assert "slipkb_event_subscribers 0.0" in httpx.get(f"{service.url}/metrics").text

            # A worker sending garbage is closed; this one keeps working.
            async with connect(f"{service.ws_url}/v1/robots/other/worker") as bad:
                await bad.send("not json at all")
                with pytest.raises(ConnectionClosed) as closed:
                    await receive(bad)
                assert closed.value.rcvd is not None
                assert closed.value.rcvd.code == 1008
            await ws.send(MotionChange(motion="move_base", confidence=1.0).model_dump_json())
            m3 = await receive(ws)
            assert m3["decision_seq"] == m2["decision_seq"] + 1
            await ws.send(ack(m3))
            for _ in range(100):  # bounded: the ack is applied once the service read it
                state = planner.robot("cob3")
                if state.acknowledged and state.acknowledged.decision_seq == m3["decision_seq"]:
                    break
                await asyncio.sleep(0.05)
            assert state.acknowledged is not None
            assert state.acknowledged.decision_seq == m3["decision_seq"]
            # A stream a dashboard walks away from is dropped by the service.
            async with (
                httpx.AsyncClient(timeout=10) as http,
                http.stream("GET", f"{service.url}/v1/robots/cob3/events") as stream,
            ):
                async for line in stream.aiter_lines():
                    if line.startswith("event: state"):
                        break
            assert await subscribers_become(service, 0)

            # The service stops: an open event stream ends cleanly and does not hold up the
            # shutdown; the worker's connection ends (going away).
            async def follow_forever() -> list[Any]:
                return [e async for e in events_client.events("cob3")]

            follower = asyncio.create_task(follow_forever())
            assert await subscribers_become(service, 1)
            code, out = await asyncio.to_thread(service.stop), service.output()
            streamed = await asyncio.wait_for(follower, timeout=10)
            assert [e.type for e in streamed] == ["state"]
            assert code == 0, out
            assert "stopped" in out
            with pytest.raises(ConnectionClosed):
                await receive(ws)
            return m3

    last = asyncio.run(first_life())

    service.start()  # a restart on the same port, with the robots' tasks kept in --state
    assert planner.robot("cob3").task == "carry"

    async def second_life() -> dict[str, Any]:
        active = {
            "decision_seq": last["decision_seq"],
            "detector": last["detector"]["name"],
            "controller": last["controller"]["name"],
            "detector_parameters": last["detector"]["parameters"],
            "controller_parameters": last["controller"]["parameters"],
        }
        async with connect(f"{service.ws_url}/v1/robots/cob3/worker") as ws:
            await ws.send(hello("move_base", active=active))
            return await receive(ws)

    resync = asyncio.run(second_life())
    assert resync["decision_seq"] > last["decision_seq"]  # the numbers only grow for the worker
    assert resync["detector"]["name"] == expected.detector
    assert resync["activate"] == []  # already running: not activated again (§3.3)
    code, out = service.stop(), service.output()
    assert code == 0, out


def test_serve_reload_reads_the_edited_knowledge_base_from_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SLIPKB_OWL_CHECK", "false")  # the gate's HermiT run: test_kb_edits_api
    kb = copy_kb(tmp_path)
    with (
        serving(tmp_path / "serve.log", "--kb", str(kb)) as service,
        httpx.Client(base_url=service.url) as http,
    ):
        before = http.get("/v1/ready", timeout=1.0).json()["kb_hash"]
        assert before is not None

        with (kb / "rules" / "ranked.lp").open("a", encoding="utf-8") as f:
            f.write("% an edit that changes the content hash, not a decision\n")
        reloaded = http.post("/v1/kb/reload", timeout=30.0)
        assert reloaded.status_code == 200, reloaded.text
        assert reloaded.json()["previous_kb_hash"] == before
        assert reloaded.json()["kb_hash"] != before

        with (kb / "rules" / "ranked.lp").open("a", encoding="utf-8") as f:
            f.write("bad(X) :- .\n")
        refused = http.post("/v1/kb/reload", timeout=30.0)
        assert refused.status_code == 422
        assert "ranked.lp" in refused.text
        live = http.get("/v1/ready", timeout=5.0).json()["kb_hash"]
        assert live == reloaded.json()["kb_hash"]  # the broken edit left the old one live
