"""Running the service (``slipkb.service.http.server``): in a thread for the demo and the tests,
in the main thread of ``slipkb serve`` with its signals; and ``decide --url`` printing what the
local ``decide`` prints."""

from __future__ import annotations

import re
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from processes import SlipkbProcess
from slipkb.clients.planner import PlannerClient
from slipkb.service.http.server import Server, ServerOptions, ServiceThread
from slipkb.service.http.settings import Settings

LISTENING = re.compile(
    r"slipkb service listening on http://127\.0\.0\.1:(\d+) "
    r"\(kb [0-9a-f]{12}, strategy ranked\); Ctrl-C stops it"
)


@pytest.fixture(scope="module")
def service(snapshot: Any) -> Iterator[ServiceThread]:
    with ServiceThread(Settings(host="127.0.0.1", port=0), snapshot=snapshot) as running:
        yield running


def _follow(url: str, robot: str, started: threading.Event, seen: list[str]) -> None:
    with PlannerClient(url, timeout=10.0) as client:
        client.set_task(robot, "carry")  # a robot exists once it has a task (or a worker)
        for event in client.events(robot):
            seen.append(event.type)
            started.set()


def test_the_ready_callback_gets_the_bound_port_and_stop_ends_open_streams(
    snapshot: Any,
) -> None:
    ready: list[tuple[str, int]] = []
    service = ServiceThread(
        Settings(host="127.0.0.1", port=0),
        snapshot=snapshot,
        options=ServerOptions(log_level="error"),
        on_ready=lambda host, port: ready.append((host, port)),
    )
    assert service.port != 0  # bound before the thread starts, so the URL is known at once
    service.start()
    try:
        assert ready == [("127.0.0.1", service.port)]
        body = httpx.get(f"{service.url}/v1/ready", timeout=5.0).json()
        assert body["kb_hash"] == snapshot.kb_hash
        started, seen = threading.Event(), list[str]()
        follower = threading.Thread(
            target=_follow, args=(service.url, "cob3", started, seen), daemon=True
        )
        follower.start()
        assert started.wait(10.0), "the event stream did not start"
    finally:
        service.stop()
    # Stopping closes the hub first: the stream that would follow forever ends at once.
    follower.join(timeout=10.0)
    assert not follower.is_alive()
    assert seen == ["state"]
    assert service.server.started and service.server.received == []


def test_a_signal_asks_to_stop_and_a_second_ctrl_c_forces_it(snapshot: Any) -> None:
    server = Server(Settings(), snapshot=snapshot)
    server.handle_exit(signal.SIGTERM, None)  # before start-up: no hub to close yet
    assert server.should_exit and not server.force_exit
    server.handle_exit(signal.SIGINT, None)
    assert server.force_exit
    assert server.received == [signal.SIGTERM, signal.SIGINT]


@pytest.mark.parametrize(
    "argv",
    [
        ["--motion", "hold", "--task", "hand_over", "--sensors", "wrench_sensor"],
        ["--motion", "move_base", "--task", "carry"],
        ["--motion", "hold", "--task", "place", "--sensors", "none"],
        ["--motion", "move_arm", "--task", "pick", "--strategy", "expected_cost"],
    ],
)
def test_decide_with_url_prints_what_the_local_decide_prints(
    service: ServiceThread, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    from slipkb.clients.cli import main

    assert main(["decide", *argv]) == 0
    local = capsys.readouterr().out
    assert main(["decide", *argv, "--url", service.url]) == 0
    assert capsys.readouterr().out == local + f"(answered by {service.url})\n"


@pytest.mark.e2e
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_serve_says_where_it_listens_and_a_signal_stops_it_with_exit_0(
    sig: signal.Signals, tmp_path: Path
) -> None:
    # Port 0: the printed address comes from the socket (the ready callback), not the option.
    with SlipkbProcess(["serve", "--port", "0"], tmp_path / "serve.log") as proc:
        proc.start()
        first = proc.wait_for_output("the first line", lambda text: "\n" in text).split("\n")[0]
        match = LISTENING.fullmatch(first)
        assert match, first
        url = f"http://127.0.0.1:{match.group(1)}"
        assert httpx.get(f"{url}/v1/ready", timeout=5.0).status_code == 200
        # An open event stream must not hold up the shutdown: the signal closes the hub.
        started, seen = threading.Event(), list[str]()
        follower = threading.Thread(
            target=_follow, args=(url, "cob3", started, seen), daemon=True
        )
        follower.start()
        assert started.wait(10.0), "the event stream did not start"
        assert proc.stop(sig, timeout=20) == 0
    rest = proc.output().splitlines()[1:]
    assert rest[-1:] == [f"slipkb serve: stopped ({sig.name})"], rest
    follower.join(timeout=10.0)
    assert not follower.is_alive() and seen == ["state"]
