"""The motion monitor's figures on labelled trials, for a space learned on other trials.

* :func:`check_specs_apart` refuses a training and a test set of simulated trials that share a
  seed or a trial (the test figures would then say nothing about unseen data).
* :func:`score_trials` runs the monitor (the space, a dwell) over every trial from its start
  and scores it against the labels by the rules of :mod:`.monitor_score`, summed over trials.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace

import numpy as np
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.evaluation.evaluate import TrialInfo, check_apart
from slipkb.detectors.evaluation.monitor_score import MonitorScore, score
from slipkb.detectors.sim.simulator import TrialSpec
from slipkb.ontology.errors import RecordingError, SignalError
from slipkb.ontology.model import ConceptualSpace


def check_specs_apart(train: Sequence[TrialSpec], test: Sequence[TrialSpec],
                      train_seed: int, test_seed: int) -> None:
    """Refuse simulated sets drawn with the same seed, or sharing a trial or a trial seed
    (:func:`~slipkb.detectors.evaluation.evaluate.check_apart`, the evaluation's check).

    Raises:
        SignalError: naming the shared seed or trial.
    """
    if train_seed == test_seed:
        raise SignalError(
            f"the training and the test set have the same seed {train_seed}; a test set must "
            "be seeded apart from the training set"
        )
    check_apart(_infos(train), _infos(test))


def _infos(specs: Sequence[TrialSpec]) -> list[TrialInfo]:
    return [TrialInfo(s.action, s.object, s.grasp, s.trial, s.name, s.seed) for s in specs]


def score_trials(space: ConceptualSpace, trials: Iterable[Recording],
                 truth: Mapping[str, str], min_dwell: float) -> MonitorScore:
    """The monitor (``space``, ``min_dwell``) run on every trial from its start and scored
    against its labels (:func:`~slipkb.detectors.evaluation.monitor_score.score`), summed."""
    monitor = MotionMonitor(motion_space(space), min_dwell)
    total: MonitorScore | None = None
    for recording in trials:
        if recording.joints is None or recording.labels is None:
            raise RecordingError("a scored trial needs joint states and labels",
                                 file=recording.source or None)
        monitor.reset()
        part = score(monitor.classify(recording.joints), recording.labels, truth)
        if total is None:
            total = part
            continue
        if part.contexts != total.contexts:
            raise RecordingError("trials with different contexts cannot be summed",
                                 file=recording.source or None)
        unscored = dict(total.unscored)
        for k, v in part.unscored.items():
            unscored[k] = unscored.get(k, 0) + v
        total = replace(
            total, confusion=total.confusion + part.confusion,
            samples=total.samples + part.samples, unscored=unscored,
            scored_mask=np.concatenate([total.scored_mask, part.scored_mask]),
            truth=np.concatenate([total.truth, part.truth]),
            predicted=np.concatenate([total.predicted, part.predicted]),
        )
    if total is None:
        raise RecordingError("no trials to score")
    return total


def recall(result: MonitorScore, context: str) -> float | None:
    """The share of ``context``'s samples reported as it (None: it has none)."""
    for s in result.per_context():
        if s.context == context:
            return s.recall
    return None


#: A joint moves once its velocity exceeds this many standard deviations of its noise (the
#: spread of its velocity over the trial's first rest segment).
ONSET_SIGMAS = 4.0


def onset_limit(trials: Iterable[Recording], truth: Mapping[str, str], min_dwell: float,
                rest: str = "hold") -> dict[str, float]:
    """Per motion context, the highest share of its samples a monitor with ``min_dwell`` can
    report right from the joints alone, whatever its space.

    Until some joint moves (its velocity beyond :data:`ONSET_SIGMAS` times its noise in the
    trial's first ``rest`` segment) the joints of a segment that starts from rest look like
    rest, and a new context is reported only after winning for ``min_dwell``: the samples of
    each segment before ``onset + min_dwell`` are lost to every causal monitor. (The labelled
    tail where nothing moves any more is lost too unless a feature remembers the motion, so
    this is an upper bound, not a forecast.)
    """
    lost: dict[str, int] = {}
    total: dict[str, int] = {}
    for recording in trials:
        joints, labels = recording.joints, recording.labels
        if joints is None or labels is None:
            raise RecordingError("a scored trial needs joint states and labels",
                                 file=recording.source or None)
        t = np.asarray(joints.t, dtype=np.float64)
        v = np.abs(np.asarray(joints.velocity, dtype=np.float64))
        at = np.searchsorted(labels.t, t, side="right") - 1
        context = np.array([truth.get(labels.names[k], "") if k >= 0 else "" for k in at])
        quiet = context == rest
        first_rest = quiet & (np.cumsum(~quiet & (at >= 0)) == 0)
        if not first_rest.any():
            raise RecordingError(f"no {rest} segment before the first motion: the joints' "
                                 "noise cannot be measured", file=recording.source or None)
        noise = v[first_rest].std(axis=0) + 1e-12
        moving = (v > ONSET_SIGMAS * noise).any(axis=1)
        for k in np.unique(at[at >= 0]).tolist():
            c = truth.get(labels.names[k])
            if c is None or c == rest:
                continue
            rows = np.flatnonzero(at == k)
            moved = rows[moving[rows]]
            onset = t[moved[0]] if moved.size else math.inf
            total[c] = total.get(c, 0) + rows.size
            lost[c] = lost.get(c, 0) + int(np.sum(t[rows] < onset + min_dwell))
    return {c: 1.0 - lost[c] / total[c] for c in total}
