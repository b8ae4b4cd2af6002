"""The bus between replicas on a real PostgreSQL: a replica is available (takes writes) only
once it has caught up with the store, and hears the others' news but not its own."""

from __future__ import annotations

import threading
import time

import psycopg
import pytest
from postgres import postgres_server, postgres_url  # noqa: F401
from slipkb.service.replicas.bus import RETRY_SECONDS, Bus, News
from slipkb.service.replicas.database import StoreUnavailable, notify


@pytest.fixture
def database(request: pytest.FixtureRequest) -> str:
    """A fresh, empty database (``postgres_url``, under a name no import shadows)."""
    return str(request.getfixturevalue("postgres_url"))


def _wait(condition: threading.Event, seconds: float = 10.0) -> None:
    assert condition.wait(seconds), "the bus never got there"


def test_a_replica_is_available_only_once_its_catch_up_succeeded(database: str) -> None:
    attempts: list[float] = []
    failed, caught_up = threading.Event(), threading.Event()
    seen_while_catching_up: list[bool] = []
    bus: Bus

    def on_state(up: bool) -> None:
        if not up:
            return
        seen_while_catching_up.append(bus.available)
        attempts.append(time.monotonic())
        if len(attempts) == 1:
            failed.set()
            raise StoreUnavailable("the store went again during the catch-up")
        caught_up.set()

    bus = Bus(database, "a", deliver=lambda news: None, on_state=on_state)
    bus.start()
    try:
        _wait(failed)
        assert not bus.available  # a failed catch-up does not make the replica available
        _wait(caught_up)
        deadline = time.monotonic() + 5
        while not bus.available:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        # Tried again on a new connection, after the bus's pause.
        assert len(attempts) == 2 and attempts[1] - attempts[0] >= RETRY_SECONDS * 0.9
        assert seen_while_catching_up == [False, False]
    finally:
        bus.close()


def test_news_of_the_others_arrive_and_its_own_do_not(database: str) -> None:
    heard: list[News] = []
    arrived, listening = threading.Event(), threading.Event()

    def deliver(news: News) -> None:
        heard.append(news)
        arrived.set()

    bus = Bus(database, "a", deliver=deliver,
              on_state=lambda up: listening.set() if up else None)
    bus.start()
    try:
        _wait(listening)
        with psycopg.connect(database, autocommit=True) as conn:
            with conn.transaction():
                notify(conn, "a", "robots", robots=["mine"])
            with conn.transaction():
                notify(conn, "b", "robots", robots=["r1"])
        _wait(arrived)
        time.sleep(0.2)  # the own news, had it been delivered, came first
        assert heard == [{"replica": "b", "kind": "robots", "robots": ["r1"]}]
    finally:
        bus.close()
