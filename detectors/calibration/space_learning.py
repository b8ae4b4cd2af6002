"""A motion-monitor space learned from labelled trials, and scored on trials of another seed.

What is learned (docs/detectors.md, "Motion monitor features"):

* **Features.** Every joint of the base space gets, beside its velocity, two window features
  (:class:`~slipkb.ontology.model.Feature`): the highest and the lowest velocity over the last
  ``window`` seconds (:data:`DEFAULT_WINDOW`). They keep a motion visible while it pauses or
  ends slowly and keep its sign; they are causal, so a worker computes them sample by sample.
* **Prototypes.** Each joint sample's concept is its label through ``truth``. Per concept the
  samples are clustered (k-means, ``per_concept`` clusters; the rest concept one) and every
  cluster mean is a prototype: one mean per concept is not enough, a motion has phases
  (accelerating, cruising, stopping, pausing). Samples of a motion concept that look like rest
  (weighted norm below twice the median norm of the rest concept's samples: the first
  samples of a segment before anything moves) are left out of its clusters: a prototype there
  would claim the rest samples and carries no evidence of the motion.
* **Hand-written prototypes stay where learned ones do not do better.** A concept without
  training samples (``move_arm`` in the simulation) keeps the base space's prototypes, put
  into the new space as steady motions (window max = window min = velocity). With
  ``validation`` trials, a concept's learned prototypes replace the hand-written ones only if
  its recall on them is at least as high.

Scoring on a test set and the check that it is seeded apart are in
:mod:`slipkb.detectors.evaluation.space_score`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
from slipkb.detectors.algorithms.motion import MotionMonitor, window_features
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.algorithms.streams import FloatArray, Recording
from slipkb.detectors.calibration.prototypes import DomainSpec, LearnedPrototype, prototypes_turtle
from slipkb.ontology.errors import ParameterError, RecordingError
from slipkb.ontology.model import (
    WINDOW_MAX,
    WINDOW_MIN,
    ConceptualSpace,
    Domain,
    Feature,
    Prototype,
)

#: Seconds the window features look back: longer than the base's 0.3 s pause between its legs
#: and the grasp's 0.15 s between touching and squeezing, short enough that a motion's end is
#: let go of soon after (chosen on a validation split of the training seed).
DEFAULT_WINDOW = 0.4
#: Clusters (prototypes) per motion concept.
DEFAULT_PER_CONCEPT = 4
_ITERATIONS = 50


@dataclass(frozen=True)
class LearnedSpace:
    """What :func:`learn_space` gives.

    Attributes:
        space: the conceptual space (load it into a monitor with ``motion_space``).
        prototypes: its prototypes with how each was obtained (for the Turtle labels).
        domains: its domains in vector order.
        source: concept -> ``"learned"`` or ``"hand-written"``.
        window: the window features' seconds.
    """

    space: ConceptualSpace
    prototypes: tuple[LearnedPrototype, ...]
    domains: tuple[DomainSpec, ...]
    source: Mapping[str, str]
    window: float

    def turtle(self, header: Sequence[str] = ()) -> str:
        """The space in the form of ``ontology/motion_space.ttl`` (with its features)."""
        return prototypes_turtle(
            self.prototypes, self.domains, space=self.space.name, header=header,
            features=self.space.features,
        )


def featured(base: ConceptualSpace, window: float = DEFAULT_WINDOW) -> ConceptualSpace:
    """``base`` with a window-max and a window-min dimension beside every velocity dimension
    (in the same domain, named ``<joint>__max`` / ``<joint>__min``); its prototypes put in as
    steady motions (both window features equal to the velocity)."""
    if not window > 0:
        raise ParameterError(f"window must be > 0 s, got {window!r}")
    domains, features = [], {}
    for domain in base.domains:
        dims = list(domain.dimensions)
        for dim in domain.dimensions:
            joint = base.feature(dim).joint
            for kind, suffix in ((WINDOW_MAX, "max"), (WINDOW_MIN, "min")):
                name = f"{dim}__{suffix}"
                dims.append(name)
                features[name] = Feature(joint, kind, window)
        domains.append(Domain(domain.name, tuple(dims), domain.weight))
    prototypes = [
        Prototype(p.name, p.concept, MappingProxyType({
            **p.values,
            **{f"{d}__{suffix}": v for d, v in p.values.items() for suffix in ("max", "min")},
        }))
        for p in base.prototypes
    ]
    return ConceptualSpace(base.name, tuple(domains), tuple(prototypes),
                           MappingProxyType({**base.features, **features}))


def sample_features(
    space: ConceptualSpace, trials: Iterable[Recording], truth: Mapping[str, str]
) -> tuple[FloatArray, list[str]]:
    """Every joint sample's features and true concept (labels through ``truth``; samples
    before the first label or under an unmapped label are left out)."""
    arrays = motion_space(space)
    rows, concepts = [], []
    for recording in trials:
        joints, labels = recording.joints, recording.labels
        if joints is None or labels is None:
            raise RecordingError("a training trial needs joint states and labels",
                                 file=recording.source or None)
        monitor = MotionMonitor(arrays)
        cols = monitor.columns(joints.names)
        x = window_features(arrays, np.asarray(joints.t, dtype=np.float64),
                            np.asarray(joints.velocity, dtype=np.float64)[:, cols])
        at = np.searchsorted(labels.t, joints.t, side="right") - 1
        for i, k in enumerate(at.tolist()):
            if k >= 0 and labels.names[k] in truth:
                rows.append(x[i])
                concepts.append(truth[labels.names[k]])
    if not rows:
        raise RecordingError("no joint sample of the training trials is under a mapped label")
    return np.array(rows), concepts


def learn_space(
    trials: Iterable[Recording],
    truth: Mapping[str, str],
    base: ConceptualSpace,
    *,
    window: float = DEFAULT_WINDOW,
    per_concept: int = DEFAULT_PER_CONCEPT,
    rest: str = "hold",
    validation: Sequence[Recording] = (),
    min_dwell: float = 0.2,
) -> LearnedSpace:
    """Learn prototypes over :func:`featured` ``base`` from labelled ``trials`` (module
    docstring).

    Args:
        trials: labelled recordings with joint states.
        truth: label -> motion context (labels not in it are not used).
        base: the space whose domains, weights and hand-written prototypes are the start.
        window: seconds of the window features.
        per_concept: clusters per motion concept (the rest concept gets one).
        rest: the concept of no motion.
        validation: labelled recordings (not in ``trials``) on which learned prototypes must
            do at least as well as hand-written ones to replace them.
        min_dwell: the monitor's dwell when scoring on ``validation``.
    """
    if per_concept < 1:
        raise ParameterError(f"per_concept must be >= 1, got {per_concept!r}")
    space = featured(base, window)
    arrays = motion_space(space)
    x, concepts = sample_features(space, trials, truth)
    scale = np.sqrt(arrays.weights)
    norm = np.sqrt(((x * scale) ** 2).sum(axis=1))
    labels = np.array(concepts)
    quiet = 2.0 * float(np.median(norm[labels == rest])) if np.any(labels == rest) else 0.0
    learned: dict[str, list[LearnedPrototype]] = {}
    for concept in dict.fromkeys(concepts):
        mask = labels == concept
        if concept != rest:
            mask &= norm > quiet
        if not mask.any():
            continue
        k = 1 if concept == rest else per_concept
        centres, members = _kmeans(x[mask] * scale, k)
        for c, (centre, size) in enumerate(zip(centres / scale, members, strict=True)):
            name = concept if k == 1 else f"{concept}_{c + 1}"
            learned.setdefault(concept, []).append(LearnedPrototype(
                name=name, concept=concept,
                values=dict(zip(arrays.dimensions, (float(v) for v in centre), strict=True)),
                spread={}, samples=int(size), segments=0,
                label=f"learned: mean of {size} training samples of {concept} (cluster {c + 1} "
                f"of {k})",
            ))
    hand = {p.concept: [_written(p, arrays.dimensions)] for p in space.prototypes}
    for p in space.prototypes:
        if hand[p.concept][0].name != p.name:
            hand[p.concept].append(_written(p, arrays.dimensions))
    source = {c: "learned" for c in learned}
    source.update({c: "hand-written" for c in hand if c not in learned})

    def build(chosen: Mapping[str, str]) -> LearnedSpace:
        protos = [p for c, how in chosen.items()
                  for p in (learned[c] if how == "learned" else hand[c])]
        return _space(space, protos, dict(chosen), window)

    if validation:
        for concept in [c for c in learned if c in hand]:
            tried = {**source, concept: "hand-written"}
            ours = _recall(build(source).space, validation, truth, concept, min_dwell)
            theirs = _recall(build(tried).space, validation, truth, concept, min_dwell)
            if theirs > ours:
                source = tried
    return build(source)


def _written(p: Prototype, dims: Sequence[str]) -> LearnedPrototype:
    return LearnedPrototype(
        name=p.name, concept=p.concept,
        values={d: float(p.values.get(d, 0.0)) for d in dims}, spread={}, samples=0, segments=0,
        label=f"hand-written (ontology/motion_space.ttl's {p.name}, as a steady motion)",
    )


def _space(space: ConceptualSpace, protos: Sequence[LearnedPrototype],
           source: Mapping[str, str], window: float) -> LearnedSpace:
    names = {d for dom in space.domains for d in dom.dimensions}
    clash = sorted({p.name for p in protos} & names)
    if clash:
        raise ParameterError(f"prototype names {clash} collide with dimension names")
    # Values rounded as the Turtle writes them, so the space in memory is the one in the file.
    rounded = tuple(replace(p, values={d: round(v, 4) for d, v in p.values.items()})
                    for p in protos)
    concept_space = ConceptualSpace(
        space.name, space.domains,
        tuple(Prototype(p.name, p.concept, MappingProxyType(
            {d: v for d, v in p.values.items() if v != 0.0})) for p in rounded),
        space.features,
    )
    domains = tuple(DomainSpec(d.name, d.weight, d.dimensions) for d in space.domains)
    return LearnedSpace(concept_space, rounded, domains, MappingProxyType(dict(source)), window)


def _kmeans(x: FloatArray, k: int) -> tuple[FloatArray, list[int]]:
    """Lloyd's k-means, started deterministically (farthest points from the mean): centres and
    cluster sizes; empty clusters are dropped."""
    k = min(k, len(x))
    centres = [x[int(np.argmin(((x - x.mean(axis=0)) ** 2).sum(axis=1)))]]
    while len(centres) < k:
        d = np.min([((x - c) ** 2).sum(axis=1) for c in centres], axis=0)
        centres.append(x[int(np.argmax(d))])
    c = np.array(centres)
    assign = np.zeros(len(x), dtype=np.intp)
    for _ in range(_ITERATIONS):
        assign = np.argmin(((x[:, None, :] - c[None]) ** 2).sum(axis=2), axis=1)
        new = np.array([x[assign == i].mean(axis=0) if np.any(assign == i) else c[i]
                        for i in range(len(c))])
        if np.array_equal(new, c):
            break
        c = new
    keep = [i for i in range(len(c)) if np.any(assign == i)]
    return c[keep], [int(np.sum(assign == i)) for i in keep]


def _recall(space: ConceptualSpace, trials: Iterable[Recording], truth: Mapping[str, str],
            concept: str, min_dwell: float) -> float:
    """The share of ``concept``'s samples the monitor reports as it (0 when it has none)."""
    monitor = MotionMonitor(motion_space(space), min_dwell)
    hit = total = 0
    for recording in trials:
        assert recording.joints is not None and recording.labels is not None
        monitor.reset()
        trace = monitor.classify(recording.joints)
        at = np.searchsorted(recording.labels.t, trace.t, side="right") - 1
        names = trace.names()
        for k, reported in zip(at.tolist(), names, strict=True):
            if k >= 0 and truth.get(recording.labels.names[k]) == concept:
                total += 1
                hit += reported == concept
    return hit / total if total else 0.0
