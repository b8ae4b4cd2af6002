"""The motion monitor scored against a labelled recording (``slipkb monitor``).

Rules (so the figures can be recomputed by hand):

* Every joint-state sample is one vote. Its **true context** is the label in force at its time
  (a label lasts until the next one) mapped through ``mapping`` (label -> motion context).
  Samples before the first label and samples under a label that is not in ``mapping`` are
  **not scored**; they are counted (``unscored``), never silently dropped.
* Its **predicted context** is what the monitor *reports* at that sample (after the dwell
  filter, as a worker reports it), from a run over the whole joint stream given: the dwell
  state at a scored sample depends on the samples before it, scored or not.
* ``accuracy`` = correct / scored; per context, ``recall`` = correct / true samples of it and
  ``precision`` = correct / samples reported as it (None where the denominator is 0).
* The **majority baseline** always predicts the context with the most true samples; its
  accuracy is that context's share of the scored samples. A monitor below it has learned
  nothing that a constant would not give.

The confusion matrix's rows are true contexts, its columns reported contexts, both over
:attr:`MonitorScore.contexts` (the space's concepts, then the mapped contexts it lacks).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from slipkb.detectors.algorithms.motion import MotionTrace
from slipkb.detectors.algorithms.streams import Labels


@dataclass(frozen=True)
class ContextScore:
    """One context's figures (joint samples)."""

    context: str
    true: int  # samples whose label maps to it
    reported: int  # scored samples the monitor reported as it
    correct: int

    @property
    def recall(self) -> float | None:
        return self.correct / self.true if self.true else None

    @property
    def precision(self) -> float | None:
        return self.correct / self.reported if self.reported else None


@dataclass(frozen=True)
class MonitorScore:
    """The monitor against the labels (module docstring for the rules).

    Attributes:
        concepts: the space's concepts (what the monitor can report).
        contexts: rows and columns of ``confusion``.
        confusion: ``(n, n)`` joint-sample counts, rows true, columns reported.
        samples: joint samples in the run.
        unscored: label (``"(before the first label)"`` for samples before one) -> samples not
            scored because the label is in no mapping.
        scored_mask: ``(samples,)`` True where a sample was scored.
        truth: ``(samples,)`` index into ``contexts`` of the true context, -1 where unscored.
        predicted: ``(samples,)`` index into ``contexts`` of the reported context.
    """

    concepts: tuple[str, ...]
    contexts: tuple[str, ...]
    confusion: np.ndarray
    samples: int
    unscored: Mapping[str, int]
    scored_mask: np.ndarray
    truth: np.ndarray
    predicted: np.ndarray

    @property
    def scored(self) -> int:
        return int(self.confusion.sum())

    @property
    def correct(self) -> int:
        return int(np.trace(self.confusion))

    @property
    def accuracy(self) -> float | None:
        return self.correct / self.scored if self.scored else None

    def per_context(self) -> list[ContextScore]:
        """Figures of every context that is true or reported at least once."""
        true = self.confusion.sum(axis=1)
        reported = self.confusion.sum(axis=0)
        return [
            ContextScore(c, int(true[i]), int(reported[i]), int(self.confusion[i, i]))
            for i, c in enumerate(self.contexts)
            if true[i] or reported[i]
        ]

    def majority(self) -> tuple[str, float] | None:
        """The most frequent true context and the accuracy of always predicting it."""
        if not self.scored:
            return None
        true = self.confusion.sum(axis=1)
        i = int(np.argmax(true))  # ties: the earlier context
        return self.contexts[i], float(true[i]) / self.scored

    def to_json(self) -> dict[str, Any]:
        majority = self.majority()
        return {
            "samples": self.samples,
            "scored": self.scored,
            "correct": self.correct,
            "accuracy": self.accuracy,
            "majority_baseline": None
            if majority is None
            else {"context": majority[0], "accuracy": majority[1]},
            "unscored": dict(self.unscored),
            "contexts": list(self.contexts),
            "per_context": {
                s.context: {
                    "true": s.true,
                    "reported": s.reported,
                    "correct": s.correct,
                    "recall": s.recall,
                    "precision": s.precision,
                }
                for s in self.per_context()
            },
            "confusion": {
                "rows": "true context (labels through --map)",
                "columns": "reported by the motion monitor",
                "matrix": self.confusion.tolist(),
            },
        }


BEFORE_FIRST_LABEL = "(before the first label)"


def score(trace: MotionTrace, labels: Labels, mapping: Mapping[str, str]) -> MonitorScore:
    """Score a monitor run (:meth:`MotionMonitor.classify`) against ``labels``.

    Args:
        trace: the monitor's run over a joint stream.
        labels: the ground truth.
        mapping: label -> motion context; labels not in it are not scored.
    """
    contexts = tuple(dict.fromkeys([*trace.concepts, *mapping.values()]))
    index = {c: i for i, c in enumerate(contexts)}
    at = np.searchsorted(labels.t, trace.t, side="right") - 1
    label_of = np.array([*labels.names, BEFORE_FIRST_LABEL], dtype=object)
    # -1 (before the first label) picks the sentinel at the end.
    names = label_of[np.where(at >= 0, at, len(labels.names))]
    truth = np.array([index[mapping[n]] if n in mapping else -1 for n in names], dtype=np.intp)
    predicted = np.array([index[c] for c in trace.concepts], dtype=np.intp)[trace.reported]
    mask = truth >= 0
    n = len(contexts)
    confusion = np.bincount(truth[mask] * n + predicted[mask], minlength=n * n).reshape(n, n)
    unscored: dict[str, int] = {}
    for name in names[~mask].tolist():
        unscored[name] = unscored.get(name, 0) + 1
    return MonitorScore(
        concepts=trace.concepts,
        contexts=contexts,
        confusion=confusion,
        samples=len(trace.t),
        unscored=unscored,
        scored_mask=mask,
        truth=truth,
        predicted=predicted,
    )


def figure_timeline(path: Path, trace: MotionTrace, result: MonitorScore, *, title: str) -> Path:
    """PNG: true context (labels through the map) and the monitor's reported one over time,
    with the monitor's confidence below; unscored stretches are left blank in the truth row."""
    import matplotlib

    matplotlib.use("Agg")  # files only, never a window
    import matplotlib.pyplot as plt

    contexts = result.contexts
    fig, (ax, ax_c) = plt.subplots(
        2, 1, figsize=(10, 4.2), sharex=True, height_ratios=(3, 1), constrained_layout=True
    )
    truth = np.where(result.scored_mask, result.truth, np.nan).astype(np.float64)
    ax.step(trace.t, truth + 0.08, where="post", color="black", lw=2.2, label="truth (labels)")
    ax.step(trace.t, result.predicted - 0.08, where="post", color="tab:orange", lw=1.4,
            label="motion monitor (reported)")
    wrong = result.scored_mask & (result.truth != result.predicted)
    ax.fill_between(trace.t, -0.5, len(contexts) - 0.5, where=wrong, step="post",
                    color="red", alpha=0.12, lw=0, label="disagree")
    ax.set_yticks(range(len(contexts)), contexts, fontsize=8)
    ax.set_ylim(-0.5, len(contexts) - 0.5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    accuracy = result.accuracy
    majority = result.majority()
    figures = "no scored samples" if accuracy is None or majority is None else (
        f"accuracy {accuracy:.3f} over {result.scored} samples; "
        f"always {majority[0]}: {majority[1]:.3f}"
    )
    ax.set_title(f"{title}\n{figures}", fontsize=9)
    ax_c.plot(trace.t, np.clip(trace.confidence, 0.0, 1.0), color="grey", lw=0.8)
    ax_c.set_ylim(0, 1)
    ax_c.set_ylabel("confidence", fontsize=8)
    ax_c.set_xlabel("time from the start of the recording (s)")
    ax_c.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
