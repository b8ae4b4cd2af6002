"""The trade-off of a labelled calibration as a PNG (matplotlib, Agg backend: files only)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before pyplot: files only, never a window

import matplotlib.pyplot as plt
from slipkb.detectors.calibration.sweep import LabelledCalibration


def plot_tradeoff(result: LabelledCalibration, path: Path) -> Path:
    """ROC-style curve: false alarms (the target's unit) against the fraction of slips caught,
    one point per threshold of the sweep; the recommendation, the shipped threshold and the
    target marked."""
    slips = max(result.slips, 1)
    per_minute = result.target.unit == "per_minute"
    # In order of rising false alarms (falling threshold), as a ROC curve is drawn.
    curve = sorted((result.rate(p), p.slips_caught / slips) for p in result.points)
    xs = [x for x, _ in curve]
    ys = [y for _, y in curve]
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    ax.step(xs, ys, where="post", color="tab:blue", label="sweep (one point per threshold)")
    ax.plot(xs, ys, ".", color="tab:blue", markersize=3)
    ax.axvline(result.target.rate, color="grey", linestyle="--",
               label=f"target {result.target.rate:g}{'/min' if per_minute else ''}")
    chosen = result.chosen
    ax.plot([result.rate(chosen)], [chosen.slips_caught / slips], "o", color="tab:red",
            label=f"recommended {result.parameter} {result.recommended:g}")
    if result.at_shipped is not None:
        ax.plot([result.rate(result.at_shipped)], [result.at_shipped.slips_caught / slips], "x",
                color="black", label=f"shipped {result.shipped:g}")
    ax.set_xlabel("false alarms per minute of no-slip data" if per_minute
                  else "fraction of no-slip segments alarmed")
    ax.set_ylabel(f"fraction of slips caught ({result.slips} slip segments)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{result.detector}: {result.no_slips} no-slip, {result.slips} slip segments")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
