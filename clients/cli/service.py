"""``slipkb serve`` and the planner's verbs: ``task set``, ``motion``, ``robot show|add|remove``,
``robots``, ``events``, ``strategy set`` (and ``decide --url``, through :func:`remote_decide`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.options import add_url, default_url, parse_sensors, positive_seconds
from slipkb.clients.cli.render import describe_robot, event_line, render_decision, robot_list


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    serve = add_command(sub, "serve")
    serve.add_argument(
        "--host", default=None, help="address to listen on (default: $SLIPKB_HOST or 127.0.0.1)"
    )
    serve.add_argument(
        "--port", type=int, default=None, help="TCP port, 0 = any free one (default: 8000)"
    )
    serve.add_argument("--kb", type=Path, default=None, metavar="DIR", help="knowledge base")
    serve.add_argument("--strategy", default=None, help="selection strategy (default: ranked)")
    serve.add_argument(
        "--store", default=None, metavar="URL",
        help="keep the robots, the knowledge base's revisions and the strategy in this "
        "PostgreSQL database (postgresql://user@host:port/db), shared by every replica started "
        "with it (default: $SLIPKB_STORE, or embedded stores of this process)",
    )
    serve.add_argument(
        "--replica", default=None, metavar="NAME",
        help="with --store: this replica's name, shown with the robots whose worker it holds "
        "(default: HOST-PORT)",
    )
    serve.add_argument(
        "--workers", type=int, default=1, metavar="N",
        help="with --store: run N replicas on this port, one process each (the kernel spreads "
        "the connections; a replica that dies is started again)",
    )
    serve.add_argument(
        "--state",
        type=Path,
        default=None,
        metavar="FILE",
        help="keep the registered robots and their tasks in FILE (SQLite), so a restarted "
        "service remembers them; a FILE ending in .json (the task file of earlier versions) "
        "is imported once into the same name ending in .sqlite3",
    )
    serve.add_argument(
        "--max-robots",
        type=int,
        default=None,
        metavar="N",
        help="robots registered at once; one more is refused (default: $SLIPKB_MAX_ROBOTS or "
        "10000)",
    )
    serve.add_argument(
        "--watch",
        action="store_true",
        default=None,
        help="pick up files edited by hand in the --kb DIR (through the same gate as an edit)",
    )
    serve.add_argument(
        "--watch-seconds",
        type=positive_seconds,
        default=None,
        metavar="S",
        help="how often --watch looks at DIR (default: $SLIPKB_WATCH_SECONDS or 1)",
    )
    serve.add_argument(
        "--rules-timeout",
        type=positive_seconds,
        default=None,
        metavar="S",
        help="seconds one clingo run of the rules may take (default: $SLIPKB_RULES_TIMEOUT or 20)",
    )
    serve.add_argument(
        "--tokens",
        type=Path,
        default=None,
        metavar="FILE",
        help="the tokens file (slipkb token add); without it the service listens on loopback "
        "only (default: $SLIPKB_TOKENS_FILE)",
    )
    serve.add_argument(
        "--tokens-in-store", action="store_true", default=None,
        help="with --store: the tokens are the shared store's (slipkb token add --store URL), "
        "the same on every replica; instead of --tokens FILE (default: "
        "$SLIPKB_TOKENS_IN_STORE)",
    )
    serve.add_argument(
        "--allow-origin", action="append", default=None, metavar="ORIGIN",
        help="a browser origin (https://host:port) that may write and open the worker channel; "
        "repeat for more (default: $SLIPKB_ALLOWED_ORIGINS, none)",
    )
    serve.add_argument(
        "--anonymous-read", action="store_true", default=None,
        help="with --tokens: callers without a token may read (the fleet, decisions, the "
        "knowledge base, the operator's page read-only), nothing more",
    )
    serve.add_argument(
        "--allow-host", action="append", default=None, metavar="NAME",
        help="a Host name the service answers to (repeat for more); default without tokens: "
        "the loopback names only (a guard against DNS rebinding), with tokens: any",
    )
    serve.add_argument("--ssl-certfile", default=None, metavar="PEM",
                       help="serve https/wss with this certificate (docs/security.md)")
    serve.add_argument("--ssl-keyfile", default=None, metavar="PEM",
                       help="the certificate's private key")
    serve.add_argument(
        "--forwarded-allow-ips", default=None, metavar="IPS",
        help="reverse proxies whose X-Forwarded-For/-Proto are believed (uvicorn's option)",
    )
    serve.add_argument(
        "--sandbox-wall-seconds", type=positive_seconds, default=None, metavar="S",
        help="wall-clock seconds one check of an edit or reload may take in the sandbox "
        "(default: $SLIPKB_SANDBOX_WALL_SECONDS or 30)",
    )
    serve.add_argument(
        "--sandbox-cpu-seconds", type=positive_seconds, default=None, metavar="S",
        help="CPU seconds one check may use (default: $SLIPKB_SANDBOX_CPU_SECONDS or 30)",
    )
    serve.add_argument(
        "--sandbox-memory-bytes", type=int, default=None, metavar="N",
        help="address space of the sandbox's child process "
        "(default: $SLIPKB_SANDBOX_MEMORY_BYTES or 4 GiB)",
    )
    serve.add_argument(
        "--max-file-bytes", type=int, default=None, metavar="N",
        help="largest knowledge-base file read or uploaded (default: 4 MiB)",
    )
    serve.add_argument(
        "--max-kb-files", type=int, default=None, metavar="N",
        help="most files of one kind in the knowledge base (default: 512)",
    )
    serve.add_argument(
        "--http", default="auto", choices=["auto", "h11", "httptools"], help="HTTP parser"
    )
    serve.add_argument(
        "--loop", default="auto", choices=["auto", "asyncio", "uvloop"], help="event loop"
    )
    serve.add_argument(
        "--ws",
        default="auto",
        choices=["auto", "websockets", "websockets-sansio", "wsproto"],
        help="WebSocket implementation",
    )
    serve.add_argument("--log-level", default="warning", help="uvicorn log level")
    serve.set_defaults(func=_serve)

    task = add_command(sub, "task")
    task_sub = task.add_subparsers(dest="task_command", metavar="ACTION", required=True)
    task_set = task_sub.add_parser("set", help="set the task context of a robot")
    task_set.add_argument("--robot", required=True, help="robot id")
    task_set.add_argument("--task", required=True, help="pick, place, carry, hand_over, ...")
    task_set.add_argument("--json", action="store_true", help="print the robot state as JSON")
    add_url(task_set)
    task_set.set_defaults(func=_task_set)

    motion = add_command(
        sub,
        "motion",
        description="Announce the motion a robot is about to start (its context at once, "
        "checked by the motion monitor on the robot; docs/motion.md), or --cancel it.",
    )
    motion.add_argument("robot", help="robot id")
    motion.add_argument("motion", nargs="?", default=None, metavar="CONTEXT",
                        help="the motion context: move_base, move_arm, grasp, ...")
    motion.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                        help="seconds the motion is expected to last")
    motion.add_argument("--source", default="planner", metavar="NAME",
                        help="who commands it (default: planner)")
    motion.add_argument("--cancel", action="store_true",
                        help="cancel the announced motion (back to the monitor's context)")
    motion.add_argument("--json", action="store_true", help="print the robot state as JSON")
    add_url(motion)
    motion.set_defaults(func=_motion)

    robot = add_command(sub, "robot")
    robot_sub = robot.add_subparsers(dest="robot_command", metavar="ACTION", required=True)
    show = robot_sub.add_parser("show", help="contexts, sensors, decision, acknowledged state")
    show.add_argument("robot", help="robot id")
    show.add_argument("--json", action="store_true", help="print the state as JSON")
    add_url(show)
    show.set_defaults(func=_robot_show)
    add = robot_sub.add_parser("add", help="register a robot (nothing changes if it is)")
    add.add_argument("robot", help="robot id")
    add_url(add)
    add.set_defaults(func=_robot_add)
    remove = robot_sub.add_parser(
        "remove", help="remove a robot and its task (its worker is closed)"
    )
    remove.add_argument("robot", help="robot id")
    add_url(remove)
    remove.set_defaults(func=_robot_remove)

    robots = add_command(sub, "robots")
    robots.add_argument("--json", action="store_true", help="print JSON")
    add_url(robots)
    robots.set_defaults(func=_robots)

    events = add_command(sub, "events")
    events.add_argument("robot", help="robot id")
    events.add_argument("--count", type=int, default=None, help="stop after N events")
    events.add_argument("--json", action="store_true", help="one JSON object per line")
    add_url(events)
    events.set_defaults(func=_events)

    strategy = add_command(sub, "strategy")
    strategy_sub = strategy.add_subparsers(dest="strategy_command", metavar="ACTION", required=True)
    strategy_set = strategy_sub.add_parser("set", help="use another strategy from now on")
    strategy_set.add_argument("name", help="ranked, expected_cost, fixed, fixed:DETECTOR")
    add_url(strategy_set)
    strategy_set.set_defaults(func=_strategy_set)


# --- serve -------------------------------------------------------------------------------------


def _serve(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError
    from slipkb.ontology.model import Decider
    from slipkb.service.editing.editor import open_history
    from slipkb.service.fleet.hub import Hub
    from slipkb.service.fleet.sqlite_store import open_robot_store
    from slipkb.service.http.app import default_gate, default_loader
    from slipkb.service.http.server import Server, ServerOptions, check_exposure
    from slipkb.service.http.settings import Settings

    given = {
        "host": args.host,
        "port": args.port,
        "kb_dir": args.kb,
        "strategy": args.strategy,
        "state_file": args.state,
        "store": args.store,
        "replica": args.replica,
        "max_robots": args.max_robots,
        "rules_timeout": args.rules_timeout,
        "watch": args.watch,
        "watch_seconds": args.watch_seconds,
        "tokens_file": args.tokens,
        "tokens_in_store": args.tokens_in_store,
        "allowed_origins": args.allow_origin,
        "allowed_hosts": args.allow_host,
        "anonymous_read": args.anonymous_read,
        "sandbox_wall_seconds": args.sandbox_wall_seconds,
        "sandbox_cpu_seconds": args.sandbox_cpu_seconds,
        "sandbox_memory_bytes": args.sandbox_memory_bytes,
        "max_file_bytes": args.max_file_bytes,
        "max_kb_files": args.max_kb_files,
    }
    # Options given on the command line win; the rest comes from SLIPKB_* variables.
    settings = _settings(Settings, {k: v for k, v in given.items() if v is not None})
    # Before anything is loaded: listening beyond loopback without tokens is refused.
    check_exposure(settings)
    if (args.ssl_certfile is None) != (args.ssl_keyfile is None):
        raise SlipkbError("--ssl-certfile and --ssl-keyfile go together: give both or neither")
    if settings.tokens_file is not None:
        from slipkb.service.access import read_tokens

        read_tokens(settings.tokens_file)  # missing or malformed: said before the slow load
    if settings.store is not None:
        _check_shared(settings, args.workers)
    elif args.workers != 1:
        raise SlipkbError("--workers N needs a shared store (--store postgresql://...): "
                          "replicas of one port share their robots and revisions through it")
    if settings.tokens_in_store:
        from slipkb.service.replicas.token_store import PostgresTokenStore

        store = PostgresTokenStore(settings.store, "serve")
        if not store.records():
            print(f"slipkb serve: no tokens in {store.where} yet: every call is refused until "
                  "one is added (slipkb token add --store URL ...)", flush=True)
    if settings.watch and (settings.kb_dir is None or not settings.kb_history):
        raise SlipkbError(
            "--watch needs a knowledge-base directory with a history (--kb DIR, "
            "SLIPKB_KB_HISTORY not false): the packaged knowledge base is never edited"
        )
    # Load once before binding the port, so a broken knowledge base, a directory another
    # service holds or an unknown strategy is reported as a clear message (exit 2) instead of
    # a start-up traceback; the app then takes what was opened here.
    history = None
    snapshot: Decider | None = None
    if settings.store is not None:
        pass  # the app opens the shared store (and on an empty one imports --kb) at start-up
    elif settings.kb_dir is not None and settings.kb_history:
        # The directory's history (made on first use; repaired after a crash) and its newest
        # revision; the app holds its lock from here on and gates every edit.
        history = open_history(settings.kb_dir, default_gate(settings, isolated=False))
        snapshot = history[1]
    else:
        snapshot = default_loader(settings)(settings.kb_dir)
    if snapshot is not None:
        Hub(snapshot, strategy=settings.strategy)
    if settings.state_file is not None:
        # A broken or busy state file: a clear message, not a traceback; a JSON task file of
        # an earlier version is imported here, before the service answers anyone.
        open_robot_store(settings.state_file).close()

    # The server that ``listening`` reports on (in a --workers child: that child's).
    running: list[Server] = []

    def listening(host: str, port: int) -> None:
        hub = running[-1].hub
        assert hub is not None  # the server listens only after start-up made the hub
        revision = getattr(hub.snapshot, "kb_revision", None)
        history = f"revision {revision}, " if revision is not None else ""
        watching = "; watching for hand edits" if settings.watch else ""
        if settings.store is not None:
            from slipkb.service.replicas.database import redacted

            replica = getattr(hub, "replica", None)
            watching += f"; replica {replica} of {redacted(settings.store)}"
        scheme = "https" if args.ssl_certfile else "http"
        print(
            f"slipkb service listening on {scheme}://{host}:{port} "
            f"(kb {history}{hub.snapshot.kb_hash[:12]}, strategy {hub.strategy}){watching}; "
            "Ctrl-C stops it",
            flush=True,
        )
        shown = f"[{host}]" if ":" in host else host
        print(f"slipkb serve: the operator's page is at {scheme}://{shown}:{port}/", flush=True)
        if settings.tokens_file is None and not settings.tokens_in_store:
            print(
                "slipkb serve: no tokens configured (--tokens FILE): loopback only, and every "
                "local caller may do everything",
                flush=True,
            )

    options = ServerOptions(http=args.http, loop=args.loop, ws=args.ws, log_level=args.log_level,
                            ssl_certfile=args.ssl_certfile, ssl_keyfile=args.ssl_keyfile,
                            forwarded_allow_ips=args.forwarded_allow_ips)
    if args.workers > 1:
        from slipkb.clients.cli.replicas import serve_workers

        def replica(replica_settings: Any, sockets: list[Any]) -> None:
            running.append(Server(replica_settings, options=options, on_ready=listening))
            running[-1].run(sockets=sockets)

        return serve_workers(settings, args.workers, replica)
    server = Server(settings, snapshot=None if history else snapshot, history=history,
                    options=options, on_ready=listening)
    running.append(server)
    server.run()
    why = f" ({server.received[0].name})" if server.received else ""
    print(f"slipkb serve: stopped{why}", flush=True)
    return 0 if server.started else 1


def _check_shared(settings: Any, workers: int) -> None:
    """With ``--store``: the options that go with it, and the store reachable, before the
    slow start (a clear message, not a start-up traceback)."""
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.replicas.database import connect

    if settings.state_file is not None:
        raise SlipkbError("--state and --store both keep the robots: give one (the shared "
                          "store keeps them for every replica)")
    if settings.watch:
        raise SlipkbError("--watch edits a directory's history; with --store the history is "
                          "the shared store's: edit over HTTP, or export it (slipkb kb export)")
    if not settings.kb_history:
        raise SlipkbError("with --store the revisions are the shared store's; "
                          "SLIPKB_KB_HISTORY=false does not go with it")
    if not 1 <= workers <= 64:
        raise SlipkbError(f"--workers {workers}: give 1 to 64 replicas")
    connect(settings.store).close()


def _settings(settings_class: Any, given: dict[str, Any]) -> Any:
    """``Settings(**given)``; a bad option or ``SLIPKB_*`` value is a clear message."""
    from pydantic import ValidationError
    from slipkb.ontology.errors import SlipkbError

    try:
        return settings_class(**given)
    except ValidationError as exc:
        bad = []
        for err in exc.errors():
            name = ".".join(str(part) for part in err["loc"])
            option = {"kb_dir": "kb", "state_file": "state", "tokens_file": "tokens",
                      "allowed_origins": "allow-origin", "allowed_hosts": "allow-host",
                      }.get(name, name.replace("_", "-"))
            source = f"--{option}" if name in given else f"SLIPKB_{name.upper()}"
            bad.append(f"{source}: {err['msg']} (got {err.get('input')!r})")
        raise SlipkbError("invalid setting: " + "; ".join(bad)) from exc


# --- planner verbs -----------------------------------------------------------------------------


def _client(args: argparse.Namespace) -> Any:
    from slipkb.clients.planner import PlannerClient

    return PlannerClient(args.url, token=args.token)


def _dump(data: Any) -> None:
    print(json.dumps(data, indent=2, sort_keys=True))


def _print_robot(args: argparse.Namespace, state: Any) -> int:
    if args.json:
        _dump(dict(state.raw))
    else:
        print("\n".join(describe_robot(state)))
    return 0


def _task_set(args: argparse.Namespace) -> int:
    with _client(args) as client:
        return _print_robot(args, client.set_task(args.robot, args.task))


def _motion(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError

    if args.cancel:
        if args.motion is not None or args.duration is not None:
            raise SlipkbError("slipkb motion ROBOT --cancel takes no CONTEXT and no --duration")
        with _client(args) as client:
            return _print_robot(args, client.cancel_motion(args.robot))
    if args.motion is None or args.duration is None:
        raise SlipkbError(
            "slipkb motion needs a CONTEXT and --duration S (slipkb motion cob3 move_base "
            "--duration 3.2), or --cancel"
        )
    with _client(args) as client:
        return _print_robot(
            args, client.announce_motion(args.robot, args.motion, args.duration,
                                         source=args.source)
        )


def _robot_show(args: argparse.Namespace) -> int:
    with _client(args) as client:
        return _print_robot(args, client.robot(args.robot))


def _robot_add(args: argparse.Namespace) -> int:
    with _client(args) as client:
        _, created = client.register(args.robot)
    print(f"robot {args.robot}: {'registered' if created else 'registered already'}")
    return 0


def _robot_remove(args: argparse.Namespace) -> int:
    with _client(args) as client:
        client.remove(args.robot)
    print(f"robot {args.robot}: removed")
    return 0


def _robots(args: argparse.Namespace) -> int:
    with _client(args) as client:
        states = client.robots()
    if args.json:
        _dump([dict(s.raw) for s in states])
        return 0
    for line in robot_list(states):
        print(line)
    return 0


def _events(args: argparse.Namespace) -> int:
    with _client(args) as client:
        for event in client.events(args.robot, limit=args.count):
            if args.json:
                print(json.dumps({"id": event.id, "type": event.type, **event.data}), flush=True)
            else:
                print(event_line(event), flush=True)
    return 0


def _strategy_set(args: argparse.Namespace) -> int:
    with _client(args) as client:
        change = client.set_strategy(args.name)
    changed = ", ".join(change.changed) or "none"
    print(f"strategy {change.previous} -> {change.strategy}; robots with a new decision: {changed}")
    return 0


def remote_decide(args: argparse.Namespace) -> int:
    """``slipkb decide --url U``: ask a running service instead of the local knowledge base.

    ``args`` has ``motion``, ``task``, ``sensors`` (comma-separated, ``none``, or None),
    ``strategy``, ``json``, ``url`` and ``kb`` (which must be None); the answer is printed as
    the local ``decide`` prints it.
    """
    from slipkb.clients.planner import PlannerClient
    from slipkb.ontology.errors import SlipkbError

    if getattr(args, "kb", None) is not None:
        # The service answers from the knowledge base it loaded; --kb would be ignored.
        raise SlipkbError(
            "--kb and --url exclude each other: a service answers from its own knowledge "
            "base (start it with `slipkb serve --kb DIR`)"
        )
    sensors = parse_sensors(getattr(args, "sensors", None))
    url = getattr(args, "url", None) or default_url()
    with PlannerClient(url, token=getattr(args, "token", None)) as client:
        result = client.decide(
            args.motion, args.task, sensors=sensors, strategy=getattr(args, "strategy", None)
        )
    if getattr(args, "json", False):
        print(json.dumps(dict(result.raw), indent=2))
        return 0
    print(
        render_decision(
            motion=result.motion,
            task=result.task,
            sensors=result.sensors,
            detector=result.detector,
            controller=result.controller,
            summary=result.summary,
            candidates=result.candidates,
            strategy=result.strategy,
            kb_hash=result.kb_hash,
        )
    )
    print(f"(answered by {url})")
    return 0
