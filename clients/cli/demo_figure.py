"""The demo's timeline figure: contexts and the active detector over time, above the signals.

Three panels over the simulated time: (1) bands of the task context, the motion context, the
active detector and the active controller; (2) the active detector's slip signal divided by
its threshold (so 1 is the threshold for every detector), with the slip events and the
world's true slips shaded; (3) the grip
command and the object's slip in the simulated world (its ground truth).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

COLORS = {
    "force_slip_detector": "#d62728",
    "tactile_slip_detector": "#1f77b4",
    "combined_slip_detector": "#9467bd",
    "tighten_on_slip_controller": "#2ca02c",
    "hand_over_controller": "#ff7f0e",
    "place_controller": "#8c564b",
    "force_minimising_controller": "#17becf",
    "hold": "#c7c7c7",
    "grasp": "#98df8a",
    "release": "#ffbb78",
    "move_base": "#aec7e8",
    "move_arm": "#c5b0d5",
    "pick": "#dbdb8d",
    "carry": "#9edae5",
    "hand_over": "#f7b6d2",
    "place": "#c49c94",
}


def _segments(
    changes: list[tuple[float, str | None]], end: float
) -> list[tuple[float, float, str]]:
    out = []
    for i, (t, value) in enumerate(changes):
        t1 = changes[i + 1][0] if i + 1 < len(changes) else end
        if value is not None and t1 > t:
            out.append((t, t1 - t, value))
    return out


def _short(name: str) -> str:
    return name.replace("_slip_detector", "").replace("_controller", "")


def write_timeline(path: Path, worker: Any, world: Any) -> Path:
    """Draw the figure of one demo run to ``path`` (PNG; folders are created)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = max(worker.t, 0.1)
    rows: dict[str, list[tuple[float, str | None]]] = {
        "task": [],
        "motion": [],
        "detector": [],
        "controller": [],
    }
    for entry in worker.timeline:
        if entry.kind == "motion":
            rows["motion"].append((entry.t, entry.data.get("motion")))
        elif entry.kind == "decision":
            for key in ("task", "detector", "controller"):
                value = entry.data.get(key)
                if not rows[key] or rows[key][-1][1] != value:
                    rows[key].append((entry.t, value))

    fig, axes = plt.subplots(
        3, 1, sharex=True, figsize=(11, 7.5), gridspec_kw={"height_ratios": [1.5, 2.2, 1.4]}
    )
    ax = axes[0]
    names = list(rows)
    for y, key in enumerate(reversed(names)):
        for t0, width, value in _segments(rows[key], end):
            ax.broken_barh([(t0, width)], (y + 0.1, 0.8), color=COLORS.get(value, "#dddddd"))
            if width > 0.35:
                ax.text(
                    t0 + width / 2, y + 0.5, _short(value), ha="center", va="center", fontsize=7
                )
    ax.set_yticks([y + 0.5 for y in range(len(names))], list(reversed(names)))
    ax.set_ylim(0, len(names))
    ax.set_title(
        "slipkb demo on a SIMULATED robot: contexts and active detector (top), slip signal "
        "(middle), grip and true slip (bottom)",
        fontsize=9,
    )

    ax = axes[1]
    by_detector: dict[str, tuple[list[float], list[float]]] = {}
    for s in worker.samples:
        ts, vs = by_detector.setdefault(s.detector, ([], []))
        ts.append(s.t)
        vs.append(s.value / s.threshold if s.threshold else s.value)
    for name, (ts, vs) in by_detector.items():
        ax.plot(ts, vs, ".", ms=1.5, color=COLORS.get(name, "k"), label=_short(name))
    for level in (1.0, -1.0):
        ax.axhline(level, color="k", lw=0.6, ls="--")
    markers = {"slip_up": "^", "slip_down": "v", "slip": "o"}
    for entry in worker.timeline:
        if entry.kind == "slip":
            kind = entry.text.split()[1]
            ax.plot(entry.t, 0, markers.get(kind, "x"), color="k", ms=7)
    for k, (t0, t1, _) in enumerate(world.state.slips):
        ax.axvspan(
            t0,
            max(t1, t0 + 0.02),
            color="#ffd27f",
            alpha=0.6,
            label="true slip (sim.)" if k == 0 else None,
        )
    ax.set_ylim(-3, 6)
    ax.set_ylabel("signal / threshold")
    ax.legend(loc="upper left", fontsize=7, markerscale=6)

    ax = axes[2]
    ax.plot([s.t for s in worker.samples], [s.grip for s in worker.samples], color="#2ca02c")
    ax.set_ylabel("grip command")
    ax.set_ylim(0, 1.05)
    twin = ax.twinx()
    trace = world.state.trace
    twin.plot([r[0] for r in trace], [1000.0 * r[1] for r in trace], color="#7f7f7f", lw=1)
    twin.set_ylabel("object slip (mm, sim.)", color="#7f7f7f")
    ax.set_xlabel("simulated time (s)")
    ax.set_xlim(0, end)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
