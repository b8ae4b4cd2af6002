"""Dependencies of the routes, as ``Annotated`` aliases (``hub: HubDep``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from fastapi import Depends
from slipkb.ontology.model import Decider
from slipkb.service.access import Principal, TokenRegistry
from slipkb.service.editing.editor import KbEditor
from slipkb.service.engine.gate import ProcessGate
from slipkb.service.fleet.hub import Hub
from slipkb.service.http.metrics import Metrics
from slipkb.service.http.problems import ProblemError
from slipkb.service.http.settings import Settings
from slipkb.service.replicas.replica import Replica
from slipkb.service.replicas.strategy import SharedStrategy
from starlette.requests import HTTPConnection

#: Prebuilt ``POST /v1/decide`` answers; bounded because sensor lists come from clients.
DECIDE_CACHE_SIZE = 4096


@dataclass
class Runtime:
    """Everything one app holds: settings, metrics, and (after start-up) the hub."""

    settings: Settings
    metrics: Metrics = field(default_factory=Metrics)
    hub: Hub | None = None
    #: Loads a knowledge base (start-up and ``POST /v1/kb/reload``).
    loader: Callable[[Path | None], Decider] | None = None
    #: Checks and loads it for ``POST /v1/kb/reload`` in the sandbox, when set (read-only).
    reloader: ProcessGate | None = None
    #: The one writer of the served knowledge base (None: the packaged, read-only one).
    editor: KbEditor | None = None
    #: (motion, task, sensors, strategy, kb_hash) -> the JSON bytes of the decision.
    decide_cache: dict[tuple[object, ...], bytes] = field(default_factory=dict)
    #: The tokens in force (None: no tokens configured, every caller is the local principal).
    tokens: TokenRegistry | None = None
    #: This process as one of several replicas sharing a store (None: one process).
    replica: Replica | None = None
    #: The fleet's strategy in the shared store (None: one process).
    shared_strategy: SharedStrategy | None = None


async def get_runtime(conn: HTTPConnection) -> Runtime:
    # async: FastAPI would run a plain def in the thread pool, costly on every request.
    runtime: Runtime = conn.app.state.runtime
    return runtime


async def get_hub(conn: HTTPConnection) -> Hub:
    runtime: Runtime = conn.app.state.runtime
    hub = runtime.hub
    if hub is None or hub.closed:
        raise ProblemError(
            503, "not-ready", "Not ready", "the knowledge base is not loaded (starting or stopping)"
        )
    return hub


async def get_principal(conn: HTTPConnection) -> Principal:
    # Put there by the gate (auth.AccessGate) for every route that is not public.
    principal: Principal = conn.state.principal
    return principal


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
PrincipalDep = Annotated[Principal, Depends(get_principal)]
HubDep = Annotated[Hub, Depends(get_hub)]
