"""``slipkb simulate`` and ``slipkb evaluate``: the paper's experiment (§2.2), simulated.

* ``simulate --out DIR [--trials N] [--seed S] [--format ros1|ros2] [--kb DIR]`` writes one
  labelled bag per trial (7 actions x 3 objects x 2 grasps x N) and ``manifest.json``
  (action, object, grasp, trial, seed and file of every bag).
* ``evaluate [--recordings DIR] [--out DIR] [--trials N] [--seed S] [--kb DIR] [--strategy S]
  [--task T]`` prints Tables 1-2 with the adaptive column and the motion monitor's confusion,
  and writes CSV, JSON and PNG figures to ``--out``. Without ``--recordings`` it evaluates a
  freshly simulated set held in memory (no bags written).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from slipkb.clients.cli.commands import add_command
from slipkb.ontology.errors import RecordingError, SignalError

DEFAULT_OUT = "slipkb-out/evaluation"


def register(sub: Any) -> None:
    """Add ``simulate`` and ``evaluate`` to the ``slipkb`` sub-command parsers."""
    sim = add_command(
        sub,
        "simulate",
        description="Simulate the experiment of §2.2 (7 actions x 3 objects x 2 grasps x N "
        "trials) and write one labelled ROS bag per trial plus manifest.json. The physics is "
        "described in docs/simulation.md; it is not tuned to the paper's counts.",
    )
    sim.add_argument("--out", required=True, type=Path, help="folder for the bags (created)")
    _common(sim)
    sim.add_argument(
        "--format", choices=("ros1", "ros2"), default="ros1", help="bag format (default ros1)"
    )
    sim.add_argument("--overwrite", action="store_true", help="replace bags that exist")
    sim.set_defaults(func=run_simulate)

    ev = add_command(
        sub,
        "evaluate",
        description="Run the tactile, force and combined detectors and the knowledge base's "
        "adaptive selection on labelled trials; print Tables 1-2 and the motion monitor's "
        "confusion matrix; write CSV, JSON and PNG figures.",
    )
    given = ev.add_mutually_exclusive_group()
    given.add_argument(
        "--recordings",
        type=Path,
        default=None,
        help="folder of labelled bags or one-window CSV files (e.g. from `slipkb simulate`); "
        "default: simulate a fresh set in memory",
    )
    given.add_argument(
        "--csv",
        type=Path,
        nargs="+",
        action="extend",
        metavar="CSV",
        help="CSV recordings (docs/recordings.md) whose windows are labelled trials",
    )
    ev.add_argument(
        "--out",
        type=Path,
        default=Path(DEFAULT_OUT),
        help=f"folder for tables and figures (default {DEFAULT_OUT})",
    )
    _common(ev)
    ev.add_argument("--strategy", default=None, help="selection strategy (default: the KB's)")
    ev.add_argument(
        "--task", default=None, help="task context of the adaptive column (default carry)"
    )
    ev.add_argument(
        "--min-dwell",
        type=float,
        default=0.2,
        help="motion monitor minimum dwell in s (default 0.2)",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=run_evaluate)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trials",
        type=int,
        default=10,
        help="simulated trials per action, object and grasp (default 10: the paper's 60 per "
        "action; ignored with --recordings)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--kb", type=Path, default=None, help="knowledge-base folder (default: the packaged one)"
    )


def _grasp_rotation(snapshot: Any) -> tuple[tuple[float, ...], ...]:
    """The force detector's ``grasp_rotation``, so simulated wrenches use the KB's frames."""
    from slipkb.detectors.algorithms.params import ForceParameters

    kb = snapshot.kb
    params = ForceParameters.from_detector(kb.detector("force_slip_detector"), kb)
    return params.grasp_rotation


def run_simulate(args: argparse.Namespace) -> int:
    from slipkb.detectors.io.recordings import write_bag
    from slipkb.detectors.sim.simulator import SimulationConfig, simulate_trial, trial_specs
    from slipkb.service.engine.snapshot import load_snapshot

    out: Path = args.out
    specs = trial_specs(args.trials, args.seed)
    config = SimulationConfig(grasp_rotation=_grasp_rotation(load_snapshot(args.kb)))
    _writable_folder(out)
    suffix = ".bag" if args.format == "ros1" else ""
    files = []
    started = time.perf_counter()
    for spec in _progress(specs, "simulate", disable=False):
        name = f"{spec.name}{suffix}"
        write_bag(
            out / name, simulate_trial(spec, config), format=args.format, overwrite=args.overwrite
        )
        files.append({"file": name, **spec.to_json()})
    manifest = {
        "generator": "slipkb simulate",
        "simulated": True,
        "seed": args.seed,
        "trials": args.trials,
        "format": args.format,
        "rates_hz": {
            "tactile": config.tactile_hz,
            "wrench": config.wrench_hz,
            "joints": config.joint_hz,
        },
        "grasp_rotation": [list(r) for r in config.grasp_rotation],
        "files": files,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(
        f"wrote {len(files)} labelled {args.format} bags and manifest.json to {out} "
        f"in {time.perf_counter() - started:.1f} s"
    )
    return 0


def _writable_folder(out: Path) -> None:
    """Create ``out`` (and parents), or say clearly why it cannot be the output folder."""
    if out.exists() and not out.is_dir():
        raise RecordingError("exists and is not a folder; --out needs a folder", file=str(out))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create the output folder ({exc.strerror})",
                             file=str(out)) from exc


def _progress(
    items: Iterable[Any], what: str, *, disable: bool, total: int | None = None
) -> Iterable[Any]:
    from tqdm import tqdm

    return tqdm(
        items,
        desc=what,
        unit="trial",
        file=sys.stderr,
        disable=disable or None,
        total=total,
        leave=False,
    )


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


def run_evaluate(args: argparse.Namespace) -> int:
    from slipkb.detectors.evaluation import evaluate as ev
    from slipkb.detectors.sim.simulator import SimulationConfig, simulate_trial, trial_specs
    from slipkb.service.engine.snapshot import load_snapshot

    started = time.perf_counter()
    _writable_folder(args.out)
    snapshot = load_snapshot(args.kb)
    task = args.task or ev.DEFAULT_TASK
    harness = ev.Harness(snapshot, task=task, strategy=args.strategy, min_dwell=args.min_dwell)
    provenance: dict[str, Any]
    trials: Iterable[tuple[Any, Any]]
    if args.recordings is None and not args.csv:
        specs = trial_specs(args.trials, args.seed)
        config = SimulationConfig(grasp_rotation=_grasp_rotation(snapshot))

        def simulated() -> Iterator[tuple[Any, Any]]:
            for spec in specs:
                yield (
                    ev.TrialInfo(
                        spec.action, spec.object, spec.grasp, spec.trial, f"simulated:{spec.name}"
                    ),
                    simulate_trial(spec, config),
                )

        by_name = {f"simulated:{spec.name}": spec for spec in specs}

        def fetch(info: Any) -> Any:
            return simulate_trial(by_name[info.source], config)

        trials, total = simulated(), len(specs)
        provenance = {
            "simulated": True,
            "generator": "slipkb.detectors.sim.simulator",
            "seed": args.seed,
            "trials_per_cell": args.trials,
        }
    elif args.csv:
        windows = _csv_trials(args.csv)
        trials = (
            _trial(ev.TrialInfo("", source=src), rec, src, None) for src, rec in windows.items()
        )
        total = len(windows)

        def fetch(info: Any) -> Any:
            return windows[info.source]

        provenance = {
            "recordings": ", ".join(str(p) for p in args.csv),
            "simulated": False,
            "seed": None,
            "trials_per_cell": None,
        }
    else:
        entries, manifest = _recorded_trials(args.recordings)
        trials, total = _read_trials(entries), len(entries)

        def fetch(info: Any) -> Any:
            from slipkb.detectors.io.recordings import read_recording

            return read_recording(info.source)

        provenance = {
            "recordings": str(args.recordings),
            "simulated": bool(manifest.get("simulated", False)),
            "seed": manifest.get("seed"),
            "trials_per_cell": manifest.get("trials"),
        }
    progress = _progress(trials, "evaluate", disable=args.no_progress, total=total)
    result = harness.evaluate(progress)
    if not result.trials:
        raise SignalError("no trials to evaluate")
    seconds = time.perf_counter() - started
    paths = write_outputs(args.out, result, harness, provenance, seconds, fetch)
    source = "SIMULATED trials" if provenance["simulated"] else "recorded trials"
    print(
        f"slipkb evaluate: {len(result.trials)} {source}, task {result.task}, strategy "
        f"{result.strategy}, knowledge base {result.kb_hash[:12]}"
    )
    print(ev.format_tables(result))
    print(f"\n{seconds:.1f} s; wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def write_outputs(
    out: Path,
    result: Any,
    harness: Any,
    provenance: dict[str, Any],
    seconds: float,
    fetch: Callable[[Any], Any],
) -> list[Path]:
    """Tables (CSV), everything (JSON) and the figures (PNG) into ``out``."""
    from slipkb.detectors.evaluation import evaluate as ev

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
                *ev.COLUMNS,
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
                    *(int(r.fired[c]) for c in ev.COLUMNS),
                    " ".join(r.adaptive_detectors),
                ]
            )
    paths.append(path)

    figure_paths = _figures(out, result, harness, provenance, fetch)
    data = result.to_json()
    data["provenance"] = provenance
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
