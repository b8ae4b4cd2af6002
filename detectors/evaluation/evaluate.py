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

**Commands and rankings: the adaptive columns.** A trial's commands (``Recording.commands``:
what the robot's controllers announced) are fused with the monitor's context by the knowledge
base's arbitration (:mod:`slipkb.detectors.algorithms.arbiter`, the same code as a worker's).
The harness runs up to four adaptive columns, so the gain of each part shows:
``Adaptive`` (commands and the ``measured`` knowledge base's rankings, when one is given, else
the knowledge base's own), ``Adaptive (monitor)`` (the same rankings, the monitor alone),
and with a measured knowledge base also ``Adaptive (kb ranks)`` and
``Adaptive (kb ranks, monitor)`` (the given knowledge base's rankings: the shipped one's are
the paper's). :mod:`.compare` sets each against the fixed detectors the task admits.

**Motion monitor confusion.** Every joint sample's true context comes from its label:
``grasp -> grasp``, ``release -> release``, ``move_base -> move_base``, and ``hold``,
``rotate_*``, ``slip_*`` -> ``hold`` (the robot itself does not move in those; a person moves
the object). Rows are true contexts, columns the monitor's reported contexts (after its
minimum dwell), counts are joint samples; ``fused`` is the same for the context the primary
adaptive column decided on (commands and monitor, fused).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from slipkb.detectors.algorithms.arbiter import arbitrate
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
from slipkb.ontology.model import ConceptualSpace, Decider, KnowledgeBase

#: The paper's three detectors (registry names), in the order of the tables' columns.
PAPER_DETECTORS: tuple[str, ...] = (
    "tactile_slip_detector",
    "force_slip_detector",
    "combined_slip_detector",
)
FIXED_COLUMNS: tuple[str, ...] = ("Tactile", "Force", "Combined")
COLUMN_OF = dict(zip(PAPER_DETECTORS, FIXED_COLUMNS, strict=True))
DETECTOR_OF = {column: name for name, column in COLUMN_OF.items()}
ADAPTIVE = "Adaptive"
ADAPTIVE_MONITOR = "Adaptive (monitor)"
ADAPTIVE_KB = "Adaptive (kb ranks)"
ADAPTIVE_KB_MONITOR = "Adaptive (kb ranks, monitor)"
#: The columns of a run with a measured knowledge base (without one, the first two adaptive).
COLUMNS: tuple[str, ...] = (
    *FIXED_COLUMNS,
    ADAPTIVE,
    ADAPTIVE_MONITOR,
    ADAPTIVE_KB,
    ADAPTIVE_KB_MONITOR,
)
#: Short headers of the text tables.
HEADERS = {
    "Tactile": "Tactile",
    "Force": "Force",
    "Combined": "Combined",
    ADAPTIVE: "Adaptive",
    ADAPTIVE_MONITOR: "-commands",
    ADAPTIVE_KB: "-measured",
    ADAPTIVE_KB_MONITOR: "-both",
}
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
    #: The simulation seed the trial was drawn with (None: a recording).
    seed: int | None = None

    @property
    def key(self) -> tuple[Hashable, ...]:
        """What makes two trials the same trial: the simulated draw, or the file."""
        if self.seed is not None:
            return ("simulated", self.seed, self.action, self.object, self.grasp, self.trial)
        return ("recorded", self.source)


@dataclass(frozen=True)
class TrialResult:
    """One trial's outcome.

    Attributes:
        info: the trial.
        segment: ``(start, end)`` of the action (s).
        fired: per column (``Tactile``, ..., ``Adaptive``, ...) whether it fired inside the
            action segment.
        direction: per column the first directional state inside the segment
            (``slip_up``/``slip_down``) or ``""``.
        adaptive_detectors: the detectors the primary adaptive column activated, in order.
        confusion: ``(n_true, n_reported)`` joint-sample counts (see :class:`Evaluation`).
        fused: the same for the primary adaptive column's context (commands and monitor).
        activated: per adaptive column the detectors it activated, in order.
    """

    info: TrialInfo
    segment: tuple[float, float]
    fired: Mapping[str, bool]
    direction: Mapping[str, str]
    adaptive_detectors: tuple[str, ...]
    confusion: np.ndarray
    fused: np.ndarray | None = None
    activated: Mapping[str, tuple[str, ...]] = field(default_factory=dict)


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
    columns: tuple[str, ...] = COLUMNS[:5]
    #: The fixed columns whose detector the task admits (the knowledge base's fixed strategy
    #: finds a controller for it in some motion context).
    admissible: tuple[str, ...] = FIXED_COLUMNS
    #: Per adaptive column: its rankings' knowledge base, whether commands count, the
    #: selection per motion context.
    adaptive: dict[str, dict[str, object]] = field(default_factory=dict)

    def counts(self, action: str, column: str) -> tuple[int, int]:
        """``(fired, trials)`` of ``column`` over the trials of ``action``."""
        rows = [r for r in self.trials if r.info.action == action]
        return sum(bool(r.fired[column]) for r in rows), len(rows)

    def table(self, actions: Sequence[str]) -> list[dict[str, object]]:
        """One row per action: ``{"action", <column>: [fired, trials], ...}``."""
        out: list[dict[str, object]] = []
        for action in actions:
            row: dict[str, object] = {"action": action}
            for column in self.columns:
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
                value, {c: [0, 0] for c in self.columns}
            )
            for c in self.columns:
                cell[c][0] += int(bool(r.fired[c]))
                cell[c][1] += 1
        return out

    def confusion(self, fused: bool = False) -> np.ndarray:
        """``(contexts, contexts)`` joint-sample counts, rows true, columns reported (by the
        monitor, or ``fused``: the primary adaptive column's context)."""
        n = len(self.contexts)
        total = np.zeros((n, n), dtype=np.int64)
        for r in self.trials:
            part = r.fused if fused else r.confusion
            if part is not None:
                total += part
        return total

    def accuracy(self, fused: bool = False) -> dict[str, float]:
        """Per true context with samples: the share of its joint samples reported right."""
        matrix = self.confusion(fused)
        return {
            name: float(matrix[i, i] / matrix[i].sum())
            for i, name in enumerate(self.contexts)
            if matrix[i].sum()
        }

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
                for c in self.columns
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
            "columns": list(self.columns),
            "admissible": list(self.admissible),
            "adaptive": self.adaptive,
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
                "accuracy": self.accuracy(),
                "fused_counts": self.confusion(fused=True).tolist(),
                "fused_accuracy": self.accuracy(fused=True),
            },
            "per_trial": [
                {
                    "action": r.info.action,
                    "object": r.info.object,
                    "grasp": r.info.grasp,
                    "trial": r.info.trial,
                    "source": r.info.source,
                    "seed": r.info.seed,
                    "segment": list(r.segment),
                    "fired": dict(r.fired),
                    "direction": dict(r.direction),
                    "adaptive_detectors": list(r.adaptive_detectors),
                    "activated": {c: list(v) for c, v in r.activated.items()},
                }
                for r in self.trials
            ],
        }


@dataclass(frozen=True)
class AdaptiveColumn:
    """One adaptive column: whose rankings select, and whether commands count.

    Attributes:
        column: its name in the tables.
        selected: the detector selected per motion context (one decision each, looked up once:
            the context space is finite).
        commands: whether the trial's commands are fused with the monitor (else the monitor
            alone sets the context).
        rankings: where its rankings came from (``measured`` or ``knowledge base``).
        kb_hash: the knowledge base that decided.
    """

    column: str
    selected: Mapping[str, str | None]
    commands: bool
    rankings: str
    kb_hash: str


class Harness:
    """Runs the detectors, the motion monitor and the selection on trials.

    Args:
        snapshot: a knowledge-base snapshot (``load_snapshot(kb_dir)``): its detectors,
            conceptual space and arbitration run; its rankings give the ``kb ranks`` columns.
        task: the task context of the adaptive columns.
        strategy: the selection strategy (None: the snapshot's default).
        min_dwell: the motion monitor's minimum dwell (s).
        measured: the same knowledge base with measured rankings (:mod:`.rankings`): its
            decisions make the primary ``Adaptive`` columns. None: the snapshot's do.
        space: a conceptual space to run the monitor with instead of the snapshot's (e.g. one
            learned from the training set).
        adaptive: False runs the fixed detectors only (a training set's measurement).
    """

    def __init__(
        self,
        snapshot: Decider,
        *,
        task: str = DEFAULT_TASK,
        strategy: str | None = None,
        min_dwell: float = 0.2,
        measured: Decider | None = None,
        space: ConceptualSpace | None = None,
        adaptive: bool = True,
    ) -> None:
        kb = snapshot.kb
        space = space or kb.conceptual_space
        if space is None:
            raise SignalError("the knowledge base has no conceptual space for the motion monitor")
        self.detectors = DetectorSet.from_kb(kb)
        self.monitor = MotionMonitor(motion_space(space), min_dwell=min_dwell)
        self.arbitration = kb.motion_arbitration
        self.task = task
        self.strategy = strategy or snapshot.default_strategy
        contexts = [m.name for m in kb.motion_contexts]
        for concept in self.monitor.concepts:
            if concept not in contexts:
                contexts.append(concept)
        self.contexts = tuple(contexts)
        deciders: list[tuple[str, Decider, bool, str]] = []
        if measured is not None:
            deciders += [
                (ADAPTIVE, measured, True, "measured"),
                (ADAPTIVE_MONITOR, measured, False, "measured"),
                (ADAPTIVE_KB, snapshot, True, "knowledge base"),
                (ADAPTIVE_KB_MONITOR, snapshot, False, "knowledge base"),
            ]
        else:
            deciders += [
                (ADAPTIVE, snapshot, True, "knowledge base"),
                (ADAPTIVE_MONITOR, snapshot, False, "knowledge base"),
            ]
        self.adaptive = tuple(
            self._column(column, decider, commands, rankings)
            for column, decider, commands, rankings in (deciders if adaptive else [])
        )
        self.selected = dict(self.adaptive[0].selected) if self.adaptive else {}
        self.kb_hash = self.adaptive[0].kb_hash if self.adaptive else snapshot.kb_hash
        self.admissible = self._admissible(snapshot)

    def _column(
        self, column: str, decider: Decider, commands: bool, rankings: str
    ) -> AdaptiveColumn:
        selected: dict[str, str | None] = {}
        kb_hash = ""
        for motion in self.contexts:
            decision = decider.decide(motion, self.task, None, self.strategy)
            selected[motion] = decision.detector
            kb_hash = decision.kb_hash
        return AdaptiveColumn(column, selected, commands, rankings, kb_hash)

    def _admissible(self, snapshot: Decider) -> tuple[str, ...]:
        """The fixed columns the task admits: the fixed strategy of the detector finds a
        controller for the task in some motion context (what the knowledge base would run).
        A knowledge base without the fixed strategy cannot say: every fixed column counts."""
        if "fixed" not in snapshot.strategies:
            return FIXED_COLUMNS
        return tuple(
            COLUMN_OF[name]
            for name in PAPER_DETECTORS
            if any(
                snapshot.decide(m, self.task, None, f"fixed:{name}").detector == name
                for m in self.contexts
            )
        )

    @property
    def columns(self) -> tuple[str, ...]:
        return (*FIXED_COLUMNS, *(a.column for a in self.adaptive))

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
                "min_dwell": self.monitor.min_dwell,
            },
            decisions=dict(self.selected),
            columns=self.columns,
            admissible=self.admissible,
            adaptive={
                a.column: {
                    "rankings": a.rankings,
                    "commands": a.commands,
                    "kb_hash": a.kb_hash,
                    "selected": dict(a.selected),
                }
                for a in self.adaptive
            },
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
        """One trial: the three detectors, the adaptive columns, the monitor's confusion."""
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
            monitored = motion.names()
            confusion = self._confusion(recording, motion.t, monitored)
            activated: dict[str, tuple[str, ...]] = {}
            fused_confusion = None
            if self.adaptive:  # a training set's measurement needs neither
                fused = self._fused(recording, motion.t, monitored)
                fused_confusion = self._confusion(recording, motion.t, fused)
            runs: dict[tuple[str | None, ...], tuple[np.ndarray, tuple[str, ...]]] = {}
            for column in self.adaptive:
                contexts = fused if column.commands else monitored
                chosen = tuple(column.selected.get(c) for c in contexts)
                if chosen not in runs:  # two columns that choose alike run once
                    runs[chosen] = self._adaptive(recording, motion.t, chosen, start, end)
                states, used = runs[chosen]
                fired[column.column], direction[column.column] = _outcome(states)
                activated[column.column] = used
        except SlipkbError as exc:
            if where in str(exc):
                raise
            raise type(exc)(f"{where}: {exc}") from exc
        primary = activated[self.adaptive[0].column] if self.adaptive else ()
        return TrialResult(
            info, (start, end), fired, direction, primary, confusion, fused_confusion, activated
        )

    def _fused(self, recording: Recording, t: np.ndarray, monitored: list[str]) -> list[str]:
        """The context per joint sample with the trial's commands fused in (the arbiter)."""
        known = set(self.contexts)
        for k, command in enumerate(recording.commands):
            if command.motion not in known:
                raise SignalError(
                    f"command {k} ({command.source} at t={command.t:.3f} s) names the motion "
                    f"context {command.motion!r}, which the knowledge base does not have; "
                    f"valid: {', '.join(self.contexts)}"
                )
        fused = arbitrate(t.tolist(), monitored, recording.commands, self.arbitration)
        return [a.motion or monitored[k] for k, a in enumerate(fused)]

    def _adaptive(
        self,
        recording: Recording,
        t_joint: np.ndarray,
        chosen: Sequence[str | None],
        start: float,
        end: float,
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """States of the selected detector inside the action segment, and the detectors used.

        ``chosen`` is the detector selected at each joint sample; each run of one detector is
        a fresh activation (§3.3) over the stream samples inside the run.
        """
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

    def _confusion(
        self, recording: Recording, t: np.ndarray, reported: Sequence[str]
    ) -> np.ndarray:
        labels = recording.labels
        assert labels is not None  # action_segment checked it
        index = {c: i for i, c in enumerate(self.contexts)}
        at = np.searchsorted(labels.t, t, side="right") - 1
        true_names = [labels.names[i] if i >= 0 else HOLD for i in at.tolist()]
        true_idx = np.array(
            [index[TRUE_CONTEXT.get(n, "hold")] for n in true_names], dtype=np.int64
        )
        rep_idx = np.array([index[c] for c in reported], dtype=np.int64)
        n = len(self.contexts)
        return np.bincount(true_idx * n + rep_idx, minlength=n * n).reshape(n, n)


def check_apart(training: Iterable[TrialInfo], test: Iterable[TrialInfo]) -> None:
    """Refuse a training set that shares a trial or a seed with the test set.

    Measured rankings (or a learned monitor) judged on the trials they were measured on would
    report their fit, not how they do on trials they have not seen. Two trials are the same
    when :attr:`TrialInfo.key` is (the simulated draw, or the same file); simulated trials must
    also not share a trial seed.

    Raises:
        SignalError: naming the first shared trial or seed.
    """
    train = list(training)
    held = list(test)
    keys = {info.key: info for info in train}
    for info in held:
        if info.key in keys:
            raise SignalError(
                f"the training and test sets share the trial {info.source or info.key}: "
                "rankings measured on a trial must be evaluated on others (another "
                "--train-seed or other --train-recordings)"
            )
    seeds = {info.seed for info in train if info.seed is not None}
    shared = sorted(s for s in {info.seed for info in held if info.seed is not None} if s in seeds)
    if shared:
        raise SignalError(
            f"the training and test sets share the simulation seed {shared[0]}: choose "
            "another --train-seed"
        )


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
    """Tables 1 and 2 and the confusion matrices as plain text (the paper's layout + the
    adaptive columns)."""
    width = max(len(t) for t in ACTION_TITLES.values()) + 2
    cells = 10
    columns = result.columns
    lines: list[str] = []

    def block(title: str, kind: str, actions: Sequence[str]) -> None:
        lines.append(title)
        lines.append(" " * width + f"{kind:^{cells * len(columns)}}")
        lines.append(" " * width + "".join(f"{HEADERS.get(c, c):>{cells}}" for c in columns))
        for action in actions:
            row = ACTION_TITLES.get(action, action).ljust(width)
            for column in columns:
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
    lines.append(f"Adaptive columns (task {result.task}, strategy {result.strategy}):")
    for column, about in result.adaptive.items():
        selected = about["selected"]
        assert isinstance(selected, dict)
        how = "commands + monitor" if about["commands"] else "monitor only"
        lines.append(
            f"  {HEADERS.get(column, column):>9}  {column}: {how}, {about['rankings']} rankings; "
            + ", ".join(f"{m} -> {_short(d)}" for m, d in selected.items())
        )
    lines.append("")
    for fused in (False, True):
        lines.extend(_confusion_lines(result, fused))
    return "\n".join(lines)


def _short(detector: object) -> str:
    return str(detector).removesuffix("_slip_detector") if detector else "none"


def _confusion_lines(result: Evaluation, fused: bool) -> list[str]:
    matrix = result.confusion(fused)
    if not matrix.sum():
        return []
    names = result.contexts
    cw = max(10, max(len(n) for n in names) + 2)
    title = (
        "Fused context (commands + monitor, the Adaptive column's): joint samples, rows true."
        if fused
        else "Motion monitor alone: joint samples, rows true context (labels), columns reported."
    )
    lines = [title, " " * cw + "".join(f"{n:>{cw}}" for n in names)]
    for i, name in enumerate(names):
        total = int(matrix[i].sum())
        if total == 0:
            continue
        lines.append(
            name.ljust(cw)
            + "".join(f"{int(v):>{cw}}" for v in matrix[i])
            + f"   ({100.0 * matrix[i, i] / total:.1f} % right)"
        )
    lines.append("")
    return lines


def table_rows_csv(result: Evaluation, actions: Sequence[str]) -> list[list[str]]:
    """A table in the paper's layout for CSV: action, then ``k/n`` per column, then rates."""
    columns = result.columns
    header = ["action", *columns, *(f"{c}_rate" for c in columns)]
    rows = [header]
    for action in actions:
        counts = [result.counts(action, c) for c in columns]
        rows.append(
            [action]
            + [f"{k}/{n}" for k, n in counts]
            + [f"{k / n:.3f}" if n else "" for k, n in counts]
        )
    return rows
