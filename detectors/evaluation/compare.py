"""The paper's question, answered per row: does the adaptive selection beat every fixed detector?

For each non-slip action (Table 1) the best fixed detector the task admits is the one with the
fewest false positives; for each slip direction (Table 2) the one with the most true
positives. Each adaptive column is set against that best, row by row, with the difference, and
checked against issue 12's targets:

* **false positives**: no more than the best admissible fixed detector's, within
  :data:`FP_SLACK` trials (2 of 60);
* **true positives**: at least :data:`TP_SHARE` (90 %) of the best admissible fixed detector's;
* **motion context**: at least :data:`ACCURACY` (90 %) of the joint samples of each true
  context right (the monitor alone, and the fused context).

These are an evaluation's figures, not a test's: ``slipkb evaluate`` prints them and writes
them to ``evaluation.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

from slipkb.detectors.evaluation.evaluate import (
    ACTION_TITLES,
    FIXED_COLUMNS,
    HEADERS,
    TABLE1_ACTIONS,
    TABLE2_ACTIONS,
    Evaluation,
)

FP_SLACK = 2
TP_SHARE = 0.9
ACCURACY = 0.9


@dataclass(frozen=True)
class Row:
    """One action, one adaptive column, against the best admissible fixed detector."""

    action: str
    kind: str  # "false positives" or "true positives"
    column: str
    count: int
    trials: int
    best_column: str
    best: int
    met: bool

    @property
    def difference(self) -> int:
        return self.count - self.best

    def to_json(self) -> dict[str, object]:
        return {
            "action": self.action,
            "kind": self.kind,
            "column": self.column,
            "count": self.count,
            "trials": self.trials,
            "best_fixed": self.best_column,
            "best_fixed_count": self.best,
            "difference": self.difference,
            "target_met": self.met,
        }


def best_fixed(result: Evaluation, action: str) -> tuple[str, int]:
    """The best admissible fixed column on ``action`` and its count."""
    admissible = [c for c in FIXED_COLUMNS if c in result.admissible] or list(FIXED_COLUMNS)
    counts = {c: result.counts(action, c)[0] for c in admissible}
    if action in TABLE2_ACTIONS:
        column = max(admissible, key=lambda c: (counts[c], -admissible.index(c)))
    else:
        column = min(admissible, key=lambda c: (counts[c], admissible.index(c)))
    return column, counts[column]


def compare(result: Evaluation) -> list[Row]:
    """Every adaptive column against the best admissible fixed detector, row by row."""
    rows: list[Row] = []
    adaptive = [c for c in result.columns if c not in FIXED_COLUMNS]
    for action in (*TABLE1_ACTIONS, *TABLE2_ACTIONS):
        best_column, best = best_fixed(result, action)
        slip = action in TABLE2_ACTIONS
        for column in adaptive:
            count, trials = result.counts(action, column)
            if trials == 0:
                continue
            met = count >= TP_SHARE * best if slip else count <= best + FP_SLACK
            rows.append(
                Row(
                    action,
                    "true positives" if slip else "false positives",
                    column,
                    count,
                    trials,
                    best_column,
                    best,
                    met,
                )
            )
    return rows


def accuracy_met(result: Evaluation, fused: bool) -> dict[str, bool]:
    """Per true context: whether :data:`ACCURACY` of its samples were right."""
    return {c: share >= ACCURACY for c, share in result.accuracy(fused).items()}


def format_comparison(result: Evaluation) -> str:
    """The comparison as text: per row the best fixed detector and each adaptive column."""
    rows = compare(result)
    adaptive = [c for c in result.columns if c not in FIXED_COLUMNS]
    width = max(len(t) for t in ACTION_TITLES.values()) + 2
    admissible = ", ".join(result.admissible) or "none"
    lines = [
        f"Adaptive against the best fixed detector the task {result.task} admits "
        f"({admissible}), per row; (+d) is the difference; * misses the target "
        f"(FP at most best + {FP_SLACK}; TP at least {TP_SHARE:.0%} of best).",
        " " * width + f"{'best fixed':>16}" + "".join(f"{HEADERS.get(c, c):>14}" for c in adaptive),
    ]
    by_key = {(r.action, r.column): r for r in rows}
    for action in (*TABLE1_ACTIONS, *TABLE2_ACTIONS):
        column, best = best_fixed(result, action)
        cells = []
        for c in adaptive:
            r = by_key.get((action, c))
            if r is None:
                cells.append(f"{'-':>14}")
                continue
            text = f"{r.count} ({r.difference:+d}){'' if r.met else '*'}"
            cells.append(f"{text:>14}")
        lines.append(
            ACTION_TITLES.get(action, action).ljust(width)
            + f"{column + ' ' + str(best):>16}"
            + "".join(cells)
        )
    for fused in (False, True):
        shares = result.accuracy(fused)
        if not shares:
            continue
        what = "fused context (commands + monitor)" if fused else "motion monitor alone"
        lines.append(
            f"{what}: "
            + ", ".join(
                f"{c} {100 * v:.1f} %{'' if v >= ACCURACY else '*'}" for c, v in shares.items()
            )
            + f" (target {ACCURACY:.0%} each)"
        )
    if adaptive:
        mine = [r for r in rows if r.column == adaptive[0]]
        met = sum(r.met for r in mine)
        lines.append(f"{adaptive[0]}: {met} of {len(mine)} rows meet the target.")
    return "\n".join(lines)
