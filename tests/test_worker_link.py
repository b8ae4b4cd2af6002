"""The worker's connection: URLs, the backoff schedule, and stepping on without a service."""

from __future__ import annotations

import asyncio
import socket

import pytest
from slipkb.clients.errors import ClientError
from slipkb.clients.worker_link import WorkerLink, run_worker, worker_url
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
