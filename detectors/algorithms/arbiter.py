"""Fuse an announced (commanded) motion context with the motion monitor's.

The motion monitor (:mod:`.motion`) can only say what the joints did: a base that starts from
rest is ``hold`` until it is fast enough for long enough, and the inertial force of its first
0.1 s has by then set off a detector chosen for ``hold``. Whoever commands the motion (the
planner, a base velocity command, an arm or hand trajectory goal) knows it before the joints
move. The rule that fuses both is the knowledge base's
(:class:`~slipkb.ontology.model.MotionArbitration`, ``slip:MotionArbitration``; in words in
``docs/motion.md``):

* ``precedence "command"``: a command's context takes effect at once and holds for its
  expected duration plus ``grace``; ``"monitor"``: only the monitor sets the context.
* The monitor confirms a command by reporting its context; it contradicts it by not doing so
  within ``confirm_within`` s, or by reporting, after the command, a motion that is neither the
  command's nor the ``rest`` context (``hold``). What the monitor reported when the command
  came (the motion before, still within its dwell) does not contradict it until it changes.
* Contradicted, ``on_contradiction "monitor"`` follows the monitor at once; ``"keep"`` keeps
  the command until it ends and records the disagreement.
* A command that ends (its time is up, or it is cancelled) gives the context to the monitor.
  A newer command replaces the one before; the same motion again from the same source while
  it runs extends it (a velocity command repeated at its rate).

Times are seconds on one clock: the stream's (a worker's frames, a recording) or the
service's. :class:`MotionArbiter` is the streaming rule (a worker); :func:`arbitrate` runs it
over a whole trial (the evaluation), so both apply the same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from slipkb.ontology.model import MotionArbitration

Source = Literal["monitor", "command"]
CommandState = Literal["none", "pending", "confirmed", "contradicted", "ended"]


@dataclass(frozen=True)
class MotionCommand:
    """A motion someone announced.

    Attributes:
        t: when it was issued (s, the arbiter's clock).
        motion: the motion context it starts.
        duration: how long the commander expects it to last (s, > 0).
        source: who commanded it (``planner``, ``base_controller``, ``sdh_controller``, ...).
    """

    t: float
    motion: str
    duration: float
    source: str = "planner"


@dataclass(frozen=True)
class Arbitration:
    """The fused motion context and why.

    Attributes:
        motion: the context to decide on (None: nothing known yet).
        source: whether it is the monitor's or the command's.
        command: the last command (None: none yet).
        state: that command's state.
        note: one line for the decision's explanation.
    """

    motion: str | None
    source: Source
    command: MotionCommand | None
    state: CommandState
    note: str


class MotionArbiter:
    """The fusion rule, one observation at a time (module docstring)."""

    def __init__(self, policy: MotionArbitration | None = None) -> None:
        self.policy = policy or MotionArbitration()
        self._monitor: str | None = None
        self._command: MotionCommand | None = None
        self._state: CommandState = "none"
        self._why = ""
        self._since = 0.0  # when the state was entered
        # The monitor's report when the command came: the motion before it (the monitor lags
        # by its dwell), which is not a contradiction until the monitor changes.
        self._found: str | None = None
        self.current = Arbitration(None, "monitor", None, "none", "no joint state yet")

    @property
    def monitor(self) -> str | None:
        """The monitor's last reported context."""
        return self._monitor

    def observe(self, t: float, monitor: str | None) -> Arbitration:
        """The monitor reports ``monitor`` at ``t`` (its context after its dwell)."""
        if monitor != self._monitor:
            self._found = None
        self._monitor = monitor
        return self.tick(t)

    def command(self, command: MotionCommand) -> Arbitration:
        """A new command: replaces any earlier one, except that the same motion from the same
        source while that one runs only extends it (a velocity command repeated at its rate, or
        a planner's renewed announcement: the monitor's verdict so far stands)."""
        old = self._command
        if (
            old is not None
            and self._state in ("pending", "confirmed", "contradicted")
            and (old.motion, old.source) == (command.motion, command.source)
        ):
            end = max(old.t + old.duration, command.t + command.duration)
            self._command = MotionCommand(old.t, old.motion, end - old.t, old.source)
            return self.tick(command.t)
        self._command = command
        self._found = self._monitor
        self._state = "pending"
        self._why = ""
        self._since = command.t
        return self.tick(command.t)

    def cancel(self, t: float, why: str = "cancelled") -> Arbitration:
        """End the current command now (a planner's cancel, or a stop command)."""
        if self._command is not None and self._state not in ("ended", "none"):
            self._state, self._why, self._since = "ended", why, t
        return self.tick(t)

    def tick(self, t: float) -> Arbitration:
        """Advance the command's state to time ``t`` and return the fused context."""
        cmd, policy = self._command, self.policy
        if cmd is not None and self._state in ("pending", "confirmed", "contradicted"):
            if t >= cmd.t + cmd.duration + policy.grace:
                self._state, self._why, self._since = "ended", "its time was up", t
            else:
                self._advance(cmd, t)
        self.current = self._fused(t)
        return self.current

    def _advance(self, cmd: MotionCommand, t: float) -> None:
        policy, seen = self.policy, self._monitor
        if self._state == "contradicted":
            return  # sticky until the command ends or another replaces it
        if seen == cmd.motion:
            if self._state == "pending":
                self._state, self._since = "confirmed", t
            return
        if seen is not None and seen not in (cmd.motion, policy.rest) and seen != self._found:
            self._state, self._since = "contradicted", t
            self._why = f"the monitor reports {seen}"
        elif self._state == "pending" and t - cmd.t >= policy.confirm_within:
            self._state, self._since = "contradicted", t
            self._why = (
                f"the monitor did not report {cmd.motion} within {policy.confirm_within:g} s "
                f"(it reports {seen or 'nothing'})"
            )

    def _fused(self, t: float) -> Arbitration:
        cmd, state, policy = self._command, self._state, self.policy
        monitor = self._monitor
        if cmd is None:
            note = "from the motion monitor" if monitor else "no joint state yet"
            return Arbitration(monitor, "monitor", None, "none", note)
        said = f"{cmd.motion} commanded by {cmd.source} at t={cmd.t:.2f} s for {cmd.duration:g} s"
        if state == "ended":
            return Arbitration(
                monitor,
                "monitor",
                cmd,
                state,
                f"from the motion monitor ({said}; ended: {self._why})",
            )
        if policy.precedence == "monitor":
            return Arbitration(
                monitor,
                "monitor",
                cmd,
                state,
                f"from the motion monitor ({said}, {state}; the knowledge base's arbitration "
                "lets only the monitor set the context)",
            )
        if state == "contradicted" and policy.on_contradiction == "monitor":
            return Arbitration(
                monitor,
                "monitor",
                cmd,
                state,
                f"from the motion monitor: {said} was contradicted ({self._why}) at "
                f"t={self._since:.2f} s",
            )
        if state == "confirmed":
            how = f"confirmed by the monitor at t={self._since:.2f} s"
        elif state == "contradicted":
            how = f"contradicted ({self._why}) at t={self._since:.2f} s, kept until it ends"
        else:
            how = "not yet confirmed by the monitor"
        return Arbitration(cmd.motion, "command", cmd, state, f"{said}; {how}")


def arbitrate(
    t: Sequence[float],
    monitor: Sequence[str],
    commands: Sequence[MotionCommand],
    policy: MotionArbitration | None = None,
) -> list[Arbitration]:
    """The fused context at every monitor sample of a whole trial.

    Args:
        t: the monitor's sample times, non-decreasing.
        monitor: its reported context at each sample.
        commands: the trial's commands in time order; each takes effect at its own time,
            before the sample at or after it.
        policy: the knowledge base's rule.
    """
    arbiter = MotionArbiter(policy)
    pending = sorted(commands, key=lambda c: c.t)
    k = 0
    out: list[Arbitration] = []
    for ti, seen in zip(t, monitor, strict=True):
        while k < len(pending) and pending[k].t <= ti:
            arbiter.command(pending[k])
            k += 1
        out.append(arbiter.observe(float(ti), seen))
    return out
