"""Replicas on one PostgreSQL store: what one is told reaches the workers of the others.

Real ``slipkb serve --store postgresql://...`` processes on real sockets, a real throwaway
PostgreSQL (``tests/postgres.py``), workers over real WebSockets.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from postgres import postgres_server, postgres_url  # noqa: F401 -- fixtures
from processes import Service
from slipkb.ontology.protocol import Hello
from websockets.asyncio.client import ClientConnection, connect

pytestmark = pytest.mark.e2e

SENSORS = ["tactile_sensor", "wrench_sensor"]
# Tactile first for hold moves hold/carry from the force detector to the tactile one.
HOLD_TACTILE = [
    {"op": "set_detector_rank", "detector": "tactile_slip_detector", "motion": "hold",
     "rank": 1},
    {"op": "set_detector_rank", "detector": "combined_slip_detector", "motion": "hold",
     "rank": 3},
]
# Tactile first while the base moves (valid on its own, as HOLD_TACTILE is).
MOVE_BASE_TACTILE = [
    {"op": "set_detector_rank", "detector": "tactile_slip_detector", "motion": "move_base",
     "rank": 1},
    {"op": "set_detector_rank", "detector": "combined_slip_detector", "motion": "move_base",
     "rank": 2},
    {"op": "remove_case", "name": "move_base_hand_over_picks_combined"},
]


def replica(tmp_path: Path, url: str, name: str, *more: str) -> Service:
    return Service(tmp_path / f"{name}.log", "--store", url, "--replica", name, *more)


@pytest.fixture(autouse=True)
def _no_owl_check(monkeypatch: pytest.MonkeyPatch) -> None:
    # HermiT's check of every edit is not what these tests are about, and two of them at once
    # take more than the sandbox's 30 s on a busy 2-core machine.
    monkeypatch.setenv("SLIPKB_OWL_CHECK", "false")


@pytest.fixture
def two(tmp_path: Path, postgres_url: str) -> Iterator[tuple[Service, Service]]:  # noqa: F811
    a, b = replica(tmp_path, postgres_url, "a"), replica(tmp_path, postgres_url, "b")
    with a, b:
        a.start()  # the first imports the packaged knowledge base as revision 1
        b.start()
        yield a, b


async def until(check: Any, what: str, timeout: float = 10.0) -> None:
    """Poll ``check()`` until true; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not check():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.05)


async def next_decision(ws: ClientConnection, timeout: float = 10.0) -> dict[str, Any]:
    """The next decision pushed on ``ws`` (other messages, such as commands, are skipped)."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no decision within {timeout:g} s")
        message = json.loads(await asyncio.wait_for(ws.recv(), timeout=left))
        if message["type"] == "decision":
            return dict(message)


def test_a_task_set_on_one_replica_reaches_the_worker_on_the_other(
    two: tuple[Service, Service],
) -> None:
    a, b = two

    async def run() -> tuple[dict[str, Any], list[dict[str, Any]]]:
        async with connect(f"{b.ws_url}/v1/robots/cob3/worker") as ws:
            await ws.send(Hello(motion="hold", confidence=0.9, sensors=SENSORS).model_dump_json())
            # The hello registered the robot on B; A has it once B's row is committed.
            await until(lambda: httpx.get(f"{a.url}/v1/robots/cob3").status_code == 200,
                        "A to see the robot B registered")
            said = httpx.put(f"{a.url}/v1/robots/cob3/task", json={"task": "carry"})
            assert said.status_code == 200, said.text
            pushed = await next_decision(ws)
            # Reads on either replica show the robot, with the replica holding its worker.
            await until(lambda: httpx.get(f"{a.url}/v1/robots/cob3").json()["worker_replica"]
                        == "b", "A to show the worker on B")
            shown = [httpx.get(f"{s.url}/v1/robots/cob3").json() for s in (a, b)]
            return pushed, shown

    pushed, shown = asyncio.run(run())
    assert (pushed["motion"], pushed["task"]) == ("hold", "carry")
    assert pushed["detector"]["name"] == httpx.post(
        f"{a.url}/v1/decide", json={"motion": "hold", "task": "carry", "sensors": SENSORS}
    ).json()["detector"]
    for robot in shown:
        assert (robot["task"], robot["worker_connected"], robot["worker_replica"]) == (
            "carry", True, "b"), robot
    # Once the worker is gone, neither shows it connected.
    for service in (a, b):
        asyncio.run(until(lambda s=service: not httpx.get(  # type: ignore[misc]
            f"{s.url}/v1/robots/cob3").json()["worker_connected"], "the worker to be gone"))


def test_a_knowledge_base_change_on_one_replica_is_served_by_the_other(
    two: tuple[Service, Service],
) -> None:
    a, b = two
    assert httpx.put(f"{b.url}/v1/robots/cob3/task", json={"task": "carry"}).status_code == 200

    async def run() -> tuple[dict[str, Any], dict[str, Any]]:
        async with connect(f"{a.ws_url}/v1/robots/cob3/worker") as ws:
            await ws.send(Hello(motion="hold", confidence=0.9, sensors=SENSORS).model_dump_json())
            first = await next_decision(ws)
            etag = httpx.get(f"{b.url}/v1/kb").headers["etag"]
            changed = httpx.post(f"{b.url}/v1/kb/changes", json={"changes": HOLD_TACTILE},
                                 headers={"If-Match": etag, "X-Slipkb-Author": "ana"},
                                 timeout=120)
            assert changed.status_code == 200, changed.text
            return first, await next_decision(ws, timeout=60)

    first, second = asyncio.run(run())
    assert (first["detector"]["name"], first["kb_revision"]) != ("tactile_slip_detector", 2)
    assert (second["detector"]["name"], second["kb_revision"]) == ("tactile_slip_detector", 2)
    ready_a, ready_b = (httpx.get(f"{s.url}/v1/ready").json() for s in (a, b))
    assert ready_a["kb_revision"] == ready_b["kb_revision"] == 2
    assert ready_a["kb_hash"] == ready_b["kb_hash"]
    assert [r["author"] for r in httpx.get(f"{a.url}/v1/kb/revisions").json()["revisions"]] == [
        "ana", "slipkb"]


def test_two_editors_on_two_replicas_cannot_both_win(two: tuple[Service, Service]) -> None:
    a, b = two
    etag = httpx.get(f"{a.url}/v1/kb").headers["etag"]
    assert httpx.get(f"{b.url}/v1/kb").headers["etag"] == etag

    async def edit(service: Service, changes: list[dict[str, Any]]) -> httpx.Response:
        async with httpx.AsyncClient(timeout=120) as client:
            return await client.post(
                f"{service.url}/v1/kb/changes", json={"changes": changes},
                headers={"If-Match": etag, "X-Slipkb-Author": service.args[-1]})

    async def race() -> list[httpx.Response]:
        # Each change is valid on its own against the revision both editors saw.
        return list(await asyncio.gather(edit(a, HOLD_TACTILE), edit(b, MOVE_BASE_TACTILE)))

    answers = asyncio.run(race())
    assert sorted(r.status_code for r in answers) == [200, 412], [r.text for r in answers]
    winner = next(r for r in answers if r.status_code == 200).json()
    revisions = httpx.get(f"{b.url}/v1/kb/revisions").json()["revisions"]
    assert [r["kb_revision"] for r in revisions] == [2, 1]
    assert revisions[0]["kb_hash"] == winner["kb_hash"]


def test_a_strategy_swap_on_one_replica_is_the_fleets(two: tuple[Service, Service]) -> None:
    a, b = two
    strategies = httpx.get(f"{a.url}/v1/strategies").json()["strategies"]
    current = httpx.get(f"{a.url}/v1/ready").json()["strategy"]
    other = next(s["name"] if isinstance(s, dict) else s for s in strategies
                 if (s["name"] if isinstance(s, dict) else s) != current)
    assert httpx.put(f"{a.url}/v1/strategy", json={"strategy": other}).status_code == 200
    deadline = time.monotonic() + 10
    while httpx.get(f"{b.url}/v1/ready").json()["strategy"] != other:
        assert time.monotonic() < deadline, "B kept its strategy"
        time.sleep(0.05)


def test_a_postgresql_restart_leaves_decisions_served_and_writes_refused_until_it_is_back(
    tmp_path: Path,
) -> None:
    import tempfile

    from postgres import binaries, cluster, fresh_database
    from slipkb.ontology.protocol import MotionChange

    if binaries() is None:
        from interop import missing

        missing("PostgreSQL", "sudo apt-get install postgresql")
    # A server of this test's own: it is stopped and started again.
    with cluster(Path(tempfile.mkdtemp(prefix="slipkb-postgres-restart-"))) as server:
        url = fresh_database(server.url)
        with replica(tmp_path, url, "a") as a:
            a.start()
            assert httpx.put(f"{a.url}/v1/robots/cob3/task",
                             json={"task": "carry"}).status_code == 200

            async def run() -> None:
                async with connect(f"{a.ws_url}/v1/robots/cob3/worker") as ws:
                    await ws.send(Hello(motion="hold", confidence=0.9,
                                        sensors=SENSORS).model_dump_json())
                    await next_decision(ws)
                    server.stop("fast")
                    deadline = time.monotonic() + 10
                    while httpx.get(f"{a.url}/v1/ready").json()["store"] != "unavailable":
                        assert time.monotonic() < deadline, "the replica never noticed"
                        await asyncio.sleep(0.05)
                    # Reads and pushes go on.
                    assert httpx.get(f"{a.url}/v1/robots/cob3").json()["task"] == "carry"
                    await ws.send(MotionChange(motion="move_base", confidence=0.8,
                                               t=1.0).model_dump_json())
                    pushed = await next_decision(ws)
                    assert (pushed["motion"], pushed["task"]) == ("move_base", "carry")
                    # Writes are refused, saying why, and change nothing.
                    refused = httpx.put(f"{a.url}/v1/robots/cob3/task",
                                        json={"task": "hand_over"})
                    assert refused.status_code == 503, refused.text
                    assert refused.json()["type"].endswith("/store-unavailable")
                    assert "Retry-After" in refused.headers
                    assert httpx.get(f"{a.url}/v1/robots/cob3").json()["task"] == "carry"

                    server.start()
                    deadline = time.monotonic() + 20
                    while httpx.get(f"{a.url}/v1/ready").json()["store"] != "ok":
                        assert time.monotonic() < deadline, "the replica never caught up"
                        await asyncio.sleep(0.1)
                    again = httpx.put(f"{a.url}/v1/robots/cob3/task", json={"task": "hand_over"})
                    assert again.status_code == 200, again.text
                    after = await next_decision(ws)
                    assert (after["motion"], after["task"]) == ("move_base", "hand_over")

            asyncio.run(run())


def test_workers_n_runs_n_replicas_on_one_port(tmp_path: Path,
                                               postgres_url: str) -> None:  # noqa: F811
    with Service(tmp_path / "serve.log", "--store", postgres_url, "--replica", "edge",
                 "--workers", "2") as service:
        service.start()
        deadline = time.monotonic() + 30
        while True:
            answer = httpx.get(f"{service.url}/v1/replicas")
            assert answer.status_code == 200, answer.text
            listed = answer.json()
            alive = sorted(r["replica"] for r in listed["replicas"] if r["alive"])
            if alive == ["edge-1", "edge-2"]:
                break
            assert time.monotonic() < deadline, listed
            time.sleep(0.1)
        assert listed["replica"] in alive  # whichever the kernel gave this connection
        assert service.stop() == 0
    assert "2 replicas (edge-1 .. edge-2)" in service.output()


def test_kill_9_of_a_replica_loses_no_acknowledged_change_and_its_worker_is_served_by_another(
    tmp_path: Path, postgres_url: str,  # noqa: F811
) -> None:
    import signal

    from processes import served_by, wait_for, worker_process
    from slipkb.clients.planner import PlannerClient

    robot = "failover_robot"
    a, b = replica(tmp_path, postgres_url, "a"), replica(tmp_path, postgres_url, "b")
    with a, b, PlannerClient(a.url, timeout=5.0) as on_a, \
            PlannerClient(b.url, timeout=5.0) as on_b:
        a.start()
        b.start()
        on_a.set_task(robot, "hand_over")
        with worker_process(tmp_path / "worker.log", robot, [a.url, b.url]) as worker:
            worker.start()
            wait_for("the worker to run A's decision", served_by(on_a, robot, task="hand_over"))
            wait_for("B to show the worker on A", lambda: httpx.get(
                f"{b.url}/v1/robots/{robot}").json()["worker_replica"] == "a")
            # Acknowledged by A, then A is killed at once: the change is B's to serve.
            on_a.set_task(robot, "carry")
            killed = time.monotonic()
            assert a.stop(signal.SIGKILL) == -signal.SIGKILL

            def served_by_b() -> bool:
                # By the task: the simulated world's motion (and so the detector) moves on.
                shown = httpx.get(f"{b.url}/v1/robots/{robot}").json()
                return bool(shown["worker_replica"] == "b" and shown["decision"]
                            and shown["decision"]["task"] == "carry")

            wait_for("B to serve the worker", served_by_b, timeout=30.0, interval=0.02)
            served = time.monotonic() - killed
            wait_for("the worker to run B's decision", served_by(on_b, robot, task="carry"),
                     timeout=30.0, interval=0.02)
            converged = time.monotonic() - killed
            print(f"replica failover: B serves the worker {served:.3f} s after kill -9 of A, "
                  f"the worker runs B's decision after {converged:.3f} s")
            assert served <= 2.0, worker.output()
            assert on_b.robot(robot).task == "carry"
