"""The worker's connection: URLs, the backoff schedule, and stepping on without a service."""

from __future__ import annotations

import asyncio
import socket

import pytest
from slipkb.clients.errors import ClientError
from slipkb.clients.worker_link import WorkerLink, run_worker, service_urls, worker_url
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sources import open_source


@pytest.fixture(scope="module")
def kb(snapshot):
    return snapshot.kb


@pytest.mark.parametrize(
    ("url", "ws"),
    [
        ("http://127.0.0.1:8000", "ws://127.0.0.1:8000/v1/robots/r%201/worker"),
        ("https://svc.example:443/base/", "wss://svc.example:443/base/v1/robots/r%201/worker"),
        ("ws://127.0.0.1:9", "ws://127.0.0.1:9/v1/robots/r%201/worker"),
    ],
)
def test_worker_url(url, ws):
    assert worker_url(url, "r 1") == ws


@pytest.mark.parametrize("url", ["127.0.0.1:8000", "ftp://host", "http://"])
def test_a_bad_service_url_says_what_is_expected(url):
    with pytest.raises(ClientError, match="expected http://HOST:PORT"):
        worker_url(url, "r1")


def test_backoff_doubles_is_capped_and_jittered(kb):
    worker = Worker("r1", open_source("sim:hold", kb=kb), kb)
    link = WorkerLink(worker, "http://127.0.0.1:1", backoff_initial=0.1, backoff_max=2.0,
                      jitter=0.2)
    delays = [[link.backoff(a) for _ in range(50)] for a in range(8)]
    for attempt, ds in enumerate(delays):
        base = min(2.0, 0.1 * 2**attempt)
        assert all(0.8 * base <= d <= 1.2 * base for d in ds)
        assert len(set(ds)) > 1  # jittered
    assert max(delays[-1]) <= 2.4


def test_the_worker_steps_on_while_the_service_is_away(kb):
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    worker = Worker("r1", open_source("sim:carry", kb=kb), kb)
    worker.setup()
    link = WorkerLink(worker, f"http://127.0.0.1:{port}", backoff_initial=0.01, backoff_max=0.05)
    asyncio.run(run_worker(worker, link, realtime=False, duration=3.0))
    assert worker.t == pytest.approx(3.0)
    assert link.connects == 0
    assert sum("cannot connect" in e.text for e in worker.timeline) >= 1
    assert worker.motion is not None  # the motion monitor ran all along


def _dead_port() -> int:
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("http://127.0.0.1:1,ftp://host", r"service URL 2 of 2 in 'http://127.0.0.1:1,ftp://host':"
         r" service URL 'ftp://host': expected http://HOST:PORT"),
        ("http://127.0.0.1:1,", r"service URL 2 of 2 in 'http://127.0.0.1:1,' is empty"),
        ("http://a:1,http://b:2,http://a:1/", r"service URL 3 of 3 .*'http://a:1/' is given twice"),
        ("127.0.0.1:8000", r"^service URL in '127.0.0.1:8000': service URL '127.0.0.1:8000'"),
    ],
)
def test_a_bad_service_list_names_the_bad_item(text, message):
    with pytest.raises(ClientError, match=message):
        service_urls(text)


def test_a_service_list_keeps_its_order():
    assert service_urls("http://a:1, https://b:2/base") == ["http://a:1", "https://b:2/base"]
    assert service_urls(["ws://a:1"]) == ["ws://a:1"]


def test_with_several_services_the_next_is_tried_at_once_and_backoff_waits_for_a_round(kb):
    # Both services are away: the link moves from the first to the second at once, backs off
    # only after both failed, then goes round again; it never hammers (each round waits).
    ports = [_dead_port(), _dead_port()]
    worker = Worker("r1", open_source("sim:hold", kb=kb), kb)
    worker.setup()
    said: list[str] = []
    link = WorkerLink(worker, [f"http://127.0.0.1:{p}" for p in ports], backoff_initial=0.02,
                      backoff_max=0.05, jitter=0.0, on_status=said.append)
    assert link.url == f"ws://127.0.0.1:{ports[0]}/v1/robots/r1/worker"

    async def scenario() -> None:
        stop = asyncio.Event()
        running = asyncio.create_task(link.run(stop))
        while sum("reconnecting in" in text for text in said) < 3:
            await asyncio.sleep(0.005)
        stop.set()
        await asyncio.wait_for(running, 5)

    asyncio.run(scenario())
    a, b = (f"ws://127.0.0.1:{p}/v1/robots/r1/worker" for p in ports)
    expected = [
        f"link: cannot connect to {a}: ", f"link: {a} is away; moving to the next service, {b}",
        f"link: cannot connect to {b}: ", "link: all 2 services are away; reconnecting in",
        f"link: cannot connect to {a}: ", f"link: {a} is away; moving to the next service, {b}",
    ]
    assert len(said) >= 6 and all(
        text.startswith(start) for text, start in zip(said, expected, strict=False)
    ), said
    assert f"reconnecting in 0.02 s to {a} (round 1)" in said[3]
    assert f"moving to the next service, {b}, now" in said[1]
    assert link.hops >= 4 and link.connects == 0
