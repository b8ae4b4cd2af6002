"""Commanded motion contexts on the service's side: the command it holds, and the notes.

A planner (or whatever commands the robot) announces the motion it is about to start
(``PUT /v1/robots/{robot}/motion``). The hub makes it the robot's motion context at once,
when the knowledge base's ``slip:MotionArbitration`` gives commands precedence, and forwards
it to the robot's worker, whose arbiter (:mod:`slipkb.detectors.algorithms.arbiter`) fuses it
with the motion monitor on the stream's clock from then on. What the worker reports afterwards
(``source``, ``note`` and ``command`` of its ``motion`` and ``hello``) is authoritative: the
service runs no arbitration clock of its own. It keeps the command (:class:`Commanded`) only
to forward it to a worker that attaches later, while the command's duration, by the service's
monotonic clock, has not run out.

Every decision of a robot records where its motion context came from: :func:`noted` puts the
arbitration's note in front of the decision's one-line summary, so the push's ``reason`` and
the decision's JSON both say it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

from slipkb.ontology.model import Decision, Explanation, MotionArbitration
from slipkb.ontology.protocol import CommandInfo, MotionCommandMessage, MotionSource


@dataclass(frozen=True)
class Commanded:
    """A command announced to the service.

    Attributes:
        motion: the motion context it starts.
        duration: how long its commander expects it to last (s).
        source: who commanded it (``planner``, ``base_controller``, ...).
        issued: ``time.monotonic()`` when the service received it.
        issued_unix: ``time.time()`` then (what the robot's ``command.t`` shows).
    """

    motion: str
    duration: float
    source: str
    issued: float
    issued_unix: float

    @classmethod
    def now(cls, motion: str, duration: float, source: str) -> Commanded:
        return cls(motion, duration, source, time.monotonic(), time.time())

    def remaining(self, now: float | None = None) -> float:
        """Seconds of its duration left (<= 0: run out), by the service's monotonic clock."""
        return self.duration - ((time.monotonic() if now is None else now) - self.issued)

    def said(self) -> str:
        """The command in words, as the worker's arbiter says it (without the stream time)."""
        return f"{self.motion} commanded by {self.source} for {self.duration:g} s"

    def info(self, state: str = "pending") -> CommandInfo:
        """The command as a robot's ``command`` shows it (``t``: the service's Unix time)."""
        return CommandInfo(motion=self.motion, duration=self.duration, source=self.source,
                           t=self.issued_unix, state=state)  # type: ignore[arg-type]

    def message(self, now: float | None = None) -> MotionCommandMessage | None:
        """What the worker is sent: the command with the duration it has left (None: run out)."""
        left = self.remaining(now)
        if left <= 0:
            return None
        return MotionCommandMessage(motion=self.motion, duration=min(left, self.duration),
                                    source=self.source)


#: The message that cancels a command on the worker.
CANCEL = MotionCommandMessage(motion=None, duration=None)


def command_note(command: Commanded, policy: MotionArbitration) -> tuple[MotionSource, str]:
    """Who sets the context once ``command`` is announced, and the note, as the arbiter would
    say it at the command's start (the worker's own reports take over from there)."""
    if policy.precedence == "monitor":
        return "monitor", (
            f"from the motion monitor ({command.said()}, pending; the knowledge base's "
            "arbitration lets only the monitor set the context)"
        )
    return "command", f"{command.said()}; not yet confirmed by the monitor"


def cancel_note(command: Commanded) -> str:
    return f"from the motion monitor ({command.said()}; ended: cancelled)"


def default_note(source: MotionSource, command: CommandInfo | None) -> str:
    """The note of a worker's report that has none (a worker of an earlier version)."""
    if source == "command" and command is not None:
        return f"{command.motion} commanded by {command.source}"
    return "from the motion monitor" if source == "monitor" else "commanded"


def noted(decision: Decision | None, note: str | None) -> Decision | None:
    """``decision`` with ``motion <note>`` in front of its summary (``motion hold from the motion
    monitor; ...``, ``motion move_base commanded by planner ...; ...``; None: as it is).

    A decision of the snapshot may be shared (its decision table, other robots), so this is a
    copy whose explanation is built from the original's when it is first read.
    """
    if decision is None or not note:
        return decision
    original = decision
    # "move_base commanded by ..." names its motion already; "from the motion monitor" does not.
    said = note if note.startswith(f"{decision.motion} ") else f"{decision.motion} {note}"

    def explain() -> Explanation:
        own = original.explanation
        return Explanation(own.candidates, f"motion {said}; {own.summary}")

    return dataclasses.replace(decision, explain=explain)
