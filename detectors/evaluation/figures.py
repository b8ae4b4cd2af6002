"""PNG figures of the evaluation (matplotlib, Agg backend: no display needed).

* :func:`figure_slip_down` - the paper's Fig. 1 for one slip-downwards trial: (a) the raw
  force/torque of the wrench sensor, (b) the tactile slip signal of eq. 7 with the threshold.
* :func:`figure_counts` - the per-action counts of Tables 1-2 as grouped bars.
* :func:`figure_confusion` - the motion monitor's confusion matrix.
* :func:`figure_adaptive` - each adaptive column against the fixed detectors the task admits.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before pyplot: files only, never a window

import matplotlib.pyplot as plt
import numpy as np
from slipkb.detectors.algorithms.frames import SlipTrace
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.evaluation.evaluate import (
    ACTION_TITLES,
    FIXED_COLUMNS,
    TABLE1_ACTIONS,
    TABLE2_ACTIONS,
    Evaluation,
)


def figure_slip_down(
    path: Path,
    recording: Recording,
    tactile: SlipTrace,
    threshold: float,
    segment: tuple[float, float],
    *,
    title: str = "",
) -> Path:
    """Fig. 1 of the paper for one trial; returns ``path``."""
    wrench = recording.wrench
    if wrench is None:
        raise ValueError("figure_slip_down needs the wrench stream")
    fig, (ax_f, ax_t) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, constrained_layout=True)
    for k, axis in enumerate("xyz"):
        ax_f.plot(wrench.t, wrench.force[:, k], label=f"F{axis} (N)")
    for k, axis in enumerate("xyz"):
        ax_f.plot(wrench.t, wrench.torque[:, k], linestyle="--", label=f"T{axis} (Nm)")
    ax_f.set_ylabel("force / torque")
    ax_f.set_title("(a) force/torque sensor raw output (sensor frame)")
    ax_f.legend(ncol=6, fontsize=7, loc="lower left")
    ax_t.plot(tactile.t, tactile.value, color="black", label="slip_tactile (eq. 7)")
    ax_t.axhline(threshold, color="red", linestyle=":", label=f"threshold {threshold:g}")
    ax_t.set_ylabel("slip_tactile")
    ax_t.set_xlabel("time (s)")
    ax_t.set_title("(b) tactile slip signal")
    ax_t.legend(fontsize=7, loc="upper left")
    for ax in (ax_f, ax_t):
        ax.axvspan(segment[0], segment[1], color="orange", alpha=0.15, lw=0)
        ax.grid(alpha=0.3)
    fig.suptitle(title or "A slip downwards (shaded: the labelled action)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_counts(path: Path, result: Evaluation, *, title: str = "") -> Path:
    """Grouped bars: per action, the share of trials in which each column fired."""
    actions = (*TABLE1_ACTIONS, *TABLE2_ACTIONS)
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    columns = result.columns
    width = 0.8 / len(columns)
    x = np.arange(len(actions))
    for j, column in enumerate(columns):
        rates = []
        for action in actions:
            k, n = result.counts(action, column)
            rates.append(k / n if n else 0.0)
        ax.bar(x + (j - (len(columns) - 1) / 2) * width, rates, width, label=column)
    ax.axvline(len(TABLE1_ACTIONS) - 0.5, color="grey", linestyle="--")
    ax.text(
        len(TABLE1_ACTIONS) / 2 - 0.5,
        1.04,
        "false positives (lower is better)",
        ha="center",
        fontsize=8,
    )
    ax.text(
        len(TABLE1_ACTIONS) + len(TABLE2_ACTIONS) / 2 - 0.5,
        1.04,
        "true positives (higher is better)",
        ha="center",
        fontsize=8,
    )
    ax.set_xticks(x, [ACTION_TITLES[a] for a in actions], rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("share of trials with a slip detected")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(
        title or f"Detections per action (task {result.task}, {result.strategy})", fontsize=10
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_confusion(path: Path, result: Evaluation) -> Path:
    """The motion monitor's confusion matrix, each row normalised to 1."""
    matrix = result.confusion().astype(np.float64)
    totals = matrix.sum(axis=1, keepdims=True)
    share = np.divide(matrix, totals, out=np.zeros_like(matrix), where=totals > 0)
    names = result.contexts
    fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
    ax.imshow(share, vmin=0, vmax=1, cmap="Blues")
    for i in range(len(names)):
        for j in range(len(names)):
            if matrix[i, j]:
                ax.text(
                    j,
                    i,
                    f"{share[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if share[i, j] > 0.6 else "black",
                )
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel("reported by the motion monitor")
    ax.set_ylabel("true context (labels)")
    ax.set_title("Motion monitor, share of joint samples", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_adaptive(path: Path, result: Evaluation, *, title: str = "") -> Path:
    """Per action: each fixed detector the task admits (grey) and each adaptive column
    (colour), false positives above (lower is better), true positives below (higher)."""
    fixed = [c for c in result.columns if c in result.admissible]
    adaptive = [c for c in result.columns if c not in FIXED_COLUMNS]
    columns = fixed + adaptive
    fig, axes = plt.subplots(
        2, 1, figsize=(10, 6.5), constrained_layout=True,
        gridspec_kw={"height_ratios": [len(TABLE1_ACTIONS), len(TABLE2_ACTIONS) + 1]},
    )
    greys = ["0.75", "0.55", "0.35"]
    colours = ["tab:red", "tab:orange", "tab:blue", "tab:cyan"]
    for ax, actions, what in (
        (axes[0], TABLE1_ACTIONS, "false positives (lower is better)"),
        (axes[1], TABLE2_ACTIONS, "true positives (higher is better)"),
    ):
        width = 0.8 / len(columns)
        x = np.arange(len(actions))
        for j, column in enumerate(columns):
            counts = [result.counts(a, column) for a in actions]
            values = [k for k, _ in counts]
            colour = greys[j % 3] if column in fixed else colours[(j - len(fixed)) % 4]
            bars = ax.bar(
                x + (j - (len(columns) - 1) / 2) * width, values, width, label=column, color=colour
            )
            ax.bar_label(bars, fontsize=6, padding=1)
        ax.set_xticks(x, [ACTION_TITLES[a] for a in actions], fontsize=8)
        total = max((result.counts(a, columns[0])[1] for a in actions), default=0)
        ax.set_ylabel(f"trials of {total}" if total else "trials")
        ax.set_title(what, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(title or f"Adaptive against fixed detectors (task {result.task})", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
