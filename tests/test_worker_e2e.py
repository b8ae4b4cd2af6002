"""End to end on loopback: a ``slipkb serve`` process, a ``slipkb worker`` process on the
closed-loop simulated world, and the planner client. Faults: the worker's connection is cut by
a proxy, the service is restarted, a sensor stream stops; each converges to the right decision.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from slipkb.clients.errors import ClientError
from slipkb.clients.planner import PlannerClient
from slipkb.service.engine.snapshot import load_snapshot

pytestmark = pytest.mark.e2e

ROBOT = "e2e_robot"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Process:
    """A ``slipkb`` sub-command as a process; its output goes to a file (never blocks)."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.args = args
        self.log = log
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "slipkb.clients", *self.args],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=env,
            )

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)

    def output(self) -> str:
        return self.log.read_text(errors="replace")


class Service(Process):
    def __init__(self, port: int, log: Path) -> None:
        super().__init__(["serve", "--port", str(port)], log)
        self.url = f"http://127.0.0.1:{port}"

    def start(self) -> None:
        super().start()
        with PlannerClient(self.url, timeout=1.0) as client:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                if not self.alive():
                    raise AssertionError(f"slipkb serve exited:\n{self.output()}")
                try:
                    client.ready()
                    return
                except ClientError:
                    time.sleep(0.1)
        raise AssertionError("slipkb serve did not become ready within 60 s")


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


@pytest.fixture(scope="module")
def snapshot() -> Any:
    return load_snapshot()


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    svc = Service(free_port(), tmp_path / "serve.log")
    svc.start()
    yield svc
    svc.stop()


def start_worker(url: str, source: str, log: Path) -> Process:
    worker = Process(
        ["worker", "--robot", ROBOT, "--source", source, "--service", url, "--realtime",
         "--duration", "90"],
        log,
    )
    worker.start()
    return worker


def wait_for(what: str, check: Callable[[], bool], timeout: float = 45.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if check():
                return
        except ClientError:
            pass  # the service is restarting
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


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
    service: Service, snapshot: Any, tmp_path: Path
) -> None:
    proxy = Proxy(int(service.url.rsplit(":", 1)[1]))
    worker = start_worker(proxy.url, "sim:hold", tmp_path / "worker.log")
    client = PlannerClient(service.url, timeout=5.0)
    try:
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
    finally:
        client.close()
        worker.stop()
        proxy.close()


def test_a_stopped_sensor_stream_gets_a_decision_that_does_not_need_it(
    service: Service, snapshot: Any, tmp_path: Path
) -> None:
    worker = start_worker(service.url, "sim:hold?stop=tactile_sensor@7", tmp_path / "worker.log")
    client = PlannerClient(service.url, timeout=5.0)
    try:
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
    finally:
        client.close()
        worker.stop()


def test_a_replaced_worker_does_not_fight_the_new_one(
    service: Service, snapshot: Any, tmp_path: Path
) -> None:
    first = start_worker(service.url, "sim:hold", tmp_path / "first.log")
    client = PlannerClient(service.url, timeout=5.0)
    second = None
    try:
        client.set_task(ROBOT, "carry")
        detector = snapshot.decide("hold", "carry").detector
        wait_for("the first worker to run hold/carry", settled(client, "hold", "carry", detector))
        second = start_worker(service.url, "sim:hold", tmp_path / "second.log")
        wait_for("the first worker to be told it was replaced",
                 lambda: "replaced by a newer worker" in first.output())
        wait_for("the second worker to run hold/carry",
                 settled(client, "hold", "carry", detector))
        time.sleep(1.0)  # a worker that reconnected would show up here
        assert first.alive(), first.output()  # it goes on with its last decision
        assert first.output().count("link: connected") == 1
        assert second.output().count("link: connected") == 1
        assert client.robot(ROBOT).worker_connected
    finally:
        client.close()
        first.stop()
        if second is not None:
            second.stop()
