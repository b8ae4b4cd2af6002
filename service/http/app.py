"""The HTTP service: ``create_app(settings)`` builds the FastAPI app.

The knowledge base is loaded, checked and compiled in ``lifespan`` (never at import), and the
hub that holds the robots lives as long as the app. Routes live in one module per resource.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import shutil
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from slipkb.ontology.model import Decider
from slipkb.service.access import RateLimiter, TokenRegistry
from slipkb.service.editing.editor import Gate, History, KbEditor, open_history
from slipkb.service.engine.gate import GATE_MODULES, GateResult, ProcessGate, gate
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.sandbox import Sandbox, SandboxLimits
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.journal import Journal
from slipkb.service.fleet.robot_store import MemoryRobotStore, RobotStore
from slipkb.service.fleet.sqlite_store import open_robot_store
from slipkb.service.http import (
    auth,
    openapi,
    problems,
    routes_asyncapi,
    routes_edits,
    routes_events,
    routes_health,
    routes_kb,
    routes_page,
    routes_robots,
    routes_tokens,
    routes_whoami,
    routes_worker,
)
from slipkb.service.http.deps import Runtime
from slipkb.service.http.settings import Settings
from slipkb.service.http.shared import StoreGuard
from slipkb.service.kb.files import FileLimits
from slipkb.service.kb.revisions import RevisionStore
from slipkb.service.replicas.replica import Replica
from slipkb.service.replicas.stores import SharedStores, default_name, open_shared
from slipkb.service.replicas.token_store import PostgresTokenStore

log = logging.getLogger(__name__)

#: How long a thread may hold the GIL before the event loop gets it (see the lifespan).
GIL_SWITCH_SECONDS = 0.0005

#: Loads a knowledge base from a directory (None: the packaged one) into a Decider.
SnapshotLoader = Callable[[Path | None], Decider]

DESCRIPTION = """\
Selects the in-hand slip detector and grasp controller that fit a robot's motion and task
context (Context-Based Adaptation of In-Hand Slip Detection for Service Robots, §3), and
pushes the decisions to detector workers over `/v1/robots/{robot}/worker` (WebSocket).
Errors are RFC 9457 problem details that name the bad field and list the valid values.
"""


def default_loader(settings: Settings) -> SnapshotLoader:
    """Loads a knowledge base as ``settings`` say: its strategy checked, the engine's budgets."""

    def load(kb_dir: Path | None) -> Decider:
        from slipkb.service.engine.snapshot import load_snapshot

        strategies = [settings.strategy] if settings.strategy else None
        snapshot: Decider = load_snapshot(kb_dir, strategies=strategies, limits=_limits(settings))
        return snapshot

    return load


def default_gate(settings: Settings, *, isolated: bool | None = None) -> Gate:
    """Checks a candidate knowledge base as ``settings`` say (the OWL check where Java is), in
    the sandbox (``settings.gate_process``, or ``isolated``) or in the calling thread."""
    owl = settings.owl_check if settings.owl_check is not None else bool(shutil.which("java"))
    strategies = [settings.strategy] if settings.strategy else None
    limits = _limits(settings)
    if settings.gate_process if isolated is None else isolated:
        return ProcessGate(strategies=strategies, limits=limits, reasoner=owl,
                           sandbox=Sandbox(sandbox_limits(settings), warm=GATE_MODULES,
                                           spare=True))

    def check(kb_dir: Path) -> GateResult:
        return gate(kb_dir, strategies=strategies, limits=limits, reasoner=owl)

    return check


def _limits(settings: Settings) -> EngineLimits:
    return EngineLimits(
        rules_timeout=settings.rules_timeout,
        full_table=settings.full_table,
        cache_size=settings.decision_cache_size,
        files=FileLimits(max_file_bytes=settings.max_file_bytes, max_files=settings.max_kb_files),
    )


def sandbox_limits(settings: Settings) -> SandboxLimits:
    """The budget of one check in the sandbox, as ``settings`` say."""
    return SandboxLimits(
        wall_seconds=settings.sandbox_wall_seconds,
        cpu_seconds=settings.sandbox_cpu_seconds,
        memory_bytes=settings.sandbox_memory_bytes,
    )


def create_app(
    settings: Settings | None = None,
    *,
    loader: SnapshotLoader | None = None,
    history: History | None = None,
    sandboxed_reload: bool | None = None,
) -> FastAPI:
    """Build the service.

    Args:
        settings: how to run (``Settings()`` reads ``SLIPKB_*`` environment variables).
        loader: loads the knowledge base at start-up; default
            ``slipkb.service.engine.snapshot.load_snapshot``. A loader given serves the
            knowledge base without history (read-only, reloaded by ``POST /v1/kb/reload``).
        history: the history of ``settings.kb_dir`` opened already, with the snapshot of
            its newest revision (``slipkb serve`` opens it before it binds the port); without
            it, a ``kb_dir`` with ``kb_history`` is opened at start-up.
        sandboxed_reload: check ``POST /v1/kb/reload``'s files in the sandbox before loading
            them (read-only, with ``gate_process``); default: when no ``loader`` is given.
    """
    settings = settings or Settings()
    load = loader or default_loader(settings)
    runtime = Runtime(settings=settings, loader=load)
    if settings.tokens_file is not None:
        # Read now: a missing or malformed file stops the build with where it is bad.
        runtime.tokens = TokenRegistry(settings.tokens_file)
    elif settings.tokens_in_store and settings.store is not None:
        # Read now too; the replica's listener reloads them on every "tokens" news.
        runtime.tokens = TokenRegistry(PostgresTokenStore(
            settings.store, settings.replica or default_name(settings.port)))

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store: RevisionStore | None = None
        snapshot: Decider
        shared: SharedStores | None = None
        if settings.store is not None:
            # Replicas: the robots, the revisions and the strategy are the shared store's.
            shared = await asyncio.to_thread(
                open_shared, settings.store, settings.replica or default_name(settings.port),
                settings.kb_dir, default_gate(settings, isolated=False),
                _limits(settings),
            )
            store, snapshot = shared.revisions, shared.snapshot
        elif history is not None:
            store, snapshot = history
        elif settings.kb_dir is not None and settings.kb_history and loader is None:
            # At start-up nothing is served yet: the check runs here, no child needed.
            store, snapshot = open_history(
                settings.kb_dir, default_gate(settings, isolated=False)
            )
        else:
            snapshot = load(settings.kb_dir)
        state_file = settings.state_file
        robot_store: RobotStore = (
            shared.robots if shared is not None
            else MemoryRobotStore() if state_file is None else open_robot_store(state_file)
        )
        # On disk, a commit waits for fsync: in a writer thread, never on the event loop.
        journal = Journal(robot_store, thread=shared is not None or state_file is not None)
        strategy = settings.strategy
        if shared is not None:
            # The fleet has one strategy: the first replica's, or what one swapped it to.
            strategy = await asyncio.to_thread(
                shared.strategy.set, strategy or snapshot.default_strategy, only_if_unset=True)
            runtime.shared_strategy = shared.strategy
        runtime.hub = Hub(
            snapshot,
            strategy=strategy,
            event_queue_size=settings.event_queue_size,
            max_subscribers=settings.max_event_streams,
            journal=journal,
            max_robots=settings.max_robots,
            replica=shared.replica if shared is not None else None,
        )
        skipped = runtime.hub.restore(robot_store.load())
        if skipped:
            log.warning("robots whose task no longer exists (kept without one): %s",
                        ", ".join(skipped))
        watching = None
        gate = None
        if store is None and settings.gate_process and (
            loader is None if sandboxed_reload is None else sandboxed_reload
        ):
            # Read-only: POST /v1/kb/reload checks the files in the sandbox before this
            # process loads them (from the disk cache the child leaves them in).
            gate = default_gate(settings)
            if isinstance(gate, ProcessGate):
                gate.sandbox.start()  # warm before the first reload comes
                runtime.reloader = gate
        if shared is not None:
            runtime.replica = Replica(
                shared.replica, shared.url, runtime.hub, asyncio.get_running_loop(),
                robots=shared.robots, revisions=shared.revisions,
                load_revision=shared.load_revision, strategy=shared.strategy,
                tokens=runtime.tokens,
            )
            runtime.replica.start()
        if store is not None:
            gate = default_gate(settings)
            if isinstance(gate, ProcessGate):
                gate.sandbox.start()  # warm before the first edit comes
            runtime.editor = KbEditor(store, runtime.hub, gate)
            # Files edited by hand while the service was stopped go through the gate now.
            await runtime.editor.pick_up_disk_edits()
            if settings.watch:
                watching = asyncio.create_task(runtime.editor.watch(settings.watch_seconds))
        # What start-up built lives as long as the service: keep the collector from walking it
        # again and again (a full collection would stall every push for milliseconds).
        gc.collect()
        gc.freeze()
        # An edit's work in this process (and all of its gate with gate_process=false) is
        # CPU-bound Python in a thread; with the default 5 ms switch interval it keeps a
        # decide waiting for the GIL that long. 0.5 ms bounds the wait (bench/bench_edits.py
        # part 2, the gate in a thread, decide p99 under back-to-back edits: 9.8 -> 1.3 ms).
        switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_SECONDS)
        log.info("knowledge base %s loaded, strategy %s", snapshot.kb_hash, runtime.hub.strategy)
        try:
            yield
        finally:
            if watching is not None:
                watching.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await watching
            if runtime.replica is not None:
                runtime.replica.close()
            runtime.hub.close()
            journal.close()  # what was acknowledged is committed already; this stops the writer
            if isinstance(gate, ProcessGate):
                gate.close()
            if store is not None:
                store.close()
            sys.setswitchinterval(switch)

    app = FastAPI(
        title="slipkb",
        version="0.1.0",
        summary="Context-based selection of slip detectors and grasp controllers",
        description=DESCRIPTION,
        lifespan=lifespan,
        # Every documented route names its operationId (a generated client's method names).
        generate_unique_id_function=openapi.operation_id,
    )
    app.state.runtime = runtime
    runtime.metrics.watch(lambda: runtime.hub)
    problems.install(app)
    app.add_middleware(
        problems.BodySizeLimit,
        max_bytes=settings.max_body_bytes,
        larger={"/v1/kb/files/": settings.max_file_bytes},
    )
    routes = (routes_health, routes_kb, routes_edits, routes_robots, routes_events, routes_worker,
              routes_tokens, routes_whoami, routes_asyncapi)
    for module in routes:
        app.include_router(module.router)
    openapi.install(app, runtime, [module.router for module in routes])
    app.include_router(routes_page.router)

    @app.get("/metrics", include_in_schema=False)
    async def metrics() -> Response:
        return Response(generate_latest(runtime.metrics.registry), media_type=CONTENT_TYPE_LATEST)

    if settings.bench_routes:

        @app.post("/bench/trivial", include_in_schema=False)
        async def trivial() -> dict[str, bool]:
            # The baseline of bench/bench_service.py: the framework's floor on this server.
            return {"ok": True}

        @app.websocket("/bench/echo")
        async def echo(websocket: WebSocket) -> None:
            # The baseline of bench/bench_push.py: a bare WebSocket round trip on this server.
            await websocket.accept()
            with contextlib.suppress(WebSocketDisconnect):
                while True:
                    await websocket.send_text(await websocket.receive_text())

    # Writes wait for the shared store; while it is away they get a 503 before anything moves.
    app.add_middleware(StoreGuard, available=lambda: (
        runtime.replica.available if runtime.replica is not None else None))
    # Last, so that it sees every route (and refuses to build if one has no rule); in front
    # of the body limit, so a stranger's body is never read.
    auth.install(app, tokens=runtime.tokens, limiter=RateLimiter(settings.rate_limit,
                 settings.rate_burst), allowed_origins=frozenset(settings.allowed_origins),
                 allowed_hosts=(frozenset(h.lower() for h in settings.allowed_hosts)
                                if settings.allowed_hosts is not None else None),
                 anonymous_read=settings.anonymous_read)
    if settings.allowed_origins:
        # Outermost: a browser's preflight is answered before the gate asks for a token.
        app.add_middleware(
            CORSMiddleware, allow_origins=list(settings.allowed_origins),
            allow_methods=["GET", "POST", "PUT", "DELETE"],
            allow_headers=["Authorization", "Content-Type", "If-Match", "X-Slipkb-Author"],
            expose_headers=["ETag", "Retry-After"],
        )
    return app
