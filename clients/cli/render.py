"""How the ``slipkb`` command shows its answers: aligned tables, decisions, robots, events.

The command modules gather the data and print what these functions return; nothing here
prints or talks to a service. A decision renders from plain fields, so the local answer (the
knowledge base's ``Decision``) and the service's (the client's ``DecisionResult``) print the
same without one being rebuilt as the other.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterable, Sequence
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from slipkb.clients.planner import Event, RobotState
    from slipkb.detectors.algorithms.events import SlipEvent
    from slipkb.ontology.model import Decision


class CandidateRow(Protocol):
    """A candidate of a decision, as the knowledge base's ``Candidate`` and the client's
    ``CandidateResult`` both have it."""

    @property
    def kind(self) -> str: ...

    @property
    def name(self) -> str: ...

    @property
    def score(self) -> int | None: ...

    @property
    def selected(self) -> bool: ...

    @property
    def reason(self) -> str: ...


def format_rows(rows: Sequence[Sequence[str]]) -> list[str]:
    """Left-aligned columns two spaces apart; the last column is not padded.

    Args:
        rows: the header first, then the rows; every row has as many cells as the header.
    """
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    out = []
    for row in rows:
        cells = [cell.ljust(w) for cell, w in zip(row[:-1], widths, strict=True)]
        out.append("  ".join([*cells, row[-1]]).rstrip())
    return out


# --- decisions -----------------------------------------------------------------------------------


def render_decision(
    *,
    motion: str,
    task: str,
    sensors: Iterable[str],
    detector: str | None,
    controller: str | None,
    summary: str,
    candidates: Iterable[CandidateRow],
    strategy: str,
    kb_hash: str,
) -> str:
    """A decision for a terminal: the answer, the reason, and a table of candidates."""
    lines = [
        f"detector:   {detector or '(none)'}",
        f"controller: {controller or '(none)'}",
        f"reason:     {summary}",
        f"context:    motion {motion}, task {task}, sensors "
        f"{', '.join(sorted(sensors)) or '(none)'}",
        f"strategy:   {strategy} (knowledge base {kb_hash})",
        "",
    ]
    rows = [("kind", "candidate", "score", "outcome")]
    for c in candidates:
        rows.append((c.kind, c.name, "-" if c.score is None else str(c.score),
                     "selected" if c.selected else c.reason))
    lines.extend(format_rows(rows))
    return "\n".join(lines)


def decision_table(strategy: str, kb_hash: str, decisions: Collection[Decision]) -> list[str]:
    """``slipkb table``: a header line, then one row per (motion, task, sensors)."""
    lines = [f"strategy {strategy}, knowledge base {kb_hash}, {len(decisions)} decisions"]
    rows = [("motion", "task", "sensors", "detector", "controller")]
    for d in decisions:
        rows.append((d.motion, d.task, ",".join(sorted(d.sensors)) or "(none)",
                     d.detector or "-", d.controller or "-"))
    lines.extend(format_rows(rows))
    return lines


# --- robots and their events ---------------------------------------------------------------------


def describe_robot(state: RobotState) -> list[str]:
    """``slipkb robot show`` and ``task set``: contexts, sensors, decision and why, worker."""
    conf = f" ({state.confidence:.2f})" if state.confidence is not None else ""
    sensors = ", ".join(state.sensors) if state.sensors is not None else "(not reported)"
    lines = [
        f"robot {state.robot}: task {state.task or '(not set)'}, "
        f"motion {state.motion or '(not reported)'}{conf}",
        f"  sensors:  {sensors}",
    ]
    d = state.decision
    if d is None:
        lines.append("  decision: none yet (needs a task and a motion context)")
    else:
        lines.append(
            f"  decision: #{state.decision_seq}, detector {d.detector or '(none)'}, "
            f"controller {d.controller or '(none)'} [strategy {d.strategy}]"
        )
        lines.append(f"  because:  {d.summary}")
        for c in d.candidates:
            if not c.selected and c.reason:
                lines.append(f"    {c.kind} {c.name}: {c.reason}")
    worker = "connected" if state.worker_connected else "not connected"
    ack = state.acknowledged
    if ack is not None:
        worker += (
            f", acknowledged #{ack.decision_seq}: detector {ack.detector or '(none)'}, "
            f"controller {ack.controller or '(none)'}"
        )
    lines.append(f"  worker:   {worker}")
    return lines


def robot_list(states: Sequence[RobotState]) -> list[str]:
    """``slipkb robots``: one line per robot, or why there is none."""
    if not states:
        return ["no robots yet (a robot appears with its worker's hello or its first task)"]
    lines = []
    for s in states:
        d = s.decision
        running = f"{d.detector} + {d.controller}" if d else "no decision"
        worker = "worker connected" if s.worker_connected else "no worker"
        lines.append(
            f"{s.robot}: task {s.task or '(not set)'}, motion {s.motion or '(not reported)'}, "
            f"{running} (decision #{s.decision_seq}, {worker})"
        )
    return lines


def event_line(event: Event) -> str:
    """``slipkb events``: one event, its kind in a column of its own."""
    data = dict(event.data)
    kind = event.type
    if kind == "state":
        return (
            f"state     task {data.get('task')}, motion {data.get('motion')}, "
            f"decision #{data.get('decision_seq')}"
        )
    if kind == "decision":
        det = (data.get("detector") or {}).get("name")
        ctl = (data.get("controller") or {}).get("name")
        return (
            f"decision  #{data.get('decision_seq')}: {data.get('motion')}/{data.get('task')} -> "
            f"{det} + {ctl} [{data.get('strategy')}] {data.get('reason', '')}"
        )
    if kind == "slip":
        return f"slip      {data.get('kind')} value {data.get('value')} from {data.get('detector')}"
    if kind == "action":
        return f"action    {data.get('controller')}: {data.get('action')} grip {data.get('grip')}"
    rest = {k: v for k, v in data.items() if k not in {"robot", "t"}}
    return f"{kind:<9} {json.dumps(rest, sort_keys=True)}"


# --- slip events and timelines -------------------------------------------------------------------


def slip_events(events: Sequence[SlipEvent]) -> list[str]:
    """``slipkb detect`` and ``calibrate``: how many slip events, then a table of them."""
    if not events:
        return ["no slip events"]
    lines = [
        f"{len(events)} slip event{'s' if len(events) != 1 else ''}:",
        f"{'t (s)':>10}  {'kind':<9}  value",
    ]
    lines.extend(f"{e.t:10.3f}  {e.kind:<9}  {e.value:.6g}" for e in events)
    return lines


#: The header of the demo's timeline (:func:`timeline_row`).
TIMELINE_HEADER = f"{'t (s)':>7}  {'who':<10} what"


def timeline_row(t: float, who: str, text: str) -> str:
    """One line of the demo's timeline: simulated time, who, what."""
    return f"{t:7.2f}  {who:<10} {text}"


def worker_row(t: float, kind: str, text: str) -> str:
    """One line of ``slipkb worker``'s timeline: its time, the entry's kind, what."""
    return f"{t:8.2f}  {kind:<8} {text}"
