"""The worker with motion commands, in process: the world's own commands and the service's are
fused with the motion monitor by the knowledge base's arbitration; changes only; notes fit the
protocol; a contradicted command falls back to the monitor."""

from __future__ import annotations

import threading
from dataclasses import replace

import pytest
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.frames import JointFrame
from slipkb.detectors.runtime.worker import Worker, one_line
from slipkb.detectors.sim.world import JOINT_NAMES, World
from slipkb.detectors.sources import open_source
from slipkb.ontology.errors import WorldError
from slipkb.ontology.model import MotionArbitration
from slipkb.ontology.protocol import (
    MAX_REASON_LENGTH,
    Hello,
    MotionChange,
    MotionCommandMessage,
    worker_message,
)

BASE = JOINT_NAMES.index("base_x")


def make(snapshot, spec: str = "sim:carry", kb=None) -> Worker:
    kb = kb or snapshot.kb
    worker = Worker("r1", open_source(spec, kb=kb), kb)
    worker.setup()
    return worker


def run(worker: Worker, until: float) -> list[MotionChange]:
    out: list[MotionChange] = []
    while not worker.done and worker.t < until:
        worker.step()
        out += [m for m in worker.drain() if isinstance(m, MotionChange)]
    return out


def first_moving_joint_frame(script: str, threshold: float = 0.01) -> float:
    """When the world's base first moves faster than ``threshold`` m/s (5x the joint noise)."""
    world = World(script)
    for frame in world.advance(30.0):
        if isinstance(frame, JointFrame) and abs(frame.velocity[BASE]) > threshold:
            return frame.t
    raise AssertionError("the base never moves")


def test_the_worlds_base_command_sets_move_base_before_the_base_moves(snapshot) -> None:
    worker = make(snapshot)
    changes = run(worker, 3.0)
    commanded = next(c for c in changes if c.motion == "move_base")
    assert commanded.source == "command"
    assert commanded.command is not None
    assert (commanded.command.source, commanded.command.state) == ("base_controller", "pending")
    assert commanded.command.duration == pytest.approx(1.6)
    assert commanded.t < first_moving_joint_frame("carry")
    # The step ended at the command: the worker's time is the command's, so a decision it
    # applies next is in force before any frame after the command.
    entry = next(e for e in worker.timeline if e.kind == "motion" and "move_base" in e.text)
    assert entry.t == pytest.approx(commanded.command.t)
    assert "from the command" in entry.text


def test_changes_only_a_repeated_command_and_the_confirmation_are_not_new_motions(
    snapshot,
) -> None:
    worker = make(snapshot)
    changes = run(worker, 6.0)
    drive = [c for c in changes if c.t is not None and 2.6 <= c.t <= 6.0]
    # move_base from the command, confirmed by the monitor, then the monitor's hold when the
    # (forward and back, one extended command) ends: three messages, not one per sample.
    assert [(c.motion, c.source, c.command.state if c.command else None) for c in drive] == [
        ("move_base", "command", "pending"),
        ("move_base", "command", "confirmed"),
    ]
    changes += run(worker, 7.0)
    ended = [c for c in changes if c.command is not None and c.command.state == "ended"]
    assert ended and ended[-1].motion == "hold" and ended[-1].source == "monitor"
    assert all(worker_message.validate_json(c.model_dump_json()) == c for c in changes)


def test_a_stalled_base_contradicts_the_command_and_the_monitor_takes_over(snapshot) -> None:
    worker = make(snapshot, "sim:carry?stall=move_base@0")
    changes = run(worker, 4.5)
    commanded = next(c for c in changes if c.motion == "move_base")
    assert commanded.source == "command"
    after = [c for c in changes if c.t is not None and c.t > commanded.t]
    fallback = after[0]
    assert (fallback.motion, fallback.source) == ("hold", "monitor")
    assert fallback.command is not None and fallback.command.state == "contradicted"
    assert "contradicted" in (fallback.note or "")
    policy = snapshot.kb.motion_arbitration
    assert fallback.t - commanded.t == pytest.approx(policy.confirm_within, abs=0.02)
    assert any("command move_base from base_controller contradicted" in e.text
               for e in worker.timeline)
    # The world's body really stayed put.
    world = worker.source.world  # type: ignore[attr-defined]
    assert any("the body does not move" in text for _, text in world.state.history)


def test_keep_on_contradiction_keeps_the_commanded_context(snapshot) -> None:
    kb = replace(snapshot.kb, motion_arbitration=replace(
        snapshot.kb.motion_arbitration, on_contradiction="keep"))
    worker = make(snapshot, "sim:carry?stall=move_base@0", kb=kb)
    changes = run(worker, 4.5)
    drive = [c for c in changes if c.t is not None and c.t > 2.6]
    assert [c.motion for c in drive] == ["move_base", "move_base"]
    assert drive[-1].command is not None and drive[-1].command.state == "contradicted"
    assert "kept until it ends" in (drive[-1].note or "")


def test_precedence_monitor_records_commands_but_the_monitor_decides(snapshot) -> None:
    kb = replace(snapshot.kb, motion_arbitration=MotionArbitration(precedence="monitor"))
    worker = make(snapshot, kb=kb)
    changes = run(worker, 3.0)
    assert all(c.source == "monitor" for c in changes)
    move = next(c for c in changes if c.motion == "move_base")
    assert move.t > first_moving_joint_frame("carry")


def test_a_service_command_is_stamped_at_the_workers_time_and_can_be_cancelled(
    snapshot,
) -> None:
    worker = make(snapshot, "sim:hold")
    run(worker, 2.5)  # grasped, lifted, holding still
    at = worker.t
    # From another thread, as the link's receiver would.
    thread = threading.Thread(target=worker.command, args=(MotionCommandMessage(
        motion="move_base", duration=4.0, source="planner"),))
    thread.start()
    thread.join()
    worker.step()
    (change,) = [m for m in worker.drain() if isinstance(m, MotionChange)]
    assert (change.motion, change.source) == ("move_base", "command")
    assert change.command is not None
    assert (change.command.t, change.command.source) == (pytest.approx(at), "planner")
    assert worker.awaiting_decision
    hello = worker.hello()
    assert (hello.motion, hello.source) == ("move_base", "command")
    assert hello.command == change.command
    assert Hello.model_validate_json(hello.model_dump_json()) == hello
    worker.command(MotionCommandMessage(motion=None, source="planner"))
    worker.step()
    (back,) = [m for m in worker.drain() if isinstance(m, MotionChange)]
    assert (back.motion, back.source) == ("hold", "monitor")
    assert back.command is not None and back.command.state == "ended"
    assert "cancelled by planner" in (back.note or "")


def test_a_command_of_a_motion_the_kb_lacks_is_logged_and_ignored(snapshot) -> None:
    worker = make(snapshot, "sim:hold")
    run(worker, 0.2)
    worker.command(MotionCommandMessage(motion="fly", duration=1.0, source="planner"))
    worker.step()
    assert not [m for m in worker.drain() if isinstance(m, MotionChange)]
    assert any("ignored a command of motion 'fly'" in e.text for e in worker.timeline)


def test_notes_fit_the_protocols_reason() -> None:
    text = "line one\nline\ttwo " + "x" * 400
    cut = one_line(text)
    assert len(cut) == MAX_REASON_LENGTH and cut.endswith("...")
    assert "\n" not in cut and "\t" not in cut
    assert one_line("short") == "short"
    # A long source name makes a long note: still a valid motion message.
    long_source = "c" * 128
    arbiter_note = f"move_base commanded by {long_source} at t=1.00 s for 4 s; " * 3
    MotionChange(motion="move_base", confidence=1.0, note=one_line(arbiter_note))


def test_stall_names_a_motion_that_can_stall() -> None:
    with pytest.raises(WorldError, match="motion 'grasp' cannot stall; valid: move_base"):
        World("carry?stall=grasp@1")
    with pytest.raises(WorldError, match="stall=MOTION@T0"):
        World("carry?stal=move_base@1")
    world = World("carry?stall=move_base@3-5")
    assert world.stalled("move_base", 4.0) and not world.stalled("move_base", 5.0)


def test_the_world_commands_each_of_its_own_motions_with_the_phase_duration() -> None:
    world = World("drop")
    commands = [f for f in world.advance(10.0) if isinstance(f, MotionCommand)]
    assert [(c.motion, c.source, c.duration) for c in commands] == [
        ("grasp", "sdh_controller", 0.8),
        ("move_arm", "arm_controller", 1.0),
        ("release", "sdh_controller", 0.8),
    ]
