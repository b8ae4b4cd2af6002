"""Commanded motion contexts end to end, real processes on loopback: a ``slipkb serve`` and a
``slipkb worker`` on the closed-loop simulated world, whose base controller sends its
``move_base`` command as the drive starts. The decision for ``move_base`` is in force at the
worker before the base moves (and before the monitor confirms it); a command the body does not
follow (``stall=``) falls back to the monitor's ``hold`` as the knowledge base's rule says, and
the service's decision follows.
"""

from __future__ import annotations

import contextlib
import re
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from processes import Service, SlipkbProcess, Started, serving, wait_for
from slipkb.clients.planner import PlannerClient
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.frames import JointFrame
from slipkb.detectors.sim.world import JOINT_NAMES, World

pytestmark = pytest.mark.e2e

ROBOT = "cmd_robot"
#: A worker's timeline row: time, kind, text (clients/cli/render.worker_row).
ROW = re.compile(r"^\s*(\d+\.\d{3})\s+(\w+)\s+(.*)$")


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    with serving(tmp_path / "serve.log") as svc:
        yield svc


StartWorker = Callable[..., SlipkbProcess]


@pytest.fixture
def start_worker(service: Service, tmp_path: Path) -> Iterator[StartWorker]:
    """Starts the robot's ``slipkb worker`` on ``sim:SCRIPT`` against the service (more
    options after the script); it is stopped and reaped when the test ends, failed or not."""
    with Started(tmp_path) as started:

        def start(script: str, *options: str) -> SlipkbProcess:
            return started.start(["worker", "--robot", ROBOT, "--source", f"sim:{script}",
                                  "--service", service.url, *options], "worker")

        yield start


def follow(url: str) -> list[Any]:
    """The robot's events as they come (a daemon thread fills the list)."""
    events: list[Any] = []

    def run() -> None:
        with contextlib.suppress(Exception), PlannerClient(url, timeout=60.0) as reader:
            for event in reader.events(ROBOT):
                events.append(event)

    threading.Thread(target=run, daemon=True).start()
    return events


def rows(log: str) -> list[tuple[float, str, str]]:
    return [(float(m[1]), m[2], m[3]) for line in log.splitlines() if (m := ROW.match(line))]


def drive(service: Service, start_worker: StartWorker,
          script: str) -> tuple[SlipkbProcess, list[Any]]:
    """Pick, then carry: the robot drives its base once the task is ``carry``; returns the
    worker once it has run past the drive's command and what the service published."""
    events = follow(service.url)
    worker = start_worker(script, "--fast", "--duration", "30")
    with PlannerClient(service.url, timeout=5.0) as planner:
        wait_for("the worker to connect", lambda: planner.robot(ROBOT).worker_connected)
        planner.set_task(ROBOT, "pick")
        # The hand's own command says the pick has started (its gate is passed).
        worker.wait_for_output("the grasp to start",
                               lambda text: "command grasp from sdh_controller" in text)
        planner.set_task(ROBOT, "carry")
    return worker, events


def commanded_rows(log: str) -> tuple[float, float]:
    """When the worker took the move_base command, and applied the decision it brought."""
    entries = rows(log)
    t_cmd = next(t for t, kind, text in entries
                 if kind == "motion" and "-> move_base (from the command" in text)
    t_dec = next(t for t, kind, text in entries
                 if kind == "decision" and "[move_base/carry]" in text)
    return t_cmd, t_dec


def test_a_commanded_move_base_is_decided_before_the_base_moves(
    service: Service, start_worker: StartWorker
) -> None:
    worker, events = drive(service, start_worker, "hand_over")
    log = worker.wait_for_output(
        "the monitor to confirm the base command",
        lambda text: "command move_base from base_controller confirmed by the monitor" in text,
    )
    t_cmd, t_dec = commanded_rows(log)
    t_confirm = next(t for t, _, text in rows(log) if "move_base from base_controller confirmed"
                     in text)
    # The decision was applied at the command's time: no frame after the command (none of the
    # base's motion) had been taken. The world's base first moves one joint frame after its
    # command (measured on the same drive phase in process, below), the monitor later still.
    assert t_dec == t_cmd < t_confirm, log
    lag = command_to_motion_lag()
    assert 0.0 < lag < t_confirm - t_cmd
    # What the worker sent and the decision the service pushed for it.
    with PlannerClient(service.url, timeout=5.0) as planner:
        wait_for("the move_base decision to be acknowledged", lambda: any(
            e.type == "decision" and e.data["motion"] == "move_base" for e in list(events)))
        pushed = next(e.data for e in list(events)
                      if e.type == "decision" and e.data["motion"] == "move_base")
        assert pushed["task"] == "carry"
        seq = pushed["decision_seq"]
        assert f"decision #{seq} [move_base/carry]" in log
        wait_for("an ack of it or a later decision", lambda: (
            (ack := planner.robot(ROBOT).acknowledged) is not None and ack.decision_seq >= seq))


def command_to_motion_lag(threshold: float = 0.01) -> float:
    """Seconds from the world's move_base command to the first joint frame whose base
    velocity is above ``threshold`` m/s (5x the joint noise), on the ``carry`` script's drive
    (the same phase as ``hand_over``'s)."""
    world = World("carry")
    base = JOINT_NAMES.index("base_x")
    sent = None
    for frame in world.advance(10.0):
        if isinstance(frame, MotionCommand) and frame.motion == "move_base":
            sent = frame.t
        elif (sent is not None and isinstance(frame, JointFrame)
              and abs(frame.velocity[base]) > threshold):
            return frame.t - sent
    raise AssertionError("the base never moved")


def test_a_contradicted_command_falls_back_to_the_monitor_and_so_does_the_decision(
    service: Service, start_worker: StartWorker, snapshot: Any
) -> None:
    worker, events = drive(service, start_worker, "hand_over?stall=move_base@0")
    log = worker.wait_for_output(
        "the command to be contradicted",
        lambda text: "-> hold (from the monitor" in text.split("[move_base/carry]", 1)[-1]
        and "[move_base/carry]" in text,
    )
    t_cmd, t_dec = commanded_rows(log)
    assert t_dec == t_cmd, log
    entries = rows(log)
    t_back, _, text = next(r for r in entries if r[0] >= t_cmd and r[1] == "motion"
                           and "-> hold (from the monitor" in r[2])
    assert "contradicted" in text and "did not report move_base" in text, text
    confirm_within = snapshot.kb.motion_arbitration.confirm_within
    assert confirm_within <= t_back - t_cmd <= confirm_within + 0.05, log
    assert any("command move_base from base_controller contradicted" in r[2] for r in entries)
    with PlannerClient(service.url, timeout=5.0) as planner:
        wait_for("the service's decision to follow the monitor's hold", lambda: (
            (state := planner.robot(ROBOT)).motion == "hold" and state.task == "carry"))
        wait_for("the hold/carry decision to be published", lambda: any(
            e.type == "decision" and e.data["motion"] == "hold" and e.data["task"] == "carry"
            for e in list(events)))
        decisions = [(e.data["motion"], e.data["task"]) for e in list(events)
                     if e.type == "decision"]
        after = decisions[decisions.index(("move_base", "carry")):]
        assert after[:2] == [("move_base", "carry"), ("hold", "carry")], decisions
    worker.wait_for_output(
        "the worker to apply the hold/carry decision",
        lambda text: "[hold/carry]" in text.split("from base_controller contradicted", 1)[-1],
    )


def test_a_planner_s_announced_motion_is_pushed_at_once_and_contradicted_by_a_still_base(
    service: Service, start_worker: StartWorker, snapshot: Any
) -> None:
    """The planner's path: PUT /v1/robots/R/motion on a robot whose worker holds still
    (``sim:hold``): the move_base decision is pushed at once, the worker's arbiter takes the
    command, and when the monitor has not seen the base move within ``confirm_within`` the
    context falls back to hold, with the note saying so."""
    events = follow(service.url)
    worker = start_worker("hold")
    with PlannerClient(service.url, timeout=5.0) as planner:
        wait_for("the worker to connect", lambda: planner.robot(ROBOT).worker_connected)
        planner.set_task(ROBOT, "carry")
        # The world grasps and lifts first (its hand's and arm's own commands); then it holds.
        worker.wait_for_output(
            "the lift to end and the robot to hold",
            lambda text: "[hold/carry]" in text.split("command move_arm from arm_controller", 1)[-1]
            and "command move_arm" in text,
        )
        state = planner.announce_motion(ROBOT, "move_base", 20.0)
        assert (state.motion, state.motion_source) == ("move_base", "command")
        assert state.command is not None and state.command.source == "planner"
        log = worker.wait_for_output(
            "the worker to run the move_base decision",
            lambda text: "[move_base/carry]" in text,
        )
        assert "command move_base from planner" in log
        log = worker.wait_for_output(
            "the monitor to contradict the command",
            lambda text: "command move_base from planner contradicted" in text,
        )
        wait_for("the service to follow the monitor's hold", lambda: (
            (robot := planner.robot(ROBOT)).motion == "hold" and robot.motion_source == "monitor"))
        robot = planner.robot(ROBOT)
        assert robot.motion_note is not None and "contradicted" in robot.motion_note
        assert robot.command is not None and robot.command.state == "contradicted"

    def motions() -> list[str]:
        return [e.data["motion"] for e in list(events) if e.type == "decision"]

    # The robot's state says hold as soon as the service decided it; the event stream brings
    # that decision a moment later (CI once read it before it came).
    wait_for("the hold decision after move_base to be published", lambda: (
        "move_base" in (seen := motions()) and "hold" in seen[seen.index("move_base"):]))
    decisions = [e.data for e in list(events) if e.type == "decision"]
    first = [d["motion"] for d in decisions].index("move_base")
    assert "commanded by planner" in decisions[first]["reason"]
    confirm_within = snapshot.kb.motion_arbitration.confirm_within
    entries = rows(log)
    t_cmd = next(t for t, _, text in entries if "command move_base from planner" in text)
    t_back = next(t for t, _, text in entries if "from planner contradicted" in text)
    assert confirm_within <= t_back - t_cmd <= confirm_within + 0.2, log
