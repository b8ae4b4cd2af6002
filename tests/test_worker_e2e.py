"""End to end on loopback: a ``slipkb serve`` process, a ``slipkb worker`` process on the
closed-loop simulated world, and the planner client. Faults: the worker's connection is cut by
a proxy, the service is restarted, a sensor stream stops; each converges to the right decision.
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from processes import Service, SlipkbProcess, Started, serving, wait_for
from slipkb.clients.planner import PlannerClient

pytestmark = pytest.mark.e2e

ROBOT = "e2e_robot"

StartWorker = Callable[..., SlipkbProcess]  # (service url, source spec, log name) -> worker


class Proxy:
    """A loopback TCP proxy whose :meth:`cut` drops every connection through it."""

    def __init__(self, target_port: int) -> None:
        self.target = ("127.0.0.1", target_port)
        self.server = socket.socket()
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(16)
        self.server.settimeout(0.2)
        self.port = self.server.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.accepted = 0
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target, timeout=2)
            except OSError:
                client.close()
                continue
            self.accepted += 1
            with self._lock:
                self._socks += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket) -> None:
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        # Stop accepting first, so no connection is added after the sockets are closed.
        self._stop.set()
        self._thread.join(timeout=2)
        self.cut()
        self.server.close()


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    with serving(tmp_path / "serve.log") as svc:
        yield svc


@pytest.fixture
def client(service: Service) -> Iterator[PlannerClient]:
    with PlannerClient(service.url, timeout=5.0) as planner:
        yield planner


@pytest.fixture
def proxy(service: Service) -> Iterator[Proxy]:
    """A proxy in front of the service; closed after the workers are stopped (a test asks for
    it before ``start_worker``, so it is torn down after)."""
    through = Proxy(service.port)
    try:
        yield through
    finally:
        through.close()


@pytest.fixture
def start_worker(tmp_path: Path) -> Iterator[StartWorker]:
    """Starts ``slipkb worker`` processes (output in ``tmp_path/NAME.log``); all are stopped
    and reaped when the test ends, before the service is."""
    with Started(tmp_path) as started:

        def start(url: str, source: str, name: str = "worker") -> SlipkbProcess:
            return started.start(["worker", "--robot", ROBOT, "--source", source, "--service",
                                  url, "--realtime", "--duration", "90"], name)

        yield start


def settled(client: PlannerClient, motion: str, task: str, detector: str | None,
            sensors: list[str] | None = None, after_seq: int = 0) -> Callable[[], bool]:
    """The robot's decision is ``detector`` for this context and its worker runs it."""

    def check() -> bool:
        state = client.robot(ROBOT)
        ack = state.acknowledged
        return (
            state.worker_connected
            and state.motion == motion
            and state.task == task
            and (sensors is None or list(state.sensors or ()) == sensors)
            and state.decision is not None
            and state.decision.detector == detector
            and ack is not None
            and ack.decision_seq == state.decision_seq
            and ack.decision_seq > after_seq
            and ack.detector == detector
        )

    return check


def test_worker_converges_across_a_cut_connection_and_a_service_restart(
    service: Service, snapshot: Any, client: PlannerClient, proxy: Proxy,
    start_worker: StartWorker,
) -> None:
    worker = start_worker(proxy.url, "sim:hold")
    client.set_task(ROBOT, "carry")
    carry = snapshot.decide("hold", "carry").detector
    wait_for("hold/carry to be acknowledged", settled(client, "hold", "carry", carry))
    before = client.robot(ROBOT).decision_seq

    # 1. The connection is cut; the planner changes the task while the worker is away.
    proxy.cut()
    wait_for("the service to see the worker gone",
             lambda: not client.robot(ROBOT).worker_connected, timeout=20)
    client.set_task(ROBOT, "hand_over")
    hand_over = snapshot.decide("hold", "hand_over").detector
    assert hand_over != carry
    wait_for("hold/hand_over after the reconnect",
             settled(client, "hold", "hand_over", hand_over, after_seq=before))
    assert proxy.accepted >= 2
    middle = client.robot(ROBOT).decision_seq

    # 2. The service restarts (and forgets the task); the planner sets it again.
    port = service.url.rsplit(":", 1)[1]
    service.stop()
    service.start()
    assert service.url.endswith(port)
    wait_for("the worker to reconnect after the restart",
             lambda: client.robot(ROBOT).worker_connected)
    client.set_task(ROBOT, "hand_over")
    wait_for("hold/hand_over after the restart",
             settled(client, "hold", "hand_over", hand_over, after_seq=middle))
    assert worker.alive(), worker.output()
    log = worker.output()
    assert log.count("link: connected") >= 3
    assert "reconnecting" in log
    # The worker's hello told the restarted service what runs (names and parameters), so the
    # decision after the restart activated nothing: the hub decides, the worker obeyed.
    decisions = [line for line in log.splitlines() if "decision #" in line]
    assert decisions and "(kept active)" in decisions[-1], log


def test_a_stopped_sensor_stream_gets_a_decision_that_does_not_need_it(
    service: Service, snapshot: Any, client: PlannerClient, start_worker: StartWorker
) -> None:
    worker = start_worker(service.url, "sim:hold?stop=tactile_sensor@7")
    client.set_task(ROBOT, "hand_over")
    both = snapshot.decide("hold", "hand_over")
    assert "tactile_sensor" in snapshot.kb.detector(both.detector).sensors
    wait_for("hold/hand_over with both sensors",
             settled(client, "hold", "hand_over", both.detector,
                     sensors=["tactile_sensor", "wrench_sensor"]))
    without = snapshot.decide("hold", "hand_over", ["wrench_sensor"])
    assert without.detector is not None
    assert "tactile_sensor" not in snapshot.kb.detector(without.detector).sensors
    wait_for("a decision without the tactile sensor",
             settled(client, "hold", "hand_over", without.detector,
                     sensors=["wrench_sensor"]))
    state = client.robot(ROBOT)
    assert state.decision is not None
    assert state.decision.controller == without.controller
    assert "tactile_sensor stopped" in worker.output()


def test_a_replaced_worker_holds_off_and_comes_back_without_a_fight(
    service: Service, snapshot: Any, client: PlannerClient, start_worker: StartWorker
) -> None:
    # A displaced worker is never left off for good (it may be the legitimate one, pushed
    # off by a stale twin), but it waits a growing hold-off first, so two workers of one
    # robot take long turns instead of fighting; the robot always has one of them.
    first = start_worker(service.url, "sim:hold", "first")
    client.set_task(ROBOT, "carry")
    detector = snapshot.decide("hold", "carry").detector
    wait_for("the first worker to run hold/carry", settled(client, "hold", "carry", detector))
    second = start_worker(service.url, "sim:hold", "second")
    wait_for("the first worker to be told it was replaced",
             lambda: "replaced by a newer worker" in first.output())
    holdoffs = re.findall(r"replaced by another connection; reconnecting in ([0-9.]+) s",
                          first.output())
    assert holdoffs and float(holdoffs[0]) >= 0.8 * 1.0, first.output()  # 1 s +-20 %
    wait_for("the first worker to come back after its hold-off",
             lambda: first.output().count("link: connected") == 2)
    wait_for("the second worker, displaced in turn, to hold off too",
             lambda: "replaced by another connection; reconnecting in" in second.output())
    assert first.alive() and second.alive()
    wait_for("the robot to run hold/carry with a worker connected",
             settled(client, "hold", "carry", detector))
    assert client.robot(ROBOT).worker_connected


def test_a_dead_wrench_gets_a_decision_without_it_within_one_push_and_force_back(
    service: Service, snapshot: Any, client: PlannerClient, start_worker: StartWorker
) -> None:
    # The simulated wrench sends zeros (a dead sensor) from 8 s to 14 s: frames keep coming,
    # so only the worker's health check can tell; the robot's event stream is followed live.
    events: list[Any] = []

    def follow() -> None:
        with contextlib.suppress(Exception), PlannerClient(service.url, timeout=30.0) as reader:
            for event in reader.events(ROBOT):
                events.append(event)

    threading.Thread(target=follow, daemon=True).start()
    worker = start_worker(service.url, "sim:hold?dead=wrench_sensor@8-14")
    client.set_task(ROBOT, "pick")
    both = snapshot.decide("hold", "pick")
    assert "wrench_sensor" in snapshot.kb.detector(both.detector).sensors
    wait_for("hold/pick with both sensors",
             settled(client, "hold", "pick", both.detector,
                     sensors=["tactile_sensor", "wrench_sensor"]))
    without = snapshot.decide("hold", "pick", ["tactile_sensor"])
    assert without.detector is not None
    assert "wrench_sensor" not in snapshot.kb.detector(without.detector).sensors
    wait_for("a decision without the dead wrench",
             settled(client, "hold", "pick", without.detector, sensors=["tactile_sensor"]))
    reason = client.robot(ROBOT).raw["sensor_health"]["wrench_sensor"]
    assert "every value is 0.0" in reason and "dead or unplugged?" in reason
    wait_for("the force detector back once the wrench recovers",
             settled(client, "hold", "pick", both.detector,
                     sensors=["tactile_sensor", "wrench_sensor"]))
    assert client.robot(ROBOT).raw["sensor_health"] == {}
    assert "wrench_sensor not healthy: wrench_sensor: every value is 0.0" in worker.output()
    # Within one push: the first decision after the wrench was reported unhealthy runs without
    # it, and the first after it recovered brings the force detector back.

    def stream() -> list[tuple[str, Any]]:
        return [(e.type, e.data) for e in list(events) if e.type in ("sensors", "decision")]

    def recovered_and_decided() -> bool:
        # The robot's state changes before its events reach the stream: wait for them.
        seen = stream()
        dead = [i for i, (kind, data) in enumerate(seen)
                if kind == "sensors" and "wrench_sensor" in data["sensor_health"]]
        back = [i for i, (kind, data) in enumerate(seen)
                if dead and i > dead[0] and kind == "sensors" and data["sensor_health"] == {}]
        return bool(back) and any(kind == "decision" for kind, _ in seen[back[0]:])

    wait_for("the recovery and the decision after it to be published", recovered_and_decided)
    kinds = stream()
    dead = next(i for i, (kind, data) in enumerate(kinds)
                if kind == "sensors" and "wrench_sensor" in data["sensor_health"])
    first_after = next(data for kind, data in kinds[dead:] if kind == "decision")
    assert first_after["detector"]["name"] == without.detector
    assert "wrench_sensor" not in first_after["sensors"]
    back = next(i for i, (kind, data) in enumerate(kinds)
                if i > dead and kind == "sensors" and data["sensor_health"] == {})
    first_back = next(data for kind, data in kinds[back:] if kind == "decision")
    assert first_back["detector"]["name"] == both.detector
