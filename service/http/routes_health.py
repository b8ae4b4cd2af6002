"""Liveness and readiness."""

from __future__ import annotations

import asyncio
from collections import Counter

from fastapi import APIRouter
from slipkb.service.http.deps import HubDep, RuntimeDep
from slipkb.service.http.views import Health, Readiness, ReplicaInfo, ReplicaList
from slipkb.service.replicas.bus import live_replicas

router = APIRouter(prefix="/v1", tags=["health"])


@router.get("/health", summary="Liveness: the process answers", operation_id="getHealth")
async def health() -> Health:
    return Health(status="ok")


@router.get(
    "/ready",
    summary="Readiness: the knowledge base is loaded and compiled",
    responses={503: {"description": "starting or shutting down"}},
    operation_id="getReadiness",
)
async def ready(hub: HubDep, runtime: RuntimeDep) -> Readiness:
    # Public (load balancers probe it without a token): no paths of the machine in it.
    replica = runtime.replica
    return Readiness(
        replica=replica.name if replica is not None else None,
        store=None if replica is None else "ok" if replica.available else "unavailable",
        status="ready",
        kb_hash=hub.snapshot.kb_hash,
        kb_revision=hub.snapshot.kb_revision,
        strategy=hub.strategy,
        strategies=sorted(hub.snapshot.strategies),
        robots=hub.robot_count(),
    )


@router.get(
    "/replicas",
    summary="The replicas sharing this service's store, and which are alive",
    responses={503: {"description": "the shared store cannot be reached"}},
    operation_id="listReplicas",
)
async def replicas(hub: HubDep, runtime: RuntimeDep) -> ReplicaList:
    replica = runtime.replica
    if replica is None:
        return ReplicaList(replica=None, replicas=[])
    rows = await asyncio.to_thread(live_replicas, replica.url)
    held = Counter(r.worker_replica for r in hub.robots() if r.worker_replica is not None)
    return ReplicaList(replica=replica.name, replicas=[
        ReplicaInfo.model_validate({**row, "workers": held.get(str(row["replica"]), 0)})
        for row in rows
    ])
