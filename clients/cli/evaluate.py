"""``slipkb evaluate``: the paper's question, on simulated or recorded labelled trials.

Does choosing the detector by context cut false alarms without losing slips? The command:

1. reads or simulates a **test set** (``--recordings DIR``, ``--csv FILE...``, or ``--trials N
   --seed S`` simulated in memory);
2. measures the paper's three detectors on a **training set** apart from it (``--train-seed``,
   default the test seed + 1, or ``--train-recordings DIR``; the two never share a seed or a
   trial: :func:`~slipkb.detectors.evaluation.evaluate.check_apart`) and turns the counts into
   detector rankings (:mod:`slipkb.detectors.evaluation.rankings`), a Turtle file that replaces
   ``ontology/detector_rankings.ttl`` in a copy of the knowledge base (``--rankings-out FILE``
   keeps it; ``--rankings FILE`` uses a file measured before instead; ``--no-measure`` skips
   it);
3. runs Tables 1-2 on the test set with the fixed detectors and the adaptive columns (commands
   and monitor fused, the measured and the knowledge base's rankings, each with and without
   commands), sets each adaptive column against the best fixed detector the task admits
   (:mod:`slipkb.detectors.evaluation.compare`), and writes CSV, JSON and PNG figures to
   ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.sim import _grasp_rotation, _progress, _writable_folder
from slipkb.ontology.errors import KnowledgeBaseError, RecordingError, SignalError

DEFAULT_OUT = "slipkb-out/evaluation"
#: The largest rankings file --rankings reads (the measured file for 3 detectors is ~8 KB).
MAX_RANKINGS_BYTES = 1 << 20


def register(sub: Any) -> None:
    """Add ``evaluate`` to the ``slipkb`` sub-command parsers."""
    ev = add_command(
        sub,
        "evaluate",
        description="Run the tactile, force and combined detectors and the knowledge base's "
        "adaptive selection (commanded and monitored motion contexts; rankings measured on a "
        "training set and the knowledge base's own) on labelled trials; print Tables 1-2, "
        "each adaptive column against the best fixed detector the task admits, the rankings "
        "and the motion contexts' confusion; write CSV, JSON and PNG figures.",
    )
    given = ev.add_mutually_exclusive_group()
    given.add_argument(
        "--recordings",
        type=Path,
        default=None,
        help="test set: a folder of labelled bags or one-window CSV files (e.g. from `slipkb "
        "simulate`); default: simulate a fresh set in memory",
    )
    given.add_argument(
        "--csv",
        type=Path,
        nargs="+",
        action="extend",
        metavar="CSV",
        help="test set: CSV recordings (docs/recordings.md) whose windows are labelled trials",
    )
    ev.add_argument(
        "--out",
        type=Path,
        default=Path(DEFAULT_OUT),
        help=f"folder for tables and figures (default {DEFAULT_OUT})",
    )
    ev.add_argument(
        "--trials",
        type=int,
        default=10,
        help="simulated trials per action, object and grasp (default 10: the paper's 60 per "
        "action), for the simulated test and training sets",
    )
    ev.add_argument("--seed", type=int, default=0, help="test set's random seed (default 0)")
    ev.add_argument(
        "--kb", type=Path, default=None, help="knowledge-base folder (default: the packaged one)"
    )
    train = ev.add_mutually_exclusive_group()
    train.add_argument(
        "--train-seed",
        type=int,
        default=None,
        help="training set: simulated with this seed (default: --seed + 1)",
    )
    train.add_argument(
        "--train-recordings",
        type=Path,
        default=None,
        help="training set: a folder of labelled bags (as --recordings)",
    )
    measured = ev.add_mutually_exclusive_group()
    measured.add_argument(
        "--rankings",
        type=Path,
        default=None,
        help="detector rankings measured before (a --rankings-out file) instead of a "
        "training set",
    )
    measured.add_argument(
        "--no-measure",
        action="store_true",
        help="no training set: only the knowledge base's own rankings",
    )
    ev.add_argument(
        "--rankings-out",
        type=Path,
        default=None,
        help="write the measured detector rankings here (Turtle; replaces "
        "ontology/detector_rankings.ttl in a knowledge-base folder)",
    )
    ev.add_argument(
        "--learn-space",
        action="store_true",
        help="run the motion monitor with a conceptual space learned from the training set "
        "(window features, prototypes per phase: docs/detectors.md) instead of the knowledge "
        "base's",
    )
    ev.add_argument("--strategy", default=None, help="selection strategy (default: the KB's)")
    ev.add_argument(
        "--task", default=None, help="task context of the adaptive columns (default carry)"
    )
    ev.add_argument(
        "--min-dwell",
        type=float,
        default=0.2,
        help="motion monitor minimum dwell in s (default 0.2)",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=run_evaluate)


@dataclass
class TrialSet:
    """Labelled trials from one place, each read or simulated when it is needed.

    Attributes:
        what: ``test`` or ``training`` (for messages).
        items: yields ``(TrialInfo, Recording)`` once per call.
        total: how many trials.
        infos: the trials (for the apart check), before any is read.
        fetch: one trial's recording again (the figures).
        provenance: where the trials came from (``evaluation.json``).
    """

    what: str
    items: Callable[[], Iterator[tuple[Any, Any]]]
    total: int
    infos: list[Any]
    fetch: Callable[[Any], Any]
    provenance: dict[str, Any]

    @property
    def about(self) -> str:
        p = self.provenance
        if p.get("simulated") and p.get("recordings") is None:
            return (
                f"{self.total} simulated trials (slipkb simulator, seed {p['seed']}, "
                f"{p['trials_per_cell']} per action, object and grasp)"
            )
        kind = "simulated" if p.get("simulated") else "recorded"
        return f"{self.total} {kind} trials from {p.get('recordings')}"


def _simulated(what: str, trials: int, seed: int, snapshot: Any) -> TrialSet:
    from slipkb.detectors.evaluation.evaluate import TrialInfo
    from slipkb.detectors.sim.simulator import SimulationConfig, simulate_trial, trial_specs

    specs = trial_specs(trials, seed)
    config = SimulationConfig(grasp_rotation=_grasp_rotation(snapshot))
    infos = [
        TrialInfo(s.action, s.object, s.grasp, s.trial, f"simulated:{s.name}", s.seed)
        for s in specs
    ]
    by_source = dict(zip((i.source for i in infos), specs, strict=True))

    def items() -> Iterator[tuple[Any, Any]]:
        for info, spec in zip(infos, specs, strict=True):
            yield info, simulate_trial(spec, config)

    return TrialSet(
        what,
        items,
        len(specs),
        infos,
        lambda info: simulate_trial(by_source[info.source], config),
        {
            "simulated": True,
            "generator": "slipkb.detectors.sim.simulator",
            "seed": seed,
            "trials_per_cell": trials,
            "recordings": None,
        },
    )


def _recorded(what: str, folder: Path) -> TrialSet:
    from slipkb.detectors.io.recordings import read_recording

    entries, manifest = _recorded_trials(folder)
    return TrialSet(
        what,
        lambda: _read_trials(entries),
        len(entries),
        [info for info, _ in entries],
        lambda info: read_recording(info.source),
        {
            "recordings": str(folder),
            "simulated": bool(manifest.get("simulated", False)),
            "seed": manifest.get("seed"),
            "trials_per_cell": manifest.get("trials"),
        },
    )


def _from_csv(what: str, paths: list[Path]) -> TrialSet:
    from slipkb.detectors.evaluation.evaluate import TrialInfo

    windows = _csv_trials(paths)
    infos = [TrialInfo("", source=src) for src in windows]
    return TrialSet(
        what,
        lambda: (_trial(info, windows[info.source], info.source, None) for info in infos),
        len(windows),
        infos,
        lambda info: windows[info.source],
        {
            "recordings": ", ".join(str(p) for p in paths),
            "simulated": False,
            "seed": None,
            "trials_per_cell": None,
        },
    )


def _test_set(args: argparse.Namespace, snapshot: Any) -> TrialSet:
    if args.recordings is not None:
        return _recorded("test", args.recordings)
    if args.csv:
        return _from_csv("test", args.csv)
    return _simulated("test", args.trials, args.seed, snapshot)


def _training_set(args: argparse.Namespace, snapshot: Any) -> TrialSet:
    if args.train_recordings is not None:
        return _recorded("training", args.train_recordings)
    seed = args.seed + 1 if args.train_seed is None else args.train_seed
    return _simulated("training", args.trials, seed, snapshot)


def _read_rankings(path: Path) -> bytes:
    """A --rankings file, bounded and decoded as UTF-8 Turtle text (the loader checks it)."""
    try:
        with path.open("rb") as fh:
            data = fh.read(MAX_RANKINGS_BYTES + 1)
    except OSError as exc:
        raise RecordingError(
            f"cannot read the rankings file ({exc.strerror})", file=str(path)
        ) from exc
    if len(data) > MAX_RANKINGS_BYTES:
        raise RecordingError(
            f"the rankings file is over {MAX_RANKINGS_BYTES} bytes; a measured rankings file "
            "of a few detectors is a few KB",
            file=str(path),
        )
    return data


def _namespace(paths: Any) -> str:
    """The namespace of the knowledge base's individuals (where its detectors' IRIs are)."""
    from rdflib.namespace import RDF
    from slipkb.service.kb.loader import load_graph
    from slipkb.service.kb.vocab import SLIP

    graph = load_graph(paths.ontology_dir).graph
    for subject in graph.subjects(RDF.type, SLIP.ContextRanking):
        iri = str(subject)
        cut = max(iri.rfind("#"), iri.rfind("/"))
        return iri[: cut + 1]
    return "https://slipkb.org/cob3#"


def run_evaluate(args: argparse.Namespace) -> int:
    from slipkb.detectors.evaluation import compare
    from slipkb.detectors.evaluation import evaluate as ev
    from slipkb.detectors.evaluation import rankings as rk
    from slipkb.service.engine.snapshot import load_snapshot
    from slipkb.service.kb.paths import DETECTOR_RANKINGS, copy_with, kb_paths

    started = time.perf_counter()
    _writable_folder(args.out)
    snapshot = load_snapshot(args.kb)
    task = args.task or ev.DEFAULT_TASK
    test = _test_set(args, snapshot)
    measured = None
    learned = None
    measurement: dict[str, Any] = {"rankings": "knowledge base only (--no-measure)"}
    if args.learn_space and (args.rankings is not None or args.no_measure):
        raise SignalError("--learn-space learns from the training set: it cannot go with "
                          "--rankings or --no-measure")
    text: bytes | None = None
    with tempfile.TemporaryDirectory(prefix="slipkb-measured-") as scratch:
        if args.rankings is not None:
            text = _read_rankings(args.rankings)
            measurement = {"rankings": str(args.rankings)}
        elif not args.no_measure:
            training = _training_set(args, snapshot)
            ev.check_apart(training.infos, test.infos)
            trainer = ev.Harness(
                snapshot, task=task, strategy=args.strategy, min_dwell=args.min_dwell,
                adaptive=False,
            )
            kept: list[tuple[Any, Any]] = []
            trained = trainer.evaluate(
                _progress(_keep_joints(training.items(), kept, args.learn_space), "measure",
                          disable=args.no_progress, total=training.total)
            )
            if args.learn_space:
                learned = _learn_space(kept, snapshot.kb, args.min_dwell)
                measurement["space"] = "learned from the training set"
            counts = rk.measure(trained)
            today = dt.date.today()
            source = f"slipkb evaluate on {training.about}, {today.isoformat()}"
            ranked = rk.measured_rankings(snapshot.kb, counts, source)
            text = rk.rankings_turtle(
                ranked,
                measured=counts,
                namespace=_namespace(kb_paths(args.kb)),
                about=training.about,
                created=today,
            ).encode()
            measurement = {
                "rankings": "measured",
                "training": training.provenance,
                "rule": rk.RULE,
                "counts": {
                    c: {d: vars(v) for d, v in by.items()} for c, by in counts.items()
                },
            }
        if text is not None:
            folder = copy_with(kb_paths(args.kb), Path(scratch), {DETECTOR_RANKINGS: text})
            try:
                measured = load_snapshot(folder.ontology_dir.parent)
            except KnowledgeBaseError as exc:
                origin = str(args.rankings) if args.rankings else "the measured rankings"
                raise _located(exc, Path(scratch), origin, kb_paths(args.kb)) from exc
            measurement["kb_hash"] = measured.kb_hash
    if args.rankings_out is not None and text is not None:
        _write(args.rankings_out, text)
    harness = ev.Harness(
        snapshot, task=task, strategy=args.strategy, min_dwell=args.min_dwell, measured=measured,
        space=learned,
    )
    progress = _progress(test.items(), "evaluate", disable=args.no_progress, total=test.total)
    result = harness.evaluate(progress)
    if not result.trials:
        raise SignalError("no trials to evaluate")
    seconds = time.perf_counter() - started
    paths = write_outputs(
        args.out, result, harness, test.provenance, seconds, test.fetch, measurement,
        snapshot, measured,
    )
    source = "SIMULATED trials" if test.provenance["simulated"] else "recorded trials"
    print(
        f"slipkb evaluate: {len(result.trials)} {source}, task {result.task}, strategy "
        f"{result.strategy}, knowledge base {snapshot.kb_hash[:12]}"
        + (f" (measured rankings: {measured.kb_hash[:12]})" if measured is not None else "")
    )
    print(ev.format_tables(result))
    print(compare.format_comparison(result))
    if measured is not None:
        print()
        print(rk.format_rankings(snapshot.kb, measured.kb))
    if args.rankings_out is not None and text is not None:
        print(f"\nwrote the measured rankings to {args.rankings_out}")
    print(f"\n{seconds:.1f} s; wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def _located(exc: Any, scratch: Path, rankings: str, paths: Any) -> Any:
    """The problems of the knowledge base with measured rankings, located in the user's
    files (the rankings file, or the knowledge base it was copied from), not in the copy."""
    from dataclasses import replace

    from slipkb.ontology.errors import KnowledgeBaseError
    from slipkb.service.kb.paths import DETECTOR_RANKINGS

    def where(file: str | None) -> str | None:
        if file is None or not file.startswith(str(scratch)):
            return file
        relative = Path(file).relative_to(scratch).as_posix()
        if relative == DETECTOR_RANKINGS:
            return rankings
        root = paths.ontology_dir if relative.startswith("ontology/") else paths.rules_dir
        return str(Path(root) / relative.split("/", 1)[1])

    def text(message: str) -> str:
        return message.replace(str(scratch / DETECTOR_RANKINGS), rankings)

    return KnowledgeBaseError(
        [replace(p, file=where(p.file), message=text(p.message)) for p in exc.problems]
    )


def _keep_joints(
    items: Iterator[tuple[Any, Any]], kept: list[tuple[Any, Any]], keep: bool
) -> Iterator[tuple[Any, Any]]:
    """Pass the trials on; with ``keep``, remember each one's joints and labels (all a space
    is learned from: the tactile frames would not fit in memory for a whole set)."""
    from slipkb.detectors.algorithms.streams import Recording

    for info, recording in items:
        if keep:
            kept.append(
                (info, Recording(joints=recording.joints, labels=recording.labels,
                                 source=recording.source))
            )
        yield info, recording


#: Every this-many-th trial of a cell (trial index k % VALIDATION_EVERY == last) of the
#: training set is held out to decide where learned prototypes beat the hand-written ones.
VALIDATION_EVERY = 5


def _learn_space(kept: list[tuple[Any, Any]], kb: Any, min_dwell: float) -> Any:
    from slipkb.detectors.calibration.space_learning import learn_space
    from slipkb.detectors.evaluation.evaluate import TRUE_CONTEXT

    if kb.conceptual_space is None:
        raise SignalError("the knowledge base has no conceptual space to learn from")
    train = [r for info, r in kept if info.trial % VALIDATION_EVERY != VALIDATION_EVERY - 1]
    validation = [r for info, r in kept if info.trial % VALIDATION_EVERY == VALIDATION_EVERY - 1]
    return learn_space(
        train, TRUE_CONTEXT, kb.conceptual_space, validation=validation, min_dwell=min_dwell
    ).space


def _write(path: Path, data: bytes) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    except OSError as exc:
        raise RecordingError(f"cannot write the rankings ({exc.strerror})", file=str(path)) from exc


def _recorded_trials(folder: Path) -> tuple[list[tuple[Any, Path]], dict[str, Any]]:
    """The bags of ``folder`` with their manifest entries (or entries inferred from labels)."""
    from slipkb.detectors.evaluation.evaluate import TrialInfo

    if not folder.is_dir():
        raise RecordingError("no such folder of recordings", file=str(folder))
    manifest_path = folder / "manifest.json"
    if manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
            entries = manifest["files"]
            out = [
                (
                    TrialInfo(
                        str(e["action"]),
                        str(e["object"]),
                        str(e["grasp"]),
                        int(e["trial"]),
                        str(folder / e["file"]),
                        int(e["seed"]) if manifest.get("simulated") and "seed" in e else None,
                    ),
                    folder / str(e["file"]),
                )
                for e in entries
            ]
        except (ValueError, KeyError, TypeError) as exc:
            raise RecordingError(
                f"manifest is not a `slipkb simulate` manifest ({type(exc).__name__}: {exc}); "
                "expected {'files': [{'file', 'action', 'object', 'grasp', 'trial'}, ...]}",
                file=str(manifest_path),
            ) from exc
        return out, manifest
    bags = sorted(
        p
        for p in folder.iterdir()
        if p.suffix in (".bag", ".db3", ".mcap", ".csv") or (p / "metadata.yaml").is_file()
    )
    if not bags:
        raise RecordingError(
            "no bags (.bag files or ROS 2 bag folders), no .csv files and no manifest.json",
            file=str(folder),
        )
    # Without a manifest the action comes from the labels when the bag is read.
    return [(TrialInfo("", source=str(p)), p) for p in bags], {}


def _read_trials(entries: list[tuple[Any, Path]]) -> Iterator[tuple[Any, Any]]:
    """Read each bag; its action is the first label that is not ``hold``.

    Raises:
        RecordingError: a bag without an action label, or whose action is not the one its
            manifest entry states.
    """
    from slipkb.detectors.io.recordings import LABEL_TOPIC, read_recording
    from slipkb.detectors.sim.simulator import LABELS

    for info, path in entries:
        recording = read_recording(
            path, require=("tactile", "wrench", "joints", "labels"), known_actions=LABELS
        )
        yield _trial(info, recording, str(path), LABEL_TOPIC)


def _trial(info: Any, recording: Any, where: str, topic: str | None) -> tuple[Any, Any]:
    """The trial with its action: the first label that is not ``hold`` (checked against
    the manifest's when there is one)."""
    from dataclasses import replace

    from slipkb.detectors.sim.simulator import HOLD, LABELS

    names = recording.labels.names if recording.labels is not None else ()
    actions = [n for n in names if n != HOLD]
    if not actions:
        raise RecordingError(
            f"only {HOLD!r} labels; need one of {', '.join(LABELS[1:])}",
            file=where,
            topic=topic,
        )
    if info.action and info.action != actions[0]:
        raise RecordingError(
            f"the manifest says action {info.action!r}, the labels say {actions[0]!r}",
            file=where,
            topic=topic,
        )
    return replace(info, action=actions[0]), recording


def _csv_trials(paths: list[Path]) -> dict[str, Any]:
    """Every window of the CSV files, by its source (``FILE (window W)``)."""
    from slipkb.detectors.io.recordings import read_windows
    from slipkb.detectors.sim.simulator import LABELS

    out: dict[str, Any] = {}
    for path in paths:
        for window in read_windows(
            f"csv:{path}", require=("tactile", "wrench", "joints", "labels"),
            known_actions=LABELS,
        ):
            out[window.recording.source] = window.recording
    return out


def write_outputs(
    out: Path,
    result: Any,
    harness: Any,
    provenance: dict[str, Any],
    seconds: float,
    fetch: Callable[[Any], Any],
    measurement: dict[str, Any] | None = None,
    snapshot: Any = None,
    measured: Any = None,
) -> list[Path]:
    """Tables (CSV), everything (JSON) and the figures (PNG) into ``out``."""
    from slipkb.detectors.evaluation import compare
    from slipkb.detectors.evaluation import evaluate as ev
    from slipkb.detectors.evaluation import rankings as rk

    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for name, actions in (
        ("table1_false_positives.csv", ev.TABLE1_ACTIONS),
        ("table2_true_positives.csv", ev.TABLE2_ACTIONS),
    ):
        path = out / name
        with path.open("w", newline="") as fh:
            csv.writer(fh).writerows(ev.table_rows_csv(result, actions))
        paths.append(path)
    path = out / "motion_confusion.csv"
    matrix = result.confusion()
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["true \\ reported", *result.contexts])
        for name, row in zip(result.contexts, matrix.tolist(), strict=True):
            writer.writerow([name, *row])
    paths.append(path)
    path = out / "trials.csv"
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(
            [
                "action",
                "object",
                "grasp",
                "trial",
                "source",
                "start",
                "end",
                *result.columns,
                "adaptive_detectors",
            ]
        )
        for r in result.trials:
            writer.writerow(
                [
                    r.info.action,
                    r.info.object,
                    r.info.grasp,
                    r.info.trial,
                    r.info.source,
                    f"{r.segment[0]:.3f}",
                    f"{r.segment[1]:.3f}",
                    *(int(r.fired[c]) for c in result.columns),
                    " ".join(r.adaptive_detectors),
                ]
            )
    paths.append(path)

    figure_paths = _figures(out, result, harness, provenance, fetch)
    data = result.to_json()
    data["provenance"] = provenance
    data["measurement"] = measurement or {}
    data["comparison"] = [row.to_json() for row in compare.compare(result)]
    data["targets"] = {
        "fp_slack": compare.FP_SLACK,
        "tp_share": compare.TP_SHARE,
        "accuracy": compare.ACCURACY,
    }
    if snapshot is not None:
        data["rankings"] = rk.rankings_json(snapshot.kb, measured.kb if measured else None)
    data["seconds"] = round(seconds, 3)
    data["figures"] = [p.name for p in figure_paths]
    path = out / "evaluation.json"
    path.write_text(json.dumps(data, indent=1) + "\n")
    paths.append(path)
    return paths + figure_paths


def _figures(
    out: Path, result: Any, harness: Any, provenance: dict[str, Any], fetch: Callable[[Any], Any]
) -> list[Path]:
    from slipkb.detectors.algorithms.tactile import tactile_trace
    from slipkb.detectors.evaluation import figures

    kind = "simulated" if provenance.get("simulated") else "recorded"
    paths = [
        figures.figure_counts(
            out / "counts_per_action.png",
            result,
            title=f"Detections per action, {len(result.trials)} {kind} trials "
            f"(adaptive: task {result.task}, {result.strategy})",
        ),
        figures.figure_confusion(out / "motion_confusion.png", result),
        figures.figure_adaptive(
            out / "adaptive_vs_fixed.png",
            result,
            title=f"Adaptive against the fixed detectors task {result.task} admits, "
            f"{len(result.trials)} {kind} trials ({result.strategy})",
        ),
    ]
    example = next((r for r in result.trials if r.info.action == "slip_down"), None)
    if example is None:
        return paths
    recording = fetch(example.info)
    if recording.tactile is None or recording.wrench is None:
        return paths
    trace = tactile_trace(recording.tactile, harness.detectors.tactile)
    paths.append(
        figures.figure_slip_down(
            out / "fig1_slip_down.png",
            recording,
            trace,
            harness.detectors.tactile.threshold,
            example.segment,
            title=f"Fig. 1 ({kind}): slip downwards, {example.info.object}, "
            f"{example.info.grasp}, trial {example.info.trial}",
        )
    )
    return paths
