"""Failover on loopback: two real ``slipkb serve`` processes, a real ``slipkb worker --service
A,B``, and ``kill -9`` of the worker's service: the worker is served by the other within 2 s
(connected, with that service's decision), then runs that decision (acknowledged).

The services keep embedded stores (nothing shared), so the test gives each the robot's task
itself, and a different one: the worker converging on B's decision, not the one it ran on A,
is what shows that B serves it (through the level-triggered hello). With replicas on a shared
store the same shape holds with one task set once.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from processes import served_by, serving_replicas, wait_for, worker_process
from slipkb.clients.planner import PlannerClient

pytestmark = pytest.mark.e2e

ROBOT = "failover_robot"

#: The issue's bound: a killed replica's workers are served by another within 2 s.
FAILOVER_SECONDS = 2.0


def test_a_worker_is_served_by_the_other_service_within_2_s_of_a_kill_9(
    tmp_path: Path,
) -> None:
    # Told apart by the task of their decisions (not the detector: the simulated world's
    # motion moves on from grasp to lift to hold, and with it the detector).
    with (
        serving_replicas(tmp_path, 2) as (a, b),
        PlannerClient(a.url, timeout=5.0) as on_a,
        PlannerClient(b.url, timeout=5.0) as on_b,
    ):
        on_a.set_task(ROBOT, "carry")
        on_b.set_task(ROBOT, "hand_over")
        with worker_process(tmp_path / "worker.log", ROBOT, [a.url, b.url]) as worker:
            worker.start()
            wait_for("the worker to run A's decision", served_by(on_a, ROBOT, task="carry"))
            assert not on_b.robot(ROBOT).worker_connected

            killed = time.monotonic()
            assert a.stop(signal.SIGKILL) == -signal.SIGKILL
            # Served: B sees the worker connected and has decided for what its hello said.
            # Polled past the bound, so a slow failover reports its time rather than a bare
            # timeout; the bound itself is asserted on the time measured from the kill.
            wait_for("B to serve the worker", connected_with(on_b, "hand_over"), timeout=30.0,
                     interval=0.02)
            served = time.monotonic() - killed
            # Converged: the worker runs B's decision and acknowledged it (this includes the
            # worker building the new detector, so it is reported, bounded generously).
            wait_for("the worker to run B's decision", served_by(on_b, ROBOT, task="hand_over"),
                     timeout=30.0, interval=0.02)
            converged = time.monotonic() - killed
            print(f"failover: B serves the worker {served:.3f} s after kill -9 of A; the worker "
                  f"runs B's decision after {converged:.3f} s")
            log = worker.output()
            assert served <= FAILOVER_SECONDS, log
            assert worker.alive(), log
            assert f"moving to the next service, ws://127.0.0.1:{b.port}/" in log
            assert "all 2 services are away" not in log  # the move was at once, no backoff
            assert log.count("link: connected") == 2, log


def connected_with(client: PlannerClient, task: str) -> Callable[[], bool]:
    """``client``'s service sees the robot's worker connected and decided for ``task``."""

    def check() -> bool:
        state = client.robot(ROBOT)
        return (state.worker_connected and state.decision is not None
                and state.decision.task == task)

    return check
