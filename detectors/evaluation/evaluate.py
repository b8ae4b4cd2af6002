"""The paper's evaluation (§2.2, Tables 1-2) with an adaptive column and the motion monitor.

For every labelled trial (``hold -> <action> -> hold``) each detector runs over the whole trial
(activated at its start, so the force detector tares the object's weight from the first
``tare_samples`` wrench samples, as in :mod:`.force`). A detector **fires** in a trial when
its per-sample state is a slip (``slip``, ``slip_up`` or ``slip_down``) at any output sample
inside the action segment ``[start, end)`` of the labels. Non-slip actions count false
positives (Table 1), slip actions true positives (Table 2); the direction of a directional
detector is reported beside, not used for the count (the paper counts detections).

**Adaptive.** The motion monitor (:mod:`.motion`, the knowledge base's conceptual space) runs
on the trial's joint stream; at every moment the active detector is the one the knowledge
base selects for the reported motion context (``Snapshot.decide(motion, task, sensors,
strategy)``). As §3.3 says, a detector is activated only when the selection changes: each run
of one selected detector is a fresh activation (force taring restarts there) over the stream
samples inside that run. The adaptive column fires when the detector active at a sample is
in a slip state there, inside the action segment. The task context is fixed for the run
(default ``carry``: the paper's trials hold an object while the base moves or a person
disturbs it, which is carrying; the task also fixes which detectors are admissible through
the controller that must consume their output, so other tasks give other adaptive columns).

**Motion monitor confusion.** Every joint sample's true context comes from its label:
``grasp -> grasp``, ``release -> release``, ``move_base -> move_base``, and ``hold``,
``rotate_*``, ``slip_*`` -> ``hold`` (the robot itself does not move in those; a person moves
the object). Rows are true contexts, columns the monitor's reported contexts (after its
minimum dwell), counts are joint samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from slipkb.detectors.algorithms.events import NONE, SLIP_DOWN, SLIP_UP
from slipkb.detectors.algorithms.frames import SlipTrace
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
    TactileParameters,
    motion_space,
)
from slipkb.detectors.algorithms.registry import DETECTORS, Parameters
from slipkb.detectors.algorithms.streams import Recording, TactileStream, WrenchStream
from slipkb.detectors.sim.simulator import ACTIONS, HOLD, SLIP_ACTIONS, action_segment
from slipkb.ontology.errors import SignalError, SlipkbError
from slipkb.ontology.model import Decider, KnowledgeBase

#: The paper's three detectors (registry names), in the order of the tables' columns.
PAPER_DETECTORS: tuple[str, ...] = (
    "tactile_slip_detector",
    "force_slip_detector",
    "combined_slip_detector",
)
COLUMNS: tuple[str, ...] = ("Tactile", "Force", "Combined", "Adaptive")
COLUMN_OF = dict(zip(PAPER_DETECTORS, COLUMNS[:3], strict=True))
#: Table 1 rows (non-slip actions) and Table 2 rows (slip actions), in the paper's order.
TABLE1_ACTIONS: tuple[str, ...] = tuple(a for a in ACTIONS if a not in SLIP_ACTIONS)
TABLE2_ACTIONS: tuple[str, ...] = SLIP_ACTIONS
ACTION_TITLES = {
    "grasp": "grasp",
    "move_base": "move base",
    "release": "release",
    "rotate_ccw": "rotate counter-clockwise",
    "rotate_cw": "rotate clockwise",
    "slip_down": "slip downwards",
    "slip_up": "slip up",
}
#: Ground-truth motion context of each label (module docstring).
TRUE_CONTEXT = {
    "grasp": "grasp",
    "release": "release",
    "move_base": "move_base",
    HOLD: "hold",
    "rotate_ccw": "hold",
    "rotate_cw": "hold",
    "slip_down": "hold",
    "slip_up": "hold",
}
DEFAULT_TASK = "carry"


@dataclass(frozen=True)
class DetectorSet:
    """The paper's detectors with their parameters as the knowledge base states them.

    Run through the detector registry (:mod:`slipkb.detectors.algorithms.registry`), so the
    evaluation runs exactly what a worker would.
    """

    parameters: Mapping[str, Parameters]

    @classmethod
    def from_kb(cls, kb: KnowledgeBase) -> DetectorSet:
        return cls(
            {name: DETECTORS[name].parameters(kb.detector(name), kb) for name in PAPER_DETECTORS}
        )

    @property
    def force(self) -> ForceParameters:
        params = self.parameters["force_slip_detector"]
        assert isinstance(params, ForceParameters)  # the registry reads these types
        return params

    @property
    def tactile(self) -> TactileParameters:
        params = self.parameters["tactile_slip_detector"]
        assert isinstance(params, TactileParameters)
        return params

    @property
    def combined(self) -> CombinedParameters:
        params = self.parameters["combined_slip_detector"]
        assert isinstance(params, CombinedParameters)
        return params

    def run(self, name: str, recording: Recording) -> SlipTrace:
        """Run detector ``name`` (activated at the first sample of the streams given)."""
        return DETECTORS[name].trace(recording, self.parameters[name])


def _need(stream: Any, what: str, recording: Recording) -> Any:
    if stream is None:
        raise SignalError(
            f"{recording.source or 'recording'}: no {what} stream; the evaluation needs it"
        )
    return stream


@dataclass(frozen=True)
class TrialInfo:
    """Where a trial came from (simulated spec or a file and its manifest entry)."""

    action: str
    object: str = "unknown"
    grasp: str = "unknown"
    trial: int = 0
    source: str = ""


@dataclass(frozen=True)
class TrialResult:
    """One trial's outcome.

    Attributes:
        info: the trial.
        segment: ``(start, end)`` of the action (s).
        fired: per column (``Tactile``, ``Force``, ``Combined``, ``Adaptive``) whether it fired
            inside the action segment.
        direction: per column the first directional state inside the segment
            (``slip_up``/``slip_down``) or ``""``.
        adaptive_detectors: the detectors the adaptive column activated, in order.
        confusion: ``(n_true, n_reported)`` joint-sample counts (see :class:`Evaluation`).
    """

    info: TrialInfo
    segment: tuple[float, float]
    fired: Mapping[str, bool]
    direction: Mapping[str, str]
    adaptive_detectors: tuple[str, ...]
    confusion: np.ndarray


@dataclass
class Evaluation:
    """All trials of one run and the tables built from them."""

    task: str
    strategy: str
    kb_hash: str
    contexts: tuple[str, ...]  # rows/columns of the confusion matrix
    thresholds: dict[str, float]
    trials: list[TrialResult] = field(default_factory=list)
    decisions: dict[str, str | None] = field(default_factory=dict)

    def counts(self, action: str, column: str) -> tuple[int, int]:
        """``(fired, trials)`` of ``column`` over the trials of ``action``."""
        rows = [r for r in self.trials if r.info.action == action]
        return sum(bool(r.fired[column]) for r in rows), len(rows)

    def table(self, actions: Sequence[str]) -> list[dict[str, object]]:
        """One row per action: ``{"action", <column>: [fired, trials], ...}``."""
        out: list[dict[str, object]] = []
        for action in actions:
            row: dict[str, object] = {"action": action}
            for column in COLUMNS:
                row[column] = list(self.counts(action, column))
            out.append(row)
        return out

    def breakdown(self, attribute: str) -> dict[str, dict[str, dict[str, list[int]]]]:
        """Counts per action and per value of ``attribute`` (``object`` or ``grasp``).

        Returns:
            ``{action: {value: {column: [fired, trials]}}}``.
        """
        out: dict[str, dict[str, dict[str, list[int]]]] = {}
        for r in self.trials:
            value = str(getattr(r.info, attribute))
            cell = out.setdefault(r.info.action, {}).setdefault(
                value, {c: [0, 0] for c in COLUMNS}
            )
            for c in COLUMNS:
                cell[c][0] += int(bool(r.fired[c]))
                cell[c][1] += 1
        return out

    def confusion(self) -> np.ndarray:
        """``(contexts, contexts)`` joint-sample counts, rows true, columns reported."""
        if not self.trials:
            return np.zeros((len(self.contexts), len(self.contexts)), dtype=np.int64)
        return np.asarray(sum(r.confusion for r in self.trials), dtype=np.int64)

    def direction_counts(self) -> dict[str, dict[str, list[int]]]:
        """Per slip action and column: ``[correct direction, fired]``."""
        out: dict[str, dict[str, list[int]]] = {}
        for action in TABLE2_ACTIONS:
            rows = [r for r in self.trials if r.info.action == action]
            out[action] = {
                c: [
                    sum(r.fired[c] and r.direction[c] == action for r in rows),
                    sum(bool(r.fired[c]) for r in rows),
                ]
                for c in COLUMNS
            }
        return out

    def to_json(self) -> dict[str, object]:
        matrix = self.confusion()
        return {
            "task": self.task,
            "strategy": self.strategy,
            "kb_hash": self.kb_hash,
            "thresholds": self.thresholds,
            "decisions": self.decisions,
            "trials": len(self.trials),
            "table1_false_positives": self.table(TABLE1_ACTIONS),
            "table2_true_positives": self.table(TABLE2_ACTIONS),
            "direction_correct": self.direction_counts(),
            "by_object": self.breakdown("object"),
            "by_grasp": self.breakdown("grasp"),
            "motion_confusion": {
                "contexts": list(self.contexts),
                "rows": "true context (from labels)",
                "columns": "reported by the motion monitor",
                "counts": matrix.tolist(),
            },
            "per_trial": [
                {
                    "action": r.info.action,
                    "object": r.info.object,
                    "grasp": r.info.grasp,
                    "trial": r.info.trial,
                    "source": r.info.source,
                    "segment": list(r.segment),
                    "fired": dict(r.fired),
                    "direction": dict(r.direction),
                    "adaptive_detectors": list(r.adaptive_detectors),
                }
                for r in self.trials
            ],
        }


class Harness:
    """Runs the detectors, the motion monitor and the selection on trials.

    Args:
        snapshot: a knowledge-base snapshot (``load_snapshot(kb_dir)``).
        task: the task context of the adaptive column.
        strategy: the selection strategy (None: the snapshot's default).
        min_dwell: the motion monitor's minimum dwell (s).
    """

    def __init__(
        self,
        snapshot: Decider,
        *,
        task: str = DEFAULT_TASK,
        strategy: str | None = None,
        min_dwell: float = 0.2,
    ) -> None:
        kb = snapshot.kb
        if kb.conceptual_space is None:
            raise SignalError("the knowledge base has no conceptual space for the motion monitor")
        self.detectors = DetectorSet.from_kb(kb)
        self.monitor = MotionMonitor(motion_space(kb.conceptual_space), min_dwell=min_dwell)
        self.task = task
        self.strategy = strategy or snapshot.default_strategy
        contexts = [m.name for m in kb.motion_contexts]
        for concept in self.monitor.concepts:
            if concept not in contexts:
                contexts.append(concept)
        self.contexts = tuple(contexts)
        # The context space is finite: one decision per motion context, looked up once.
        self.selected: dict[str, str | None] = {}
        kb_hash = ""
        for motion in self.contexts:
            decision = snapshot.decide(motion, task, None, self.strategy)
            self.selected[motion] = decision.detector
            kb_hash = decision.kb_hash
        self.kb_hash = kb_hash

    def new_evaluation(self) -> Evaluation:
        return Evaluation(
            task=self.task,
            strategy=self.strategy,
            kb_hash=self.kb_hash,
            contexts=self.contexts,
            thresholds={
                "force": self.detectors.force.threshold,
                "tactile": self.detectors.tactile.threshold,
                "combined_force": self.detectors.combined.force.threshold,
                "combined_tactile": self.detectors.combined.tactile.threshold,
                "tare_samples": float(self.detectors.force.tare_samples),
            },
            decisions=dict(self.selected),
        )

    def evaluate(
        self,
        trials: Iterable[tuple[TrialInfo, Recording]],
        *,
        progress: Callable[[Iterator[tuple[TrialInfo, Recording]]], Iterable[Any]] | None = None,
    ) -> Evaluation:
        """Evaluate every trial; ``progress`` may wrap the iteration (e.g. with tqdm)."""
        result = self.new_evaluation()
        items: Iterable[tuple[TrialInfo, Recording]] = iter(trials)
        if progress is not None:
            items = progress(iter(trials))
        for info, recording in items:
            result.trials.append(self.trial(info, recording))
        return result

    def trial(self, info: TrialInfo, recording: Recording) -> TrialResult:
        """One trial: the three detectors, the adaptive selection, the monitor's confusion."""
        where = recording.source or info.source or "recording"
        try:
            start, end = action_segment(recording)
            fired: dict[str, bool] = {}
            direction: dict[str, str] = {}
            for name in PAPER_DETECTORS:
                trace = self.detectors.run(name, recording)
                inside = (trace.t >= start) & (trace.t < end)
                fired[COLUMN_OF[name]], direction[COLUMN_OF[name]] = _outcome(trace.states[inside])
            joints = _need(recording.joints, "joint", recording)
            motion = self.monitor.classify(joints)
            states, used = self._adaptive(recording, motion.t, motion.reported, start, end)
            fired["Adaptive"], direction["Adaptive"] = _outcome(states)
            confusion = self._confusion(recording, motion.t, motion.reported)
        except SlipkbError as exc:
            if where in str(exc):
                raise
            raise type(exc)(f"{where}: {exc}") from exc
        return TrialResult(info, (start, end), fired, direction, used, confusion)

    def _adaptive(
        self,
        recording: Recording,
        t_joint: np.ndarray,
        reported: np.ndarray,
        start: float,
        end: float,
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """States of the selected detector inside the action segment, and the detectors used."""
        concepts = self.monitor.concepts
        chosen = [self.selected.get(concepts[int(i)]) for i in reported.tolist()]
        # Runs of one selected detector: [t of first sample, t of the next run's first sample).
        runs: list[tuple[float, float, str | None]] = []
        for k, name in enumerate(chosen):
            if runs and runs[-1][2] == name:
                continue
            t_on = 0.0 if not runs else float(t_joint[k])
            if runs:
                runs[-1] = (runs[-1][0], t_on, runs[-1][2])
            runs.append((t_on, math.inf, name))
        states: list[np.ndarray] = []
        used: list[str] = []
        for t_on, t_off, name in runs:
            if name is None:
                continue
            used.append(name)
            lo, hi = max(t_on, start), min(t_off, end)
            if lo >= hi:
                continue
            trace = self.detectors.run(name, _window(recording, t_on, t_off))
            inside = (trace.t >= lo) & (trace.t < hi)
            states.append(trace.states[inside])
        merged = np.concatenate(states) if states else np.zeros(0, dtype=np.int8)
        return merged, tuple(used)

    def _confusion(self, recording: Recording, t: np.ndarray, reported: np.ndarray) -> np.ndarray:
        labels = recording.labels
        assert labels is not None  # action_segment checked it
        index = {c: i for i, c in enumerate(self.contexts)}
        at = np.searchsorted(labels.t, t, side="right") - 1
        true_names = [labels.names[i] if i >= 0 else HOLD for i in at.tolist()]
        true_idx = np.array(
            [index[TRUE_CONTEXT.get(n, "hold")] for n in true_names], dtype=np.int64
        )
        concept_idx = np.array([index[c] for c in self.monitor.concepts], dtype=np.int64)
        rep_idx = concept_idx[reported]
        n = len(self.contexts)
        return np.bincount(true_idx * n + rep_idx, minlength=n * n).reshape(n, n)


def _outcome(states: np.ndarray) -> tuple[bool, str]:
    """Whether any state is a slip, and the first directional one (``""`` if none)."""
    fired = bool(np.any(states != NONE))
    directional = states[(states == SLIP_UP) | (states == SLIP_DOWN)]
    if directional.size == 0:
        return fired, ""
    return fired, "slip_up" if int(directional[0]) == SLIP_UP else "slip_down"


def _window(recording: Recording, t_on: float, t_off: float) -> Recording:
    """The recording's tactile and wrench samples with ``t_on <= t < t_off`` (an activation)."""
    tactile, wrench = recording.tactile, recording.wrench
    tac = None
    if tactile is not None:
        keep = (tactile.t >= t_on) & (tactile.t < t_off)
        tac = TactileStream(
            t=tactile.t[keep],
            seq=tactile.seq[keep],
            pads=tuple(p[keep] for p in tactile.pads),
            pad_names=tactile.pad_names,
        )
    wre = None
    if wrench is not None:
        keep = (wrench.t >= t_on) & (wrench.t < t_off)
        wre = WrenchStream(
            t=wrench.t[keep],
            seq=wrench.seq[keep],
            force=wrench.force[keep],
            torque=wrench.torque[keep],
            frame_id=wrench.frame_id,
        )
    return Recording(
        start_ns=recording.start_ns,
        tactile=tac,
        wrench=wre,
        joints=None,
        labels=recording.labels,
        source=recording.source,
        meta=recording.meta,
    )


# --- presentation ---------------------------------------------------------------------------


def format_tables(result: Evaluation) -> str:
    """Tables 1 and 2 and the confusion matrix as plain text (the paper's layout + Adaptive)."""
    width = max(len(t) for t in ACTION_TITLES.values()) + 2
    cells = 10
    lines: list[str] = []

    def block(title: str, kind: str, actions: Sequence[str]) -> None:
        lines.append(title)
        lines.append(" " * width + f"{kind:^{cells * len(COLUMNS)}}")
        lines.append(" " * width + "".join(f"{c:>{cells}}" for c in COLUMNS))
        for action in actions:
            row = ACTION_TITLES.get(action, action).ljust(width)
            for column in COLUMNS:
                k, n = result.counts(action, column)
                row += f"{k}/{n}".rjust(cells)
            lines.append(row)
        lines.append("")

    block(
        "Table 1. Non-slip actions: trials in which a detector fired.",
        "False positives",
        TABLE1_ACTIONS,
    )
    block(
        "Table 2. Slip actions: trials in which a detector fired.", "True positives", TABLE2_ACTIONS
    )
    lines.append(
        f"Adaptive: task {result.task}, strategy {result.strategy}; selected per motion context: "
        + ", ".join(f"{m} -> {d or 'none'}" for m, d in result.decisions.items())
    )
    lines.append("")
    matrix = result.confusion()
    names = result.contexts
    cw = max(10, max(len(n) for n in names) + 2)
    lines.append("Motion monitor: joint samples, rows true context (labels), columns reported.")
    lines.append(" " * cw + "".join(f"{n:>{cw}}" for n in names))
    for i, name in enumerate(names):
        total = int(matrix[i].sum())
        if total == 0:
            continue
        lines.append(
            name.ljust(cw)
            + "".join(f"{int(v):>{cw}}" for v in matrix[i])
            + f"   ({100.0 * matrix[i, i] / total:.1f} % right)"
        )
    return "\n".join(lines)


def table_rows_csv(result: Evaluation, actions: Sequence[str]) -> list[list[str]]:
    """A table in the paper's layout for CSV: action, then ``k/n`` per column, then rates."""
    header = ["action", *COLUMNS, *(f"{c}_rate" for c in COLUMNS)]
    rows = [header]
    for action in actions:
        counts = [result.counts(action, c) for c in COLUMNS]
        rows.append(
            [action]
            + [f"{k}/{n}" for k, n in counts]
            + [f"{k / n:.3f}" if n else "" for k, n in counts]
        )
    return rows
