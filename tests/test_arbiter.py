"""The fusion of commanded and monitored motion contexts (docs/motion.md), rule by rule."""

from __future__ import annotations

from dataclasses import replace

from slipkb.detectors.algorithms.arbiter import MotionArbiter, MotionCommand, arbitrate
from slipkb.ontology.model import MotionArbitration

RULE = MotionArbitration(confirm_within=1.0, grace=0.5)
MOVE = MotionCommand(t=1.0, motion="move_base", duration=2.0, source="planner")


def test_a_command_takes_effect_at_once_and_the_monitor_confirms_it() -> None:
    arbiter = MotionArbiter(RULE)
    assert arbiter.observe(0.5, "hold").motion == "hold"
    now = arbiter.command(MOVE)
    assert (now.motion, now.source, now.state) == ("move_base", "command", "pending")
    assert "not yet confirmed" in now.note
    later = arbiter.observe(1.4, "move_base")
    assert (later.motion, later.state) == ("move_base", "confirmed")
    assert "confirmed by the monitor at t=1.40 s" in later.note
    # The base slows: the monitor says hold again, the command still holds until 1 + 2 + 0.5.
    assert arbiter.observe(3.2, "hold").motion == "move_base"
    ended = arbiter.observe(3.5, "hold")
    assert (ended.motion, ended.source, ended.state) == ("hold", "monitor", "ended")
    assert "its time was up" in ended.note


def test_a_command_the_monitor_never_confirms_falls_back_after_confirm_within() -> None:
    arbiter = MotionArbiter(RULE)
    arbiter.observe(0.9, "hold")
    arbiter.command(MOVE)
    assert arbiter.observe(1.98, "hold").motion == "move_base"
    back = arbiter.observe(2.0, "hold")
    assert (back.motion, back.source, back.state) == ("hold", "monitor", "contradicted")
    assert "did not report move_base within 1 s" in back.note
    # Sticky: a late move_base of the monitor is the monitor's, not a confirmation.
    late = arbiter.observe(2.2, "move_base")
    assert (late.source, late.state) == ("monitor", "contradicted")


def test_another_motion_contradicts_at_once_and_keep_only_records_it() -> None:
    arbiter = MotionArbiter(RULE)
    arbiter.command(MOVE)
    other = arbiter.observe(1.1, "grasp")
    assert (other.motion, other.state) == ("grasp", "contradicted")
    assert "the monitor reports grasp" in other.note
    keep = MotionArbiter(replace(RULE, on_contradiction="keep"))
    keep.command(MOVE)
    kept = keep.observe(1.1, "grasp")
    assert (kept.motion, kept.source, kept.state) == ("move_base", "command", "contradicted")
    assert "kept until it ends" in kept.note


def test_precedence_monitor_records_commands_but_never_follows_them() -> None:
    arbiter = MotionArbiter(replace(RULE, precedence="monitor"))
    arbiter.observe(0.5, "hold")
    now = arbiter.command(MOVE)
    assert (now.motion, now.source) == ("hold", "monitor")
    assert "lets only the monitor" in now.note


def test_a_cancel_and_a_newer_command_end_the_one_before() -> None:
    arbiter = MotionArbiter(RULE)
    arbiter.observe(0.5, "hold")
    arbiter.command(MOVE)
    cancelled = arbiter.cancel(1.2)
    assert (cancelled.motion, cancelled.state) == ("hold", "ended")
    arbiter.command(MOVE)
    grasp = arbiter.command(MotionCommand(t=1.5, motion="grasp", duration=1.0))
    assert (grasp.motion, grasp.command) == ("grasp", MotionCommand(1.5, "grasp", 1.0))


def test_arbitrate_over_a_trial_is_the_streaming_rule_sample_by_sample() -> None:
    t = [0.02 * k for k in range(250)]
    monitor = ["hold" if ti < 1.3 or ti > 2.6 else "move_base" for ti in t]
    fused = arbitrate(t, monitor, [MOVE], RULE)
    arbiter = MotionArbiter(RULE)
    expected = []
    for ti, seen in zip(t, monitor, strict=True):
        if ti >= MOVE.t and arbiter.current.command is None:
            arbiter.command(MOVE)
        expected.append(arbiter.observe(ti, seen))
    assert fused == expected
    names = [a.motion for a in fused]
    assert names[:50] == ["hold"] * 50  # t < 1.0
    assert set(names[50:175]) == {"move_base"}  # 1.0 <= t < 3.5
    assert set(names[175:]) == {"hold"}


def test_the_same_command_repeated_extends_it_and_keeps_the_verdict() -> None:
    arbiter = MotionArbiter(RULE)
    arbiter.command(MotionCommand(1.0, "move_base", 0.3, "base_controller"))
    arbiter.observe(1.2, "move_base")
    for k in range(1, 20):  # a velocity command at 10 Hz, each good for 0.3 s
        again = arbiter.command(MotionCommand(1.0 + 0.1 * k, "move_base", 0.3, "base_controller"))
        assert (again.motion, again.state) == ("move_base", "confirmed")
    assert arbiter.observe(3.5, "hold").motion == "move_base"  # 2.9 + 0.3 + 0.5 = 3.7
    assert arbiter.observe(3.7, "hold").state == "ended"


def test_the_motion_before_the_command_does_not_contradict_it_until_the_monitor_changes() -> None:
    arbiter = MotionArbiter(RULE)
    arbiter.observe(1.0, "grasp")  # the grasp is over, the monitor's dwell still shows it
    lift = arbiter.command(MotionCommand(1.1, "move_arm", 1.0, "arm_controller"))
    assert (lift.motion, lift.state) == ("move_arm", "pending")
    assert arbiter.observe(1.2, "grasp").state == "pending"
    assert arbiter.observe(1.26, "move_arm").state == "confirmed"
    # A motion the monitor changes to after the command does contradict it.
    arbiter.command(MotionCommand(3.0, "move_base", 1.0, "base_controller"))
    arbiter.observe(3.1, "hold")
    assert arbiter.observe(3.2, "move_arm").state == "contradicted"
