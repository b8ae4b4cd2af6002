"""A bounded fleet over real sockets: registration and removal, the maximum, pages, unknown
robots that list nobody, the hello timeout, and a restart that remembers (``--state``).

The service runs on uvicorn in a thread (:class:`ServiceThread`); workers are real WebSocket
clients (``websockets``).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from slipkb.clients import AsyncPlannerClient, PlannerClient
from slipkb.clients.errors import ProblemError
from slipkb.clients.worker_link import WorkerLink
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import open_source
from slipkb.ontology.protocol import Hello
from slipkb.service.http.server import ServerOptions, ServiceThread
from slipkb.service.http.settings import Settings
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

SENSORS = ["tactile_sensor", "wrench_sensor"]
MAX_ROBOTS = 6


@pytest.fixture
def service(snapshot: Any) -> Iterator[ServiceThread]:
    settings = Settings(host="127.0.0.1", port=0, max_robots=MAX_ROBOTS,
                        hello_timeout_seconds=0.3, heartbeat_seconds=0.2)
    with ServiceThread(settings, snapshot=snapshot, options=ServerOptions(log_level="error")) as s:
        yield s


@pytest.fixture
def http(service: ServiceThread) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"http://{service.host}:{service.port}", timeout=10) as c:
        yield c


def problem(answer: httpx.Response, status: int) -> dict[str, Any]:
    assert answer.status_code == status, answer.text
    assert answer.headers["content-type"].startswith("application/problem+json")
    body: dict[str, Any] = answer.json()
    return body


def ws_url(service: ServiceThread, robot: str) -> str:
    return f"ws://{service.host}:{service.port}/v1/robots/{robot}/worker"


async def closed_with(url: str, first: str | None) -> tuple[int | None, str]:
    """Connect, send ``first`` (nothing when None), read until the service closes."""
    async with connect(url) as ws:
        if first is not None:
            await ws.send(first)
        try:
            while True:
                await asyncio.wait_for(ws.recv(), timeout=20)
        except ConnectionClosed as exc:
            assert exc.rcvd is not None
            return exc.rcvd.code, exc.rcvd.reason
    raise AssertionError("unreachable")


def test_register_is_idempotent_and_remove_forgets(http: httpx.Client) -> None:
    new = http.put("/v1/robots/cob3")
    assert new.status_code == 201 and new.headers["location"] == "/v1/robots/cob3"
    assert new.json()["robot"] == "cob3" and new.json()["task"] is None
    assert isinstance(new.json()["registered"], float)
    again = http.put("/v1/robots/cob3")
    assert again.status_code == 200 and again.json() == new.json()
    assert http.put("/v1/robots/cob3/task", json={"task": "pick"}).json()["task"] == "pick"
    assert http.delete("/v1/robots/cob3").status_code == 204
    problem(http.get("/v1/robots/cob3"), 404)
    problem(http.delete("/v1/robots/cob3"), 404)
    assert http.get("/v1/robots").json() == {"robots": [], "next": None}


def test_an_unknown_robot_names_no_other_robot_nor_their_count(http: httpx.Client) -> None:
    for name in ["alpha", "beta", "gamma"]:
        http.put(f"/v1/robots/{name}")
    for answer in (http.get("/v1/robots/nobody"), http.delete("/v1/robots/nobody")):
        body = json.dumps(problem(answer, 404))
        assert "nobody" in body
        assert not any(name in body for name in ["alpha", "beta", "gamma"])
        assert "3" not in body  # not even how many there are


def test_the_fleet_maximum_refuses_one_more_with_409(http: httpx.Client) -> None:
    for i in range(MAX_ROBOTS):
        assert http.put(f"/v1/robots/r{i}").status_code == 201
    for answer in (http.put("/v1/robots/one-more"),
                   http.put("/v1/robots/one-more/task", json={"task": "pick"})):
        body = problem(answer, 409)
        assert body["type"].endswith("/fleet-full")
        assert f"max_robots = {MAX_ROBOTS}" in body["detail"] and "DELETE" in body["detail"]
    assert http.put("/v1/robots/r0").status_code == 200  # a registered one is no new one
    assert http.put("/v1/robots/r0/task", json={"task": "pick"}).status_code == 200
    http.delete("/v1/robots/r0")
    assert http.put("/v1/robots/one-more").status_code == 201


def test_the_robot_list_is_paged_with_next_and_a_link(http: httpx.Client) -> None:
    names = [f"p{i}" for i in range(5)]
    for name in reversed(names):
        http.put(f"/v1/robots/{name}")
    first = http.get("/v1/robots", params={"limit": 2})
    assert [r["robot"] for r in first.json()["robots"]] == ["p0", "p1"]
    assert first.json()["next"] == "p1"
    assert first.headers["link"] == '</v1/robots?limit=2&after=p1>; rel="next"'
    last = http.get("/v1/robots", params={"limit": 2, "after": "p3"})
    assert last.json() == {"robots": [http.get("/v1/robots/p4").json()], "next": None}
    assert "link" not in last.headers
    for bad in ({"limit": 0}, {"limit": 1001}, {"after": "no/slash"}):
        assert problem(http.get("/v1/robots", params=bad), 422)["errors"]


def test_both_clients_read_every_page(service: ServiceThread, http: httpx.Client) -> None:
    for i in range(MAX_ROBOTS):
        http.put(f"/v1/robots/c{i}")
    url = f"http://{service.host}:{service.port}"
    with PlannerClient(url) as client:
        assert [r.robot for r in client.robots(page_size=4)] == [f"c{i}" for i in range(6)]
        assert client.register("c0")[1] is False
        client.remove("c0")
        with pytest.raises(ProblemError) as caught:
            client.remove("c0")
        assert caught.value.status == 404

    async def listed() -> list[str]:
        async with AsyncPlannerClient(url) as client:
            return [r.robot for r in await client.robots(page_size=2)]

    assert asyncio.run(listed()) == [f"c{i}" for i in range(1, 6)]


def test_a_connection_without_hello_is_closed_after_the_timeout(service: ServiceThread) -> None:
    code, reason = asyncio.run(closed_with(ws_url(service, "silent"), None))
    assert code == 4008 and "no hello within 0.3 s" in reason


def test_removing_a_robot_closes_its_worker_and_ends_its_streams(
    service: ServiceThread, http: httpx.Client
) -> None:
    http.put("/v1/robots/gone/task", json={"task": "pick"})
    url = f"http://{service.host}:{service.port}"

    async def scenario() -> tuple[int | None, str, list[str], list[str]]:
        async with AsyncPlannerClient(url) as client, connect(ws_url(service, "gone")) as ws:
            await ws.send(Hello(motion="hold", confidence=1, sensors=SENSORS).model_dump_json())
            assert json.loads(await asyncio.wait_for(ws.recv(), 10))["type"] == "decision"

            async def stream(robot: str | None) -> list[str]:
                events = client.fleet_events(limit=2) if robot is None else client.events(robot)
                return [e.type async for e in events]

            own = asyncio.create_task(stream("gone"))  # no limit: it ends with the robot
            fleet = asyncio.create_task(stream(None))
            while service.server.call_on_hub(lambda hub: hub.subscribers()) < 2:
                await asyncio.sleep(0.02)
            await client.remove("gone")
            code, reason = None, ""
            try:
                await asyncio.wait_for(ws.recv(), 10)
            except ConnectionClosed as exc:
                assert exc.rcvd is not None
                code, reason = exc.rcvd.code, exc.rcvd.reason
            own_events = await asyncio.wait_for(own, 10)
            await client.register("after")
            return code, reason, own_events, await asyncio.wait_for(fleet, 10)

    code, reason, own_events, fleet_events = asyncio.run(scenario())
    assert code == 4010 and "removed" in reason
    assert own_events == ["state", "removed"]
    assert fleet_events == ["state", "removed", "registered"]


def test_a_hello_beyond_the_maximum_is_closed_with_4009(
    service: ServiceThread, http: httpx.Client
) -> None:
    for i in range(MAX_ROBOTS):
        http.put(f"/v1/robots/w{i}")
    hello = Hello(motion="hold", confidence=1, sensors=SENSORS).model_dump_json()
    code, reason = asyncio.run(closed_with(ws_url(service, "w-extra"), hello))
    assert code == 4009 and "max_robots" in reason
    assert http.get("/v1/robots/w-extra").status_code == 404


def test_a_restart_remembers_registrations_and_tasks(snapshot: Any, tmp_path: Path) -> None:
    state = tmp_path / "robots.sqlite3"
    settings = Settings(host="127.0.0.1", port=0, state_file=state)
    options = ServerOptions(log_level="error")
    with ServiceThread(settings, snapshot=snapshot, options=options) as first, \
            PlannerClient(f"http://{first.host}:{first.port}") as client:
        client.register("idle")
        client.set_task("cob3", "carry")
        client.set_task("r2", "pick")
        client.remove("r2")
        registered = client.robot("idle").raw["registered"]
    with ServiceThread(settings, snapshot=snapshot, options=options) as second, \
            PlannerClient(f"http://{second.host}:{second.port}") as client:
        assert [(r.robot, r.task) for r in client.robots()] == [("cob3", "carry"), ("idle", None)]
        assert client.robot("idle").raw["registered"] == registered


def test_a_removed_robots_worker_link_stops_and_registers_nothing_again(
    service: ServiceThread, http: httpx.Client, snapshot: Any
) -> None:
    http.put("/v1/robots/linked/task", json={"task": "pick"})
    worker = Worker("linked", open_source("sim:hold", kb=snapshot.kb), snapshot.kb)
    worker.setup()
    link = WorkerLink(worker, f"http://{service.host}:{service.port}", backoff_initial=0.01,
                      backoff_max=0.05)

    async def scenario() -> None:
        running = asyncio.create_task(link.run(asyncio.Event()))
        for _ in range(500):  # bounded: until the link said hello
            if service.server.call_on_hub(lambda hub: hub.robot("linked").worker_connected):
                break
            await asyncio.sleep(0.02)
        assert (await asyncio.to_thread(http.delete, "/v1/robots/linked")).status_code == 204
        await asyncio.wait_for(running, 20)  # it returns: no reconnect

    asyncio.run(scenario())
    assert link.stopped_reason.startswith("the robot was removed from the fleet")
    assert http.get("/v1/robots/linked").status_code == 404
