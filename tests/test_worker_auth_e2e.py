"""The worker channel with tokens, over real sockets: an attacker without the robot's worker
token cannot take the channel; with the token, the newest wins and the displaced one comes
back after its hold-off (it is never left off for good)."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from slipkb.clients.worker_link import WorkerLink, worker_url
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import open_source
from slipkb.ontology.protocol import Hello
from slipkb.service.access import new_token, write_tokens
from slipkb.service.http.server import ServiceThread
from slipkb.service.http.settings import Settings
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

ROBOT = "r1"
HELLO = Hello(motion="hold", sensors=["tactile_sensor", "wrench_sensor"]).model_dump_json()


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    path = tmp_path_factory.mktemp("tokens") / "tokens.json"
    records, out = [], {}
    for name, roles, robots in [
        ("legit", ["worker"], [ROBOT]), ("twin", ["worker"], [ROBOT]),
        ("other-robot", ["worker"], ["r2"]), ("planner", ["plan"], None),
        ("any-robot", ["worker"], None),
    ]:
        record, secret = new_token(name, roles, robots)
        records.append(record)
        out[name] = secret
    write_tokens(path, records)
    out["file"] = str(path)
    return out


@pytest.fixture(scope="module")
def service(snapshot: Any, secrets: dict[str, str]) -> Iterator[ServiceThread]:
    settings = Settings(host="127.0.0.1", port=0, tokens_file=Path(secrets["file"]))
    with ServiceThread(settings, snapshot=snapshot) as running:
        yield running


async def _until(what: str, check: Callable[[], bool], limit: float = 30.0) -> None:
    # A bound on how long to wait for something to happen, not a measurement.
    deadline = time.monotonic() + limit
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {limit} s: {what}")
        await asyncio.sleep(0.01)


async def _close_code(url: str, secret: str | None) -> int:
    headers = {"Authorization": f"Bearer {secret}"} if secret else {}
    async with connect(url, additional_headers=headers, proxy=None) as ws:
        try:
            await ws.send(HELLO)
            await asyncio.wait_for(ws.recv(), 10)
            await asyncio.wait_for(ws.recv(), 10)  # a decision may come before any close
        except ConnectionClosed as exc:
            assert exc.rcvd is not None
            return exc.rcvd.code
    raise AssertionError("the channel stayed open")


def _link(snapshot: Any, service: ServiceThread, secret: str, **options: Any) -> WorkerLink:
    kb = snapshot.kb
    worker = Worker(ROBOT, open_source("sim:hold", kb=kb), kb)
    worker.setup()
    return WorkerLink(worker, service.url, token=secret, backoff_initial=0.05,
                      backoff_max=0.2, **options)


def test_an_attacker_without_the_robots_worker_token_cannot_take_the_channel(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str]
) -> None:
    url = worker_url(service.url, ROBOT)

    async def scenario() -> None:
        link = _link(snapshot, service, secrets["legit"])
        stop = asyncio.Event()
        running = asyncio.create_task(link.run(stop))
        try:
            await _until("the legitimate worker connects", lambda: link.connected)
            assert await _close_code(url, None) == 4401
            assert await _close_code(url, "slipkb_deadbeef_" + "x" * 40) == 4401
            assert await _close_code(url, secrets["planner"]) == 4403
            assert await _close_code(url, secrets["other-robot"]) == 4403
            assert await _close_code(url, secrets["twin"]) == 4409
            # The legitimate worker never lost its channel.
            assert link.connected and link.connects == 1 and link.disconnects == 0
            assert service.server.call_on_hub(lambda hub: hub.connected_workers()) == 1
        finally:
            stop.set()
            await asyncio.wait_for(running, 10)

    asyncio.run(scenario())


def test_with_the_token_the_newest_wins_and_the_displaced_one_reconnects(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str]
) -> None:
    async def scenario() -> None:
        first = _link(snapshot, service, secrets["legit"], holdoff_initial=0.3,
                      holdoff_max=5.0)
        second = _link(snapshot, service, secrets["legit"], holdoff_initial=0.3,
                       holdoff_max=5.0)
        stop = asyncio.Event()
        tasks = [asyncio.create_task(first.run(stop))]
        try:
            await _until("the first worker connects", lambda: first.connected)
            tasks.append(asyncio.create_task(second.run(stop)))
            await _until("the second worker displaces the first",
                         lambda: second.connected and first.displaced == 1)
            # The displaced one holds off, then takes the channel back (and displaces the
            # second in turn): neither is left off for good.
            await _until("the first reconnects", lambda: first.connects >= 2)
            await _until("the second is displaced and comes back too",
                         lambda: second.displaced >= 1 and second.connects >= 2)
            assert first.stopped_reason is None and second.stopped_reason is None
            texts = [e.text for e in first.worker.timeline]
            assert any("replaced by another connection; reconnecting in" in t for t in texts)
        finally:
            stop.set()
            await asyncio.wait_for(asyncio.gather(*tasks), 15)

    asyncio.run(scenario())


def test_the_hold_off_grows_with_each_displacement_in_a_row(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str]
) -> None:
    link = _link(snapshot, service, secrets["legit"], holdoff_initial=1.0, holdoff_max=8.0)
    link.jitter = 0.0
    assert [link.holdoff(n) for n in range(1, 6)] == [1.0, 2.0, 4.0, 8.0, 8.0]


def test_a_refused_token_stops_the_link_with_a_reason(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str]
) -> None:
    link = _link(snapshot, service, secrets["other-robot"])
    asyncio.run(asyncio.wait_for(link.run(asyncio.Event()), 20))
    assert link.stopped_reason is not None and "code 4403" in link.stopped_reason


class _Standby:
    """A loopback port that listens but never answers: where a second service would be. The
    kernel completes the TCP handshake of whoever connects, so :meth:`contacted` tells whether
    the link tried it."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"

    def contacted(self) -> bool:
        self.sock.setblocking(False)
        try:
            conn, _ = self.sock.accept()
        except BlockingIOError:
            return False
        conn.close()
        return True

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def standby() -> Iterator[_Standby]:
    port = _Standby()
    yield port
    port.close()


def test_a_refused_token_does_not_move_the_link_to_the_next_service(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str], standby: _Standby
) -> None:
    # Another replica would refuse the same token: moving on would only hammer them all.
    kb = snapshot.kb
    worker = Worker(ROBOT, open_source("sim:hold", kb=kb), kb)
    worker.setup()
    link = WorkerLink(worker, [service.url, standby.url], token=secrets["other-robot"])
    asyncio.run(asyncio.wait_for(link.run(asyncio.Event()), 20))
    assert link.stopped_reason is not None and "code 4403" in link.stopped_reason
    assert link.hops == 0 and not standby.contacted()


def test_a_displaced_worker_holds_off_on_the_same_service(
    snapshot: Any, service: ServiceThread, secrets: dict[str, str], standby: _Standby
) -> None:
    # 4409 (another token's worker holds the robot) says the service is there: the link
    # waits its hold-off and comes back to it, not to the next service.
    async def scenario() -> None:
        holder = _link(snapshot, service, secrets["legit"])
        kb = snapshot.kb
        worker = Worker(ROBOT, open_source("sim:hold", kb=kb), kb)
        worker.setup()
        twin = WorkerLink(worker, [service.url, standby.url], token=secrets["twin"],
                          holdoff_initial=0.05, holdoff_max=5.0)
        stop = asyncio.Event()
        tasks = [asyncio.create_task(holder.run(stop))]
        try:
            await _until("the holder connects", lambda: holder.connected)
            tasks.append(asyncio.create_task(twin.run(stop)))
            await _until("the twin is refused three times in a row", lambda: twin.displaced >= 3)
            assert twin.hops == 0 and twin.connects >= 3 and holder.connects == 1
        finally:
            stop.set()
            await asyncio.wait_for(asyncio.gather(*tasks), 15)

    asyncio.run(scenario())
    assert not standby.contacted()


def test_only_a_worker_token_bound_to_a_robot_registers_it(
    service: ServiceThread, secrets: dict[str, str]
) -> None:
    # An unbound worker token serves the robots the fleet has, but cannot grow the fleet.
    import httpx

    url = worker_url(service.url, "r9")
    assert asyncio.run(_close_code(url, secrets["any-robot"])) == 4004
    answer = httpx.put(f"{service.url}/v1/robots/r9",
                       headers={"Authorization": f"Bearer {secrets['planner']}"})
    assert answer.status_code == 201, answer.text

    async def served() -> None:
        headers = {"Authorization": f"Bearer {secrets['any-robot']}"}
        async with connect(url, additional_headers=headers, proxy=None) as ws:
            await ws.send(HELLO)
            await ws.send('{"type": "sensors", "sensors": ["tactile_sensor"], "t": 1.0}')
            await asyncio.sleep(0.2)
            assert service.server.call_on_hub(lambda hub: hub.robot("r9").worker_connected)

    asyncio.run(served())
