"""``slipkb prototypes learn --simulate``: a motion space learned on simulated trials of one
seed, scored beside the knowledge base's space on trials of another.

The training set (``--seed``, ``--trials`` per action x object x grasp), the validation set
(``--validation-seed``; :func:`~slipkb.detectors.calibration.space_learning.learn_space` lets a
learned concept replace a hand-written one only where it does at least as well there) and the
test set (``--test-seed``) are checked apart by
:func:`~slipkb.detectors.evaluation.space_score.check_specs_apart` before anything is simulated. The
figures are recall per context (the share of a context's joint samples the monitor reports as
it, after its dwell) at each of :data:`DWELLS`, with the onset limit of every causal monitor
(:func:`~slipkb.detectors.evaluation.space_score.onset_limit`) beside;
``bench/bench_monitor_sim.py`` writes the same figures as JSON.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slipkb.detectors.calibration.space_learning import LearnedSpace, learn_space
from slipkb.detectors.evaluation.evaluate import TRUE_CONTEXT
from slipkb.detectors.evaluation.space_score import (
    check_specs_apart,
    onset_limit,
    recall,
    score_trials,
)
from slipkb.detectors.sim.simulator import TrialSpec, simulate_trial, trial_specs
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import ConceptualSpace

#: Dwells scored: ``slipkb evaluate``'s default, the worker's ``MIN_DWELL``, and none (the
#: monitor's raw nearest concept).
DWELLS: tuple[float, ...] = (0.2, 0.1, 0.0)


@dataclass(frozen=True)
class SimulatedSets:
    """Training, validation and test trials, seeded apart (checked when made)."""

    train: tuple[TrialSpec, ...]
    validation: tuple[TrialSpec, ...]
    test: tuple[TrialSpec, ...]
    seeds: Mapping[str, int]

    @classmethod
    def make(cls, *, seed: int, trials: int, test_seed: int, test_trials: int,
             validation_seed: int, validation_trials: int) -> SimulatedSets:
        train = trial_specs(trials, seed)
        test = trial_specs(test_trials, test_seed)
        check_specs_apart(train, test, seed, test_seed)
        validation: list[TrialSpec] = []
        if validation_trials:
            validation = trial_specs(validation_trials, validation_seed)
            check_specs_apart(train, validation, seed, validation_seed)
            check_specs_apart(validation, test, validation_seed, test_seed)
        return cls(tuple(train), tuple(validation), tuple(test),
                   {"train": seed, "validation": validation_seed, "test": test_seed})


@dataclass(frozen=True)
class Comparison:
    """The learned space and, per dwell, the recall per context of each space on the test set.

    Attributes:
        learned: what was learned.
        recall: ``(dwell, "shipped" | "learned" | "limit")`` -> context -> recall.
        samples: context -> joint samples of the test set.
        sets: the trials.
    """

    learned: LearnedSpace
    recall: Mapping[tuple[float, str], Mapping[str, float]]
    samples: Mapping[str, int]
    sets: SimulatedSets

    def contexts(self) -> list[str]:
        return list(self.samples)

    def to_json(self) -> dict[str, Any]:
        return {
            "seeds": dict(self.sets.seeds),
            "trials": {"train": len(self.sets.train), "validation": len(self.sets.validation),
                       "test": len(self.sets.test)},
            "window": self.learned.window,
            "source": dict(self.learned.source),
            "test_samples": dict(self.samples),
            "recall": [
                {"dwell": dwell, "space": space, **{c: round(v, 4) for c, v in row.items()}}
                for (dwell, space), row in self.recall.items()
            ],
        }


def compare(base: ConceptualSpace, sets: SimulatedSets, *, window: float, per_concept: int,
            dwells: Sequence[float] = DWELLS) -> Comparison:
    """Learn on ``sets.train`` (validated on ``sets.validation``), score on ``sets.test``."""
    train = [simulate_trial(s) for s in sets.train]
    validation = [simulate_trial(s) for s in sets.validation]
    test = [simulate_trial(s) for s in sets.test]
    learned = learn_space(train, TRUE_CONTEXT, base, window=window, per_concept=per_concept,
                          validation=validation)
    rows: dict[tuple[float, str], dict[str, float]] = {}
    samples: dict[str, int] = {}
    for dwell in dwells:
        for name, space in (("shipped", base), ("learned", learned.space)):
            result = score_trials(space, test, TRUE_CONTEXT, dwell)
            scores = [s for s in result.per_context() if s.true]
            samples = {s.context: s.true for s in scores}
            rows[(dwell, name)] = {
                s.context: r for s in scores if (r := recall(result, s.context)) is not None
            }
        rows[(dwell, "limit")] = onset_limit(test, TRUE_CONTEXT, dwell)
    return Comparison(learned, rows, samples, sets)


def format_comparison(result: Comparison) -> str:
    """The recall table, one row per dwell and space."""
    contexts = result.contexts()
    seeds, sets = result.sets.seeds, result.sets
    lines = [
        f"motion monitor recall per context on test seed {seeds['test']} ({len(sets.test)} "
        f"trials); learned on seed {seeds['train']} ({len(sets.train)} trials)"
        + (f", validated on seed {seeds['validation']} ({len(sets.validation)} trials)"
           if sets.validation else ""),
        f"window features {result.learned.window:g} s; prototypes: "
        + ", ".join(f"{c} {how}" for c, how in result.learned.source.items()),
        "limit: what any causal monitor can reach (lost: each segment before its first moving "
        "sample + the dwell)",
        "",
        f"{'dwell':>6}  {'space':<8}" + "".join(f"{c:>10}" for c in contexts),
    ]
    for (dwell, space), row in result.recall.items():
        cells = "".join(f"{row[c]:>10.3f}" if c in row else f"{'-':>10}" for c in contexts)
        lines.append(f"{dwell:>5g}s  {space:<8}{cells}")
    lines.append(f"{'':>6}  {'samples':<8}" + "".join(f"{result.samples[c]:>10}"
                                                      for c in contexts))
    return "\n".join(lines) + "\n"


def add_options(parser: argparse.ArgumentParser) -> None:
    """The ``--simulate`` options of ``prototypes learn``."""
    group = parser.add_argument_group("--simulate: learn on one seed, score on another")
    group.add_argument("--seed", type=int, default=1, help="training seed (default 1)")
    group.add_argument("--trials", type=int, default=6,
                       help="training trials per action, object and grasp (default 6)")
    group.add_argument("--test-seed", type=int, default=3, help="test seed (default 3)")
    group.add_argument("--test-trials", type=int, default=4,
                       help="test trials per action, object and grasp (default 4)")
    group.add_argument("--validation-seed", type=int, default=5,
                       help="validation seed (default 5)")
    group.add_argument("--validation-trials", type=int, default=2,
                       help="validation trials per action, object and grasp (default 2; 0: "
                       "learned prototypes replace hand-written ones unchecked)")
    group.add_argument("--window", type=float, default=0.4, metavar="S",
                       help="seconds of the window features (default 0.4)")
    group.add_argument("--per-concept", type=int, default=4, metavar="K",
                       help="prototypes per motion concept (default 4)")


#: ``prototypes learn`` options that read a recording, refused with ``--simulate``.
_RECORDING_ONLY: dict[str, Any] = {
    "joints": None, "map": [], "ignore": [], "trim": 0.0, "during": None, "start": 0.0,
    "end": float("inf"),
}


def run(args: argparse.Namespace, base: ConceptualSpace | None) -> int:
    """``prototypes learn --simulate``: print the comparison; write the learned Turtle to
    ``--out`` if given."""
    given = [f"--{k}" for k, default in _RECORDING_ONLY.items() if getattr(args, k) != default]
    if given:
        raise ParameterError(f"{', '.join(given)}: options of a recording, not of --simulate")
    if base is None:
        raise ParameterError("the knowledge base has no conceptual space to start from")
    for name in ("trials", "test_trials"):
        if getattr(args, name) < 1:
            raise ParameterError(f"--{name.replace('_', '-')} must be >= 1, got "
                                 f"{getattr(args, name)}")
    if args.validation_trials < 0:
        raise ParameterError(f"--validation-trials must be >= 0, got {args.validation_trials}")
    sets = SimulatedSets.make(
        seed=args.seed, trials=args.trials, test_seed=args.test_seed,
        test_trials=args.test_trials, validation_seed=args.validation_seed,
        validation_trials=args.validation_trials,
    )
    result = compare(base, sets, window=args.window, per_concept=args.per_concept)
    sys.stdout.write(format_comparison(result))
    if args.out is not None:
        command = " ".join(["slipkb", *sys.argv[1:]]) if sys.argv else "slipkb prototypes learn"
        header = [
            "Motion-monitor space learned by `slipkb prototypes learn --simulate` (window",
            "features and k-means prototypes per concept: docs/detectors.md, \"Motion monitor",
            "features\"; form of ontology/motion_space.ttl).",
            f"command: {command}",
            *format_comparison(result).rstrip("\n").splitlines(),
        ]
        _write(args.out, result.learned.turtle(header))
        print(f"wrote {len(result.learned.prototypes)} prototypes to {args.out}",
              file=sys.stderr)
    return 0


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"--out {path}: cannot write ({exc.strerror or exc})") from exc
