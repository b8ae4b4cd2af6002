"""``slipkb worker`` and ``slipkb demo``: the detector worker and the end-to-end demo.

* ``worker --robot ID --source sim:SCRIPT|bag:PATH|csv:PATH --service URL[,URL...] [--kb DIR]
  [--realtime|--fast] [--duration S]`` runs one robot's detector worker against a running
  service (``slipkb serve``; several URLs: replicas, the next tried when one is gone) and
  prints its timeline.
* ``demo [--out DIR] [--no-figure]`` runs everything on this machine: the service (the real
  uvicorn server, in a thread of this process, on a free loopback port), one simulated robot
  with its worker (a real WebSocket over loopback) and a scripted task planner (the real HTTP
  client): pick -> carry while the base drives (the object slips down, the grip tightens) ->
  hand over (a simulated person pulls the object up, the hand lets go). Before the task that
  starts a motion (the grasp, the drive) the planner announces it (``PUT
  /v1/robots/{robot}/motion``). Exit 0 only if the object was handed over and nothing was
  dropped.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.options import add_token, positive_seconds
from slipkb.clients.cli.render import TIMELINE_HEADER, timeline_row, worker_row

DEFAULT_OUT = Path("slipkb-out")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    worker = add_command(
        sub,
        "worker",
        description="Runs one robot's detector worker against a running slipkb service: it "
        "grounds the motion context, runs the detector the service selects, feeds the "
        "selected grasp controller and reports changes. It keeps its last decision while "
        "the service is away and reconnects with backoff.",
    )
    worker.add_argument("--robot", required=True, help="robot id (as the planner names it)")
    worker.add_argument(
        "--source",
        required=True,
        metavar="sim:SCRIPT|bag:PATH|csv:PATH",
        help="sim:hand_over, sim:carry, sim:hold, sim:drop (closed-loop simulated world; "
        "add ?stop=wrench_sensor@T0[-T1] to stop a stream, dead= to send zeros, frozen= to repeat "
        "the last frame), bag:PATH or csv:PATH (replay a recording)",
    )
    worker.add_argument(
        "--service",
        required=True,
        metavar="URL[,URL...]",
        help="http://HOST:PORT; several, separated by commas, are replicas of one service: "
        "when the current one is gone the worker moves to the next at once",
    )
    add_token(worker)
    worker.add_argument("--kb", type=Path, default=None, metavar="DIR", help="knowledge base")
    pace = worker.add_mutually_exclusive_group()
    pace.add_argument(
        "--realtime", dest="realtime", action="store_true", default=True, help="(default)"
    )
    pace.add_argument(
        "--fast",
        dest="realtime",
        action="store_false",
        help="run the source as fast as possible (message order kept)",
    )
    worker.add_argument(
        "--duration", type=positive_seconds, default=None, metavar="S", help="seconds"
    )
    worker.add_argument(
        "--stale-after",
        type=float,
        default=0.5,
        metavar="S",
        help="a sensor with no frame for S seconds is reported unavailable (default 0.5)",
    )
    worker.add_argument("--seed", type=int, default=0, help="noise seed of the simulated world")
    worker.add_argument("--quiet", action="store_true", help="print only the summary")
    worker.set_defaults(func=_worker)

    demo = add_command(
        sub,
        "demo",
        description="The end-to-end demo on a SIMULATED robot: pick -> carry while the base "
        "drives (the object slips down and the grip tightens) -> hand over to a simulated "
        "person (the hand lets go). Exit 0 only if the object was handed over.",
    )
    demo.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, metavar="DIR", help="where the figure goes"
    )
    demo.add_argument("--no-figure", action="store_true", help="do not write the PNG")
    demo.add_argument("--kb", type=Path, default=None, metavar="DIR", help="knowledge base")
    demo.add_argument("--seed", type=int, default=0, help="noise seed of the simulated world")
    demo.add_argument(
        "--timeout",
        type=positive_seconds,
        default=50.0,
        metavar="S",
        help="give up after S wall seconds",
    )
    demo.set_defaults(func=_demo)


# --- worker ------------------------------------------------------------------------------------


def _worker(args: argparse.Namespace) -> int:
    # Here, not at the top: asyncio would be most of what `slipkb worker --help` imports.
    import asyncio

    from slipkb.clients.worker_link import WorkerLink, run_worker, service_urls, worker_url
    from slipkb.detectors.runtime.worker import Worker
    from slipkb.detectors.sources import open_source
    from slipkb.service.engine.snapshot import load_snapshot

    # A bad URL is an error before anything starts.
    services = service_urls(args.service)
    url = ", ".join(worker_url(service, args.robot) for service in services)
    kb = load_snapshot(args.kb).kb
    source = open_source(args.source, kb=kb, seed=args.seed)

    def show(entry: Any) -> None:
        if not args.quiet:
            print(worker_row(entry.t, entry.kind, entry.text), flush=True)

    print(
        f"slipkb worker: robot {args.robot}, source {args.source}, "
        f"service{'s' if len(services) > 1 else ''} {url}"
        + (" (simulated world)" if args.source.startswith("sim:") else ""),
        flush=True,
    )
    worker = Worker(args.robot, source, kb, stale_after=args.stale_after, on_entry=show)
    worker.setup()
    link = WorkerLink(worker, services, token=args.token)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        # A fast (simulated) run waits briefly for the service, so its first seconds are not
        # over before anyone listens; a real-time worker starts at once.
        await run_worker(
            worker,
            link,
            realtime=args.realtime,
            duration=args.duration,
            stop=stop,
            connect_first=0.0 if args.realtime else 5.0,
        )

    asyncio.run(main())
    detector, controller = worker.detector_name, worker.controller_name
    worker.shutdown()
    outcome = ""
    world = getattr(source, "world", None)
    if world is not None:
        outcome = f", object {world.state.outcome.replace('_', ' ')}"
    print(
        f"slipkb worker: done at t={worker.t:.2f} s, decision #{worker.decision_seq} "
        f"({detector or 'no detector'} -> {controller or 'no controller'})"
        f", {link.connects} connection(s)"
        + (f", {link.hops} move(s) to another service" if link.hops else "")
        + outcome,
        flush=True,
    )
    return 0


# --- demo --------------------------------------------------------------------------------------

ROBOT = "demo_robot"


class _Printer:
    """Thread-safe timeline lines: simulated time, who, what."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self._lock = threading.Lock()
        self._clock = clock

    def __call__(self, who: str, text: str, t: float | None = None) -> None:
        stamp = self._clock() if t is None else t
        with self._lock:
            print(timeline_row(stamp, who, text), flush=True)


#: The motion context a world's planned joint motion is (the motions a planner commands: the
#: hand's grasp, the base's drive; the arm's lift follows the grasp without a task of its own).
_COMMANDED = {"grasp": "grasp", "move_base_forward": "move_base", "move_base_backward": "move_base"}


def _plan(world: Any) -> dict[str, tuple[str, float]]:
    """What the planner commands with each task of the world's script: the motion context
    that task's first phase starts, and how long the plan runs it (the phases of that
    context in a row), as the planner that wrote the plan knows it."""
    plan: dict[str, tuple[str, float]] = {}
    phases = list(world.phases)
    for i, phase in enumerate(phases):
        motion = _COMMANDED.get(phase.motion)
        if phase.gate is None or motion is None:
            continue
        duration = 0.0
        for later in phases[i:]:
            if _COMMANDED.get(later.motion) != motion or (later is not phase and later.gate):
                break
            duration += later.duration
        plan[phase.gate] = (motion, duration)
    return plan


def _planner(
    url: str,
    say: _Printer,
    done: threading.Event,
    result: dict[str, Any],
    plan: dict[str, tuple[str, float]],
) -> None:
    """The scripted task planner: only the public HTTP client, reacting to the robot's events.

    Before it sets a task that starts a motion (``plan``) it announces that motion, the way a
    planner that commands the robot would: the service has the context before the joints
    move."""
    from slipkb.clients.errors import ClientError
    from slipkb.clients.planner import PlannerClient

    def start(client: PlannerClient, task: str, why: str) -> None:
        if task in plan:
            motion, duration = plan[task]
            state = client.announce_motion(ROBOT, motion, duration)
            say("planner", f"announces {motion} for {duration:g} s (service: motion "
                f"{state.motion}, set by {state.motion_source})")
            result["commands"].append(f"{motion} {duration:g} s")
        say("planner", f"{why}task -> {task}")
        client.set_task(ROBOT, task)
        result["tasks"].append(task)

    steps = [
        ("pick", ("move_arm", "hold"), "robot still after the lift: the pick is done"),
        ("carry", ("move_base", "hold"), "base stopped after driving: carry done"),
        ("hand_over", None, ""),
    ]
    try:
        with PlannerClient(url, timeout=10.0) as client:
            client.register(ROBOT)  # a motion is announced for a registered robot
            start(client, steps[0][0], "")
            index, seen = 0, list[str]()
            for event in client.events(ROBOT):
                if done.is_set():
                    break
                result["events"] = result.get("events", 0) + 1
                if event.type == "slip":
                    result["planner_slips"].append(event.data.get("kind"))
                if event.type == "action" and event.data.get("action") == "release":
                    say("planner", "saw the hand release the object")
                    result["planner_saw_release"] = True
                if event.type != "decision":
                    continue
                motion = event.data.get("motion")
                wanted = steps[index][1]
                if wanted is None:
                    continue
                if (not seen and motion == wanted[0]) or (seen and motion == wanted[1]):
                    seen.append(motion)
                if len(seen) == 2:
                    index, seen = index + 1, []
                    start(client, steps[index][0], f"{steps[index - 1][2]}; ")
    except ClientError as exc:
        if not done.is_set():
            say("planner", f"error: {exc}")
            result["planner_error"] = str(exc)


def _demo(args: argparse.Namespace) -> int:
    import asyncio

    from slipkb.clients.worker_link import WorkerLink, run_worker
    from slipkb.detectors.runtime.worker import Worker
    from slipkb.detectors.sources import open_source
    from slipkb.detectors.sources.sim import SimSource
    from slipkb.service.engine.snapshot import load_snapshot
    from slipkb.service.http.server import ServerOptions, ServiceThread
    from slipkb.service.http.settings import Settings

    wall0 = time.monotonic()
    snapshot = load_snapshot(args.kb)
    kb = snapshot.kb
    source = open_source("sim:hand_over", kb=kb, seed=args.seed)
    assert isinstance(source, SimSource)  # a sim: spec always gives the simulated world
    world = source.world
    print(
        "slipkb demo: a SIMULATED robot (closed-loop world of detectors/world.py: a "
        f"{world.object.mass_kg:g} kg {world.object.name.replace('_', ' ')} in an SDH-2 hand "
        "on a mobile base)\n"
        "  driven by the real parts: the decision service (HTTP + WebSocket), the knowledge "
        "base, the slip detectors, the grasp controllers and the planner client.",
        flush=True,
    )
    # The service as `slipkb serve` runs it, but in a thread of this process on a free
    # loopback port, and quieter: its log lines would break up the timeline.
    service = ServiceThread(
        Settings(host="127.0.0.1", port=0),
        loader=lambda _: snapshot,
        options=ServerOptions(log_level="error", timeout_graceful_shutdown=2),
    )
    service.start()
    print(
        f"service: {service.url} (uvicorn in a thread of this process; kb "
        f"{snapshot.kb_hash[:12]}, strategy {snapshot.default_strategy})",
        flush=True,
    )
    worker: Worker | None = None
    say = _Printer(lambda: worker.t if worker is not None else 0.0)

    def show(entry: Any) -> None:
        if entry.kind == "decision":
            say("service", entry.text.removeprefix("decision "), entry.t)
        elif entry.kind == "info" and entry.text.startswith("link:"):
            say("link", entry.text.removeprefix("link: "), entry.t)
        elif entry.kind != "info":
            say("worker", entry.text, entry.t)

    world.on_event = lambda t, text: say("sim world", text, t)
    worker = Worker(ROBOT, source, kb, on_entry=show)
    worker.setup()
    link = WorkerLink(worker, service.url)
    print(f"worker: robot {ROBOT} on sim:hand_over, push channel {link.url}", flush=True)
    print(
        "who: planner = the scripted task planner (HTTP client); service = a decision pushed "
        "to the worker,\n     with its reason; worker = motion monitor, slip detector and grasp "
        "controller;\n     sim world = what really happens in the simulation (ground truth)\n",
        flush=True,
    )
    print(TIMELINE_HEADER, flush=True)
    done = threading.Event()
    result: dict[str, Any] = {"tasks": [], "commands": [], "planner_slips": [],
                              "planner_saw_release": False}
    planner = threading.Thread(target=_planner, args=(service.url, say, done, result,
                                                      _plan(world)), daemon=True)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()

        def watchdog() -> None:
            if world.state.outcome in ("dropped", "pulled_out"):
                stop.set()
            elif time.monotonic() - wall0 > args.timeout:
                say("demo", f"timed out after {args.timeout:g} s (wall clock)")
                stop.set()
            else:
                loop.call_later(0.05, watchdog)

        watchdog()
        planner.start()
        await run_worker(worker, link, realtime=False, stop=stop, connect_first=5.0)

    try:
        asyncio.run(main())
    finally:
        done.set()
        worker.shutdown()
        service.stop()
        planner.join(timeout=3.0)
    wall = time.monotonic() - wall0
    figure = None
    if not args.no_figure:
        from slipkb.clients.cli.demo_figure import write_timeline

        figure = write_timeline(args.out / "demo_timeline.png", worker, world)
    return _summary(worker, world, link, result, figure, wall)


def _summary(
    worker: Any, world: Any, link: Any, result: dict[str, Any], figure: Path | None, wall: float
) -> int:
    state = world.state
    slips = [e for e in worker.timeline if e.kind == "slip"]
    actions = [e for e in worker.timeline if e.kind == "action"]
    decisions = [e for e in worker.timeline if e.kind == "decision"]
    kinds: dict[str, int] = {}
    for entry in slips:
        kind = entry.text.split()[1]
        kinds[kind] = kinds.get(kind, 0) + 1
    ok = state.outcome == "handed_over"
    outcome = {
        "handed_over": "HANDED OVER to the person",
        "dropped": "DROPPED",
        "pulled_out": "PULLED OUT of a hand that did not let go",
        "held": "still held (the hand-over did not happen)",
        "not_grasped": "never grasped",
    }.get(state.outcome, state.outcome)
    print("\nsummary (simulated world):")
    print(f"  object:      {outcome}; dropped: {'yes' if state.outcome == 'dropped' else 'no'}")
    print(f"  tasks set by the planner: {' -> '.join(result['tasks']) or '(none)'}")
    print(f"  motions it announced:     {', '.join(result['commands']) or '(none)'}")
    print(
        f"  decisions:   {len(decisions)} pushed and applied; detector activations "
        + ", ".join(f"{k} x{v}" for k, v in sorted(worker.activations.items()))
    )
    # Score each detection against the world's ground truth: a detection within 0.3 s of a
    # true slip (it may lag the slip by a frame or two) is a hit.
    true = [(a, b) for a, b, _ in state.slips]
    hits = sum(1 for e in slips if any(a - 0.05 <= e.t <= b + 0.3 for a, b in true))
    print(
        f"  slip events: {len(slips)} detected ("
        + (", ".join(f"{k} x{v}" for k, v in sorted(kinds.items())) or "none")
        + f"), {hits} during a true slip, {len(slips) - hits} false alarm(s)"
    )
    real = ", ".join(
        f"{abs(mm):.1f} mm {'up' if mm > 0 else 'down'} at {a:.1f} s"
        + (
            " (out of the hand, into the person's)"
            if mm > 0 and ok and k == len(state.slips) - 1
            else ""
        )
        for k, (a, _, mm) in enumerate(state.slips)
    )
    print(f"  true slips:  {real or 'none'} (ground truth of the simulated world)")
    tightened = sum(1 for a in actions if a.data.get("action") == "tighten")
    released = any(a.data.get("action") == "release" for a in actions)
    print(
        f"  controller:  {tightened} tighten(s), "
        f"{'released' if released else 'never released'}; final grip {worker.grip:.2f}"
    )
    print(
        f"  planner:     {result.get('events', 0)} events received"
        + (", saw the release" if result.get("planner_saw_release") else "")
    )
    print(f"  link:        {link.connects} connection(s), {link.decisions} decision(s) received")
    if figure is not None:
        print(f"  figure:      {figure}")
    print(f"  simulated {worker.t:.1f} s in {wall:.1f} s wall clock")
    print("demo: OK" if ok else "demo: FAILED", flush=True)
    return 0 if ok else 1


def _main() -> int:  # pragma: no cover - convenience for python -m
    from slipkb.clients.cli import main

    return main(["demo", *sys.argv[1:]])
