"""How the ``slipkb`` command shows its answers: aligned tables, decisions, robots, events,
and the knowledge base's history (revisions, diffs, the impact of a change).

The command modules gather the data and print what these functions return; nothing here
prints or talks to a service. A decision renders from plain fields, so the local answer (the
knowledge base's ``Decision``) and the service's (the client's ``DecisionResult``) print the
same without one being rebuilt as the other; the history renders from its JSON (a revision,
a diff, an impact), which the service sends and the offline helpers return alike.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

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


# --- the knowledge base's history: revisions, diffs, the impact of a change ---------------------


def _choice(choice: Mapping[str, Any] | None) -> str:
    if choice is None:
        return "(no decision)"
    return f"{choice.get('detector') or '(none)'} + {choice.get('controller') or '(none)'}"


def decision_changes(decisions: Mapping[str, Any] | None) -> list[str]:
    """Which decisions a change changes: a summary line, then motion, task, sensors, before ->
    after (``decisions`` is the JSON of a decision diff; None: not compared)."""
    if decisions is None:
        return ["decisions:  not compared"]
    changed = list(decisions.get("changed") or ())
    scope = "whole table" if decisions.get("scope") == "all" else "the scenarios asked"
    compared = (f"{decisions.get('compared')} compared ({scope}), "
                f"strategy {decisions.get('strategy')}")
    if not changed:
        return [f"decisions:  none changes; {compared}"]
    lines = [f"decisions:  {len(changed)} change; {compared}"]
    rows = [("  motion", "task", "sensors", "before -> after")]
    for c in changed:
        rows.append((f"  {c['motion']}", c["task"], ",".join(c.get("sensors") or ()) or "(none)",
                     f"{_choice(c.get('before'))} -> {_choice(c.get('after'))}"))
    lines.extend(format_rows(rows))
    return lines


def impact_lines(impact: Mapping[str, Any]) -> list[str]:
    """What a change does: files, parameters, decisions, robots, decision cases."""
    lines = [f"files:      {', '.join(impact.get('files') or ()) or '(none changes)'}"]
    if impact.get("parameters"):
        lines.append(f"parameters: {', '.join(impact['parameters'])}")
    lines.extend(decision_changes(impact.get("decisions")))
    robots = list(impact.get("robots") or ())
    if not robots:
        lines.append("robots:     none gets a new decision")
    else:
        lines.append(f"robots:     {len(robots)} get a new decision")
        rows = [("  robot", "before -> after", "worker")]
        for r in robots:
            worker = ("pushed" if r.get("pushed") else "not pushed") if r.get(
                "worker_connected") else "not connected (gets it when it connects)"
            rows.append((f"  {r['robot']}", f"{_choice(r.get('before'))} -> "
                         f"{_choice(r.get('after'))}", worker))
        lines.extend(format_rows(rows))
    cases = impact.get("cases") or {}
    failed = list(cases.get("failed") or ())
    lines.append(f"cases:      {cases.get('passed', 0)} passed, {len(failed)} failed")
    lines.extend(f"  {f.get('location') or '-'}: [{f.get('check')}] {f.get('message')}"
                 for f in failed)
    return lines


def edit_outcome(outcome: Mapping[str, Any], etag: str) -> list[str]:
    """The answer to a write of the knowledge base: the revision live now, then the impact."""
    rev = outcome["revision"]
    if outcome.get("applied"):
        head = (f"revision {outcome['kb_revision']} ({outcome['kb_hash']}) by {rev['author']}: "
                f"{rev['message']}; was revision {outcome['previous']['kb_revision']}")
    elif outcome.get("dry_run"):
        head = (f"dry run, nothing changed: the knowledge base stays at revision "
                f"{outcome['kb_revision']} ({outcome['kb_hash']})")
    else:
        head = (f"no file changes: the knowledge base stays at revision "
                f"{outcome['kb_revision']} ({outcome['kb_hash']})")
    lines = [head, *impact_lines(outcome["impact"])]
    if outcome.get("pushed"):
        lines.append(f"pushed to:  {', '.join(outcome['pushed'])}")
    lines.append(f"ETag:       {etag}")
    return lines


def revision_log(revisions: Sequence[Mapping[str, Any]]) -> list[str]:
    """``slipkb kb log``: one row per revision, newest first."""
    if not revisions:
        return ["no revisions"]
    rows = [("rev", "time", "author", "files", "message")]
    for r in revisions:
        files = list(r.get("files") or ())
        shown = ", ".join(files) if len(files) <= 2 else f"{len(files)} files"
        rows.append((str(r["kb_revision"]), r["time"], r["author"], shown,
                     r["message"].splitlines()[0] if r["message"] else ""))
    return format_rows(rows)


def kb_diff(diff: Mapping[str, Any]) -> list[str]:
    """``slipkb kb diff`` and the diff of ``kb show``: files, decisions, the unified diffs."""
    files = list(diff.get("files") or ())
    lines = [f"files:      {len(files)} differ"]
    lines.extend(f"  {f['status']:<9} {f['path']}" for f in files)
    lines.extend(decision_changes(diff.get("decisions")))
    for f in files:
        lines.append("")
        lines.extend(f.get("diff", "").rstrip("\n").splitlines())
    return lines


def revision_lines(revision: Mapping[str, Any]) -> list[str]:
    """``slipkb kb show N``: who, when and why, then what it changed."""
    lines = [
        f"revision {revision['kb_revision']} ({revision['kb_hash']}), {revision['time']}, "
        f"by {revision['author']}",
        *(f"    {line}" for line in (revision.get("message") or "").splitlines()),
        f"commit      {revision.get('commit', '')}",
    ]
    if revision.get("diff") is not None:
        lines.extend(kb_diff(revision["diff"]))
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
    if state.motion_source is not None:
        lines.append(f"  set by:   {state.motion_source}: {state.motion_note or '(no note)'}")
    command = state.command
    if command is not None:
        lines.append(f"  command:  {command.motion} for {command.duration:g} s by "
                     f"{command.source}, {command.state}")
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
    if kind == "motion":
        return (
            f"motion    {data.get('motion')} set by {data.get('source')}: {data.get('note')}"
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
    lines.extend(f"{e.t:10.3f}  {e.kind:<9}  {e.value:.6g}{_across_gap(e)}" for e in events)
    return lines


def _across_gap(event: SlipEvent) -> str:
    """The mark of an event seen on the first frames after dropped frames or a pause."""
    if not event.across_gap:
        return ""
    dropped = f"{event.gap_frames} frame{'s' if event.gap_frames != 1 else ''} dropped, "
    return f"  across a gap ({dropped if event.gap_frames else ''}{event.gap_seconds:.3f} s)"


#: The header of the demo's timeline (:func:`timeline_row`).
TIMELINE_HEADER = f"{'t (s)':>7}  {'who':<10} what"


def timeline_row(t: float, who: str, text: str) -> str:
    """One line of the demo's timeline: simulated time, who, what."""
    return f"{t:7.2f}  {who:<10} {text}"


def worker_row(t: float, kind: str, text: str) -> str:
    """One line of ``slipkb worker``'s timeline: its time (to the millisecond: a command and
    the 50 Hz joint frame after it are apart by less than 20 ms), the entry's kind, what."""
    return f"{t:9.3f}  {kind:<8} {text}"
