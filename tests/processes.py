"""Real ``slipkb`` processes for the end-to-end tests: start, wait until ready, stop, reap.

* :func:`free_port` is a loopback TCP port nobody listens on;
* :class:`SlipkbProcess` runs ``python -m slipkb.clients ARGS`` with its output in a log file
  (a pipe nobody reads could fill up and block the process); :meth:`SlipkbProcess.stop` sends
  SIGTERM (or the signal given), kills it if it does not end, and always reaps it;
* :class:`Service` is ``slipkb serve`` on a free port: :meth:`Service.start` returns once
  ``/v1/ready`` answers;
* :func:`serving` starts a service and stops it at the end of the ``with`` block, whatever
  happened inside; :func:`serving_replicas` starts several (the replicas of a failover test);
* :class:`Started` holds the processes a test starts as it goes, and stops them all when its
  block ends, so that none outlives a test that failed half-way;
* :func:`worker_process` is ``slipkb worker`` for one robot against one or more services, and
  :func:`served_by` checks that a service sees a robot's worker connected and running that
  service's decision (what a worker that moved to another replica converges to).

Every process started here is reaped and every file and HTTP client opened here is closed, so
that no ``ResourceWarning`` (an error in this suite) is left for the garbage collector.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from types import TracebackType

from slipkb.clients.errors import ClientError
from slipkb.clients.planner import PlannerClient

__all__ = [
    "STARTUP_SECONDS",
    "Service",
    "SlipkbProcess",
    "free_port",
    "served_by",
    "serving",
    "serving_replicas",
    "wait_for",
    "worker_process",
]

STARTUP_SECONDS = 60.0  # loading and compiling the knowledge base on a busy 2-core machine


def free_port() -> int:
    """A loopback TCP port that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(what: str, check: Callable[[], bool], timeout: float = 45.0,
             interval: float = 0.05) -> float:
    """Poll ``check`` until it is true and return the seconds that took; a
    :class:`ClientError` counts as not yet (a service that is restarting). Raises
    AssertionError naming ``what`` after ``timeout`` seconds."""
    began = time.monotonic()
    deadline = began + timeout
    while time.monotonic() < deadline:
        try:
            if check():
                return time.monotonic() - began
        except ClientError:
            pass
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


class SlipkbProcess:
    """A ``slipkb`` sub-command as a process; its output goes to ``log`` (appended)."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.args = list(args)
        self.log = log
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        if self.alive():
            raise AssertionError(f"slipkb {self.args[0]} is already running")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        # The child writes to its own copy of the descriptor; ours is closed at once.
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "slipkb.clients", *self.args],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                env=env,
            )

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: signal.Signals = signal.SIGTERM, timeout: float = 20.0) -> int | None:
        """``sig`` (SIGTERM), then SIGKILL after ``timeout`` s; reaps the process. Its exit
        code (None if it was never started; -9 if it had to be killed)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def output(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def wait_for_output(self, what: str, check: Callable[[str], bool],
                        timeout: float = STARTUP_SECONDS) -> str:
        """The output once ``check(output)`` is true; AssertionError naming ``what`` (with the
        output) if the process exits or ``timeout`` s pass first."""
        deadline = time.monotonic() + timeout
        while True:
            text = self.output()
            if check(text):
                return text
            if not self.alive():
                raise AssertionError(f"slipkb {self.args[0]} exited before {what}:\n{text}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}:\n{text}")
            time.sleep(0.05)

    def __enter__(self) -> SlipkbProcess:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


class Started:
    """The processes a test starts as it goes (:meth:`start`), stopped and reaped, the last
    started first, when the ``with`` block ends, whatever happened inside: a test that fails
    before it stops a process leaves none running (whose ``Popen``, collected later, would fail
    another test with a ``ResourceWarning``)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.processes: list[SlipkbProcess] = []

    def start(self, args: Sequence[str], name: str) -> SlipkbProcess:
        """``slipkb ARGS``, started, with its output in ``folder/NAME.log``."""
        process = SlipkbProcess(list(args), self.folder / f"{name}.log")
        self.processes.append(process)
        process.start()
        return process

    def __enter__(self) -> Started:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for process in reversed(self.processes):
            process.stop()


class Service(SlipkbProcess):
    """``slipkb serve --port PORT OPTIONS`` on loopback (a free port unless one is given)."""

    def __init__(self, log: Path, *options: str, port: int | None = None) -> None:
        self.port = free_port() if port is None else port
        super().__init__(["serve", "--port", str(self.port), *options], log)
        self.url = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}"

    def start(self, timeout: float = STARTUP_SECONDS) -> None:
        """Start the service and return once it answers ``/v1/ready`` (the knowledge base is
        loaded); a service that exits or does not become ready is stopped and reported."""
        super().start()
        try:
            with PlannerClient(self.url, timeout=1.0) as client:
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    if not self.alive():
                        raise AssertionError(f"slipkb serve exited:\n{self.output()}")
                    try:
                        client.ready()
                        return
                    except ClientError:
                        time.sleep(0.05)
            raise AssertionError(
                f"slipkb serve did not become ready within {timeout:g} s:\n{self.output()}")
        except BaseException:
            self.stop()
            raise

    def __enter__(self) -> Service:
        return self


@contextmanager
def serving(log: Path, *options: str) -> Iterator[Service]:
    """A started :class:`Service`, stopped and reaped when the block ends."""
    service = Service(log, *options)
    with service:
        service.start()
        yield service


@contextmanager
def serving_replicas(folder: Path, count: int, *options: str) -> Iterator[list[Service]]:
    """``count`` started services (logs ``folder/replica-N.log``, N from 0), all with the same
    ``options`` (e.g. ``--store URL``), stopped and reaped when the block ends, whatever
    happened inside (one killed in the block is only reaped)."""
    with ExitStack() as stack:
        services = [stack.enter_context(Service(folder / f"replica-{i}.log", *options))
                    for i in range(count)]
        for service in services:
            service.start()
        yield services


def worker_process(log: Path, robot: str, services: Sequence[str], source: str = "sim:hold",
                   *options: str) -> SlipkbProcess:
    """``slipkb worker`` (not started) for ``robot`` in real time against ``services`` (one
    URL, or several: ``--service A,B``), with its output in ``log``."""
    return SlipkbProcess(
        ["worker", "--robot", robot, "--source", source, "--service", ",".join(services),
         "--realtime", "--duration", "90", *options],
        log,
    )


def served_by(client: PlannerClient, robot: str, detector: str | None = None,
              after_seq: int = 0, *, task: str | None = None) -> Callable[[], bool]:
    """A check: ``client``'s service sees ``robot``'s worker connected, its decision is
    ``detector`` (or, given ``task``, any decision for that task: a simulated world's motion
    moves on meanwhile, and with it the detector) and the worker acknowledged that very
    decision (numbered after ``after_seq``): the worker runs what this service decided."""

    def check() -> bool:
        state = client.robot(robot)
        ack, decision = state.acknowledged, state.decision
        return (
            state.worker_connected
            and decision is not None
            and (decision.task == task if task is not None else decision.detector == detector)
            and ack is not None
            and ack.decision_seq == state.decision_seq
            and ack.decision_seq > after_seq
            and ack.detector == decision.detector
        )

    return check
