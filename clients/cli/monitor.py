"""``slipkb monitor``: the motion monitor over a labelled recording, scored against its labels.

The monitor is the one a worker runs (:class:`~slipkb.detectors.algorithms.motion.MotionMonitor`
with the worker's dwell, :data:`~slipkb.detectors.runtime.worker.MIN_DWELL`) over the
conceptual space of the knowledge base (``--kb``), or of a Turtle file such as ``slipkb
prototypes learn`` writes (``--space``, which replaces the knowledge base's space). Labels
become true contexts through ``--map LABEL=CONTEXT``; the scoring rules are those of
:mod:`slipkb.detectors.evaluation.monitor_score`. The recording and window options are
``slipkb detect``'s.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.detect import _read, _recording_options, _window_json, _windowed, load_kb
from slipkb.clients.cli.render import format_rows
from slipkb.detectors.algorithms.motion import MotionMonitor
from slipkb.detectors.algorithms.params import motion_space
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.evaluation.monitor_score import MonitorScore, figure_timeline, score
from slipkb.detectors.runtime.worker import MIN_DWELL
from slipkb.ontology.errors import ParameterError, RecordingError, SignalError
from slipkb.ontology.model import KnowledgeBase

#: The packaged knowledge base keeps its conceptual space in this file; ``--space`` replaces it.
SPACE_FILE = "motion_space.ttl"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``monitor`` to the ``slipkb`` parser."""
    mon = add_command(
        sub,
        "monitor",
        description="Run the motion monitor (the worker's: same space, dwell and confidence) "
        "over a labelled recording; print accuracy, per-context recall and precision, the "
        "confusion matrix and the majority-class baseline. Labels not in any --map are not "
        "scored (counted and said).",
    )
    _recording_options(mon)
    mon.add_argument(
        "--map",
        action="append",
        required=True,
        metavar="LABEL=CONTEXT",
        help="score samples labelled LABEL as motion context CONTEXT (repeatable; several "
        "labels may map to one context)",
    )
    mon.add_argument(
        "--space",
        type=Path,
        metavar="FILE.ttl",
        help="a conceptual space in Turtle (e.g. from `slipkb prototypes learn`) in place of "
        "the knowledge base's",
    )
    mon.add_argument(
        "--png", type=Path, metavar="OUT", help="write a timeline PNG (truth against the monitor)"
    )
    mon.add_argument("--json", action="store_true", help="print one JSON object")
    mon.set_defaults(func=_monitor)


def _monitor(args: argparse.Namespace) -> int:
    kb = _knowledge_base(args.kb, args.space)
    space = kb.conceptual_space
    if space is None:
        raise ParameterError(
            f"{'the space file ' + str(args.space) if args.space else 'the knowledge base'} has "
            "no slip:ConceptualSpace: nothing for the motion monitor to classify with"
        )
    monitor = MotionMonitor(motion_space(space), MIN_DWELL)
    # Every stream read, as `prototypes learn` reads them: t = 0 is the earliest stamp of the
    # streams read, so --start and --end mean the same times in both commands.
    recording = _read(args, ("joints", "labels"))
    recording, start, end = _windowed(args, recording)
    assert recording.joints is not None and recording.labels is not None  # required above
    mapping = _mapping(args.map, recording, kb, monitor.concepts)
    try:
        trace = monitor.classify(recording.joints)
    except SignalError as exc:
        raise RecordingError(
            f"{exc}; the space {space.name} ({args.space or 'the knowledge base'}) needs "
            "every one of its dimensions (extra joints are ignored)",
            file=recording.source,
            topic=recording.meta.get("joints_topic"),
        ) from None
    if len(trace.t) == 0:
        raise RecordingError(
            f"no joint-state samples in the window {start:g}-{end:g} s",
            file=recording.source,
            topic=recording.meta.get("joints_topic"),
        )
    result = score(trace, recording.labels, mapping)
    if result.scored == 0:
        raise RecordingError(
            f"no joint-state sample falls under a mapped label ({', '.join(sorted(mapping))}); "
            f"not scored: {_unscored_text(result)}",
            file=recording.source,
            topic=recording.meta.get("labels_topic"),
        )
    if args.png is not None:
        args.png.parent.mkdir(parents=True, exist_ok=True)
        figure_timeline(
            args.png,
            trace,
            result,
            title=f"Motion monitor on {Path(recording.source).name} (space {space.name}, "
            f"dwell {MIN_DWELL:g} s)",
        )
    if args.json:
        out = {
            "bag": str(args.bag),
            "space": {
                "name": space.name,
                "file": str(args.space) if args.space else None,
                "dimensions": list(space.dimensions),
                "prototypes": {p.name: p.concept for p in space.prototypes},
            },
            "min_dwell": MIN_DWELL,
            "window": _window_json(start, end),
            "map": mapping,
            **result.to_json(),
            "png": str(args.png) if args.png else None,
        }
        print(json.dumps(out, indent=2))
        return 0
    for line in _report(args, recording, space.name, len(space.dimensions), result):
        print(line)
    if args.png is not None:
        print(f"wrote {args.png}")
    return 0


# --- inputs -------------------------------------------------------------------------------------


def _knowledge_base(kb_dir: Path | None, space_file: Path | None) -> KnowledgeBase:
    """The knowledge base, its conceptual space replaced by ``space_file`` when given.

    The space's prototypes name motion contexts of the knowledge base, so the file is read
    together with the rest of its ontology (a copy whose ``motion_space.ttl`` is the file):
    errors come out located in the file as for any knowledge-base file.
    """
    if space_file is None:
        return load_kb(kb_dir)
    if not space_file.is_file():
        raise ParameterError(f"--space {space_file}: no such file")
    if space_file.suffix.lower() != ".ttl":
        raise ParameterError(f"--space {space_file}: expected a Turtle (.ttl) file")
    from slipkb.service.kb.extract import extract
    from slipkb.service.kb.loader import load_graph
    from slipkb.service.kb.paths import kb_paths

    ontology = kb_paths(kb_dir).ontology_dir
    with tempfile.TemporaryDirectory(prefix="slipkb-space-") as temp:
        copy = Path(temp) / "ontology"
        shutil.copytree(ontology, copy)
        shutil.copyfile(space_file, copy / SPACE_FILE)
        return extract(load_graph(copy))


def _mapping(
    items: list[str], recording: Recording, kb: KnowledgeBase, concepts: tuple[str, ...]
) -> dict[str, str]:
    """``--map`` values as label -> context, checked against the recording and the KB."""
    assert recording.labels is not None
    present = list(dict.fromkeys(recording.labels.names))
    contexts = sorted({m.name for m in kb.motion_contexts} | set(concepts))
    mapping: dict[str, str] = {}
    for item in items:
        label, sep, context = (part.strip() for part in item.partition("="))
        if not sep or not label or not context:
            raise ParameterError(
                f"--map {item!r}: expected LABEL=CONTEXT, e.g. "
                f"{present[0] if present else 'idle'}=hold"
            )
        if label in mapping and mapping[label] != context:
            raise ParameterError(
                f"--map {item!r}: label {label!r} is already mapped to {mapping[label]!r}"
            )
        if context not in contexts:
            raise ParameterError(
                f"--map {item!r}: {context!r} is no motion context; valid: {', '.join(contexts)}"
            )
        if label not in present:
            raise RecordingError(
                f"--map {item!r}: the recording has no label {label!r}; its labels: "
                f"{', '.join(present) or '(none)'}",
                file=recording.source,
                topic=recording.meta.get("labels_topic"),
            )
        mapping[label] = context
    return mapping


# --- output -------------------------------------------------------------------------------------


def _fraction(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _unscored_text(result: MonitorScore) -> str:
    return ", ".join(f"{label} {n}" for label, n in result.unscored.items()) or "none"


def _report(
    args: argparse.Namespace, recording: Recording, space: str, dims: int, result: MonitorScore
) -> list[str]:
    assert recording.joints is not None
    joints = recording.joints
    span = f"{joints.t[0]:.2f}-{joints.t[-1]:.2f} s" if len(joints) else "empty"
    lines = [
        f"motion monitor on {args.bag}: {result.samples} joint samples ({span}), space "
        f"{space} ({dims} dimensions), dwell {MIN_DWELL:g} s (the worker's)",
        f"scored {result.scored} samples; not scored (label in no --map): "
        f"{_unscored_text(result)}",
    ]
    majority = result.majority()
    assert result.accuracy is not None and majority is not None  # scored > 0, checked above
    lines.append(
        f"accuracy {result.accuracy:.3f} ({result.correct} of {result.scored}); majority "
        f"baseline (always {majority[0]}) {majority[1]:.3f}"
    )
    rows = [["context", "true", "reported", "correct", "recall", "precision"]]
    for s in result.per_context():
        rows.append([s.context, str(s.true), str(s.reported), str(s.correct),
                     _fraction(s.recall), _fraction(s.precision)])
    lines += ["", *format_rows(rows), ""]
    used = [i for i, s in enumerate(result.contexts)
            if result.confusion[i].sum() or result.confusion[:, i].sum()]
    names = [result.contexts[i] for i in used]
    matrix = [["true \\ reported", *names]]
    for i in used:
        if result.confusion[i].sum():
            matrix.append([result.contexts[i], *(str(result.confusion[i, j]) for j in used)])
    lines += ["confusion (joint samples; rows true, columns reported):", *format_rows(matrix)]
    absent = [c for c in dict.fromkeys(_true_contexts(result)) if c not in result.concepts]
    if absent:
        lines.append(f"note: the space has no prototype of {', '.join(absent)}: never reported")
    if result.accuracy <= majority[1]:
        lines.append("note: no better than always answering the most frequent context")
    return lines


def _true_contexts(result: MonitorScore) -> list[str]:
    """The true contexts that occur (rows with samples)."""
    return [s.context for s in result.per_context() if s.true]
