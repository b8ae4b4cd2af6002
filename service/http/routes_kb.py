"""The knowledge base: contexts, detectors, controllers, strategies, what-if decisions."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any

from fastapi import APIRouter, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationError
from slipkb.ontology.errors import KnowledgeBaseError, UnknownNameError, UnknownNamesError
from slipkb.ontology.model import Decider, KnowledgeBase, Ranking
from slipkb.ontology.protocol import (
    MAX_NAME_LENGTH,
    MAX_SENSORS,
    MAX_STRATEGY_LENGTH,
    NAME_PATTERN,
    STRATEGY_PATTERN,
)
from slipkb.service.fleet.hub import Hub
from slipkb.service.http.deps import DECIDE_CACHE_SIZE, HubDep, Runtime, RuntimeDep
from slipkb.service.http.problems import ProblemError, unknown_name, unknown_names
from slipkb.service.http.views import (
    ControllerList,
    DecideAnswer,
    DetectorList,
    MotionContextList,
    Reloaded,
    StrategyList,
    StrategySet,
    TaskContextList,
    dump,
)

router = APIRouter(prefix="/v1", tags=["knowledge base"])

_DECIDE_EXAMPLE: dict[str, Any] = {"motion": "move_base", "task": "carry"}


class DecideRequest(BaseModel):
    """A what-if question: what would the robot run in this context?"""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                _DECIDE_EXAMPLE,
                {"motion": "grasp", "task": "pick", "sensors": ["tactile_sensor"]},
                {"motion": "hold", "task": "hand_over", "strategy": "expected_cost"},
            ]
        },
    )

    # The names' patterns; the OpenAPI document lists the served knowledge base's own names.
    motion: str = Field(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                        description="motion context")
    task: str = Field(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH,
                      description="task context")
    sensors: (
        list[Annotated[str, StringConstraints(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH)]]
        | None
    ) = Field(
        default=None, max_length=MAX_SENSORS,
        description="available sensors; null = all of the robot's",
    )
    strategy: str | None = Field(
        default=None, pattern=STRATEGY_PATTERN, max_length=MAX_STRATEGY_LENGTH,
        description="strategy; null = the service's current one",
    )


class StrategyRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"strategy": "expected_cost"}]}
    )

    strategy: str = Field(pattern=STRATEGY_PATTERN, max_length=MAX_STRATEGY_LENGTH,
                          description="ranked, expected_cost, fixed:force_slip_detector, ...")


def _rankings(rankings: tuple[Ranking, ...], subject: str) -> list[dict[str, Any]]:
    return [
        r.to_json()
        for r in sorted(rankings, key=lambda r: (r.context, r.rank))
        if r.subject == subject
    ]


def _detectors(kb: KnowledgeBase) -> list[dict[str, Any]]:
    components = {c.name: c for c in kb.components}
    out = []
    for d in kb.detectors:
        out.append(
            {
                "name": d.name,
                "label": d.label,
                "sensors": sorted(d.sensors),
                "output_type": d.output_type,
                "output": {"component": d.output_component, "port": d.output_port},
                "parameters": dict(d.parameters),
                "components": [
                    {
                        "name": name,
                        "kind": components[name].kind if name in components else None,
                        "ports": [
                            {"name": p.name, "direction": p.direction, "data_type": p.data_type}
                            for p in (components[name].ports if name in components else ())
                        ],
                    }
                    for name in d.components
                ],
                "connections": [
                    {
                        "source": c.source,
                        "source_port": c.source_port,
                        "target": c.target,
                        "target_port": c.target_port,
                    }
                    for c in d.connections
                ],
                "rankings": _rankings(kb.detector_rankings, d.name),
            }
        )
    return out


@router.get("/motion-contexts", summary="Motion contexts (grounded from joint velocities)",
            operation_id="listMotionContexts", response_model=MotionContextList)
async def motion_contexts(hub: HubDep) -> dict[str, Any]:
    kb = hub.snapshot.kb
    return {"motion_contexts": [{"name": m.name, "label": m.label} for m in kb.motion_contexts]}


@router.get("/task-contexts", summary="Task contexts (set by the planner), with their costs",
            operation_id="listTaskContexts", response_model=TaskContextList)
async def task_contexts(hub: HubDep) -> dict[str, Any]:
    kb = hub.snapshot.kb
    return {
        "task_contexts": [
            {
                "name": t.name,
                "label": t.label,
                "miss_cost": t.miss_cost,
                "false_alarm_cost": t.false_alarm_cost,
            }
            for t in kb.task_contexts
        ]
    }


@router.get("/detectors", summary="Slip detectors: graphs, ports, parameters, rankings",
            operation_id="listDetectors", response_model=DetectorList)
async def detectors(hub: HubDep) -> dict[str, Any]:
    return {"detectors": _detectors(hub.snapshot.kb)}


@router.get("/controllers", summary="Grasp controllers: input port type, parameters, rankings",
            operation_id="listControllers", response_model=ControllerList)
async def controllers(hub: HubDep) -> dict[str, Any]:
    kb = hub.snapshot.kb
    return {
        "controllers": [
            {
                "name": c.name,
                "label": c.label,
                "input": {"port": c.input_port, "data_type": c.input_type},
                "parameters": dict(c.parameters),
                "rankings": _rankings(kb.controller_rankings, c.name),
            }
            for c in kb.controllers
        ]
    }


@router.get("/strategies", summary="Selection strategies, the current and the default one",
            operation_id="listStrategies", response_model=StrategyList)
async def strategies(hub: HubDep) -> dict[str, Any]:
    snap = hub.snapshot
    return {
        "strategies": sorted(snap.strategies),
        "current": hub.strategy,
        "default": snap.default_strategy,
        "kb_hash": snap.kb_hash,
    }


_DECIDE_BODY = {
    "required": True,
    "content": {
        "application/json": {
            "schema": {"$ref": "#/components/schemas/DecideRequest"},
            "examples": {
                "carry while the base moves": {"value": _DECIDE_EXAMPLE},
                "tactile only": {
                    "value": {"motion": "grasp", "task": "pick", "sensors": ["tactile_sensor"]}
                },
                "another strategy": {
                    "value": {"motion": "hold", "task": "hand_over", "strategy": "expected_cost"}
                },
            },
        }
    },
}


@router.post(
    "/decide",
    summary="What would the robot run in this context? (a table lookup)",
    response_class=Response,
    operation_id="decide",
    openapi_extra={"requestBody": _DECIDE_BODY},
    responses={
        200: {"description": "the decision with its explanation", "model": DecideAnswer},
        400: {"description": "malformed JSON"},
        422: {"description": "unknown name (lists the valid ones) or wrong type"},
        503: {"description": "the knowledge base is not loaded yet"},
    },
)
async def decide(request: Request) -> Response:
    # The hot path of a planner's what-if queries, kept lean on purpose: no dependency
    # injection, and the answer for a body seen before is one dict lookup on its bytes.
    runtime: Runtime = request.app.state.runtime
    hub = runtime.hub
    if hub is None or hub.closed:
        raise ProblemError(503, "not-ready", "Not ready", "the knowledge base is not loaded")
    body = await request.body()
    cache = runtime.decide_cache
    snapshot = hub.snapshot
    key = (body, hub.strategy, snapshot.kb_hash, snapshot.kb_revision)
    answer = cache.get(key)
    if answer is None:
        answer = _answer(hub, cache, body)
        if len(cache) >= DECIDE_CACHE_SIZE:
            cache.clear()
        cache[key] = answer
    runtime.metrics.queries.value += 1
    return Response(answer, media_type="application/json")


def _answer(hub: Hub, cache: dict[tuple[object, ...], bytes], body: bytes) -> bytes:
    """Parse and answer a body not seen before (via the cache of parsed questions)."""
    try:
        question = DecideRequest.model_validate_json(body)
    except ValidationError as exc:
        raise RequestValidationError(
            [{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]
        ) from exc
    strategy = question.strategy or hub.strategy
    sensors = tuple(question.sensors) if question.sensors is not None else None
    snapshot = hub.snapshot
    key = (question.motion, question.task, sensors, strategy, snapshot.kb_hash,
           snapshot.kb_revision)
    answer = cache.get(key)
    if answer is None:
        answer = _compute(snapshot, question.motion, question.task, sensors, strategy)
        cache[key] = answer
    return answer


def _compute(
    snapshot: Decider, motion: str, task: str, sensors: tuple[str, ...] | None, strategy: str
) -> bytes:
    try:
        decision = snapshot.decide(motion, task, sensors, strategy)
    except UnknownNamesError as exc:  # the snapshot's one check: every bad field at once
        raise unknown_names(exc) from exc
    except UnknownNameError as exc:
        raise unknown_name(exc, field="strategy") from exc
    # Through the model once per question (the bytes are cached): the answer is what the
    # document's DecideAnswer says.
    answer = dump(DecideAnswer, {**decision.to_json(), "kb_revision": snapshot.kb_revision})
    return json.dumps(answer, separators=(",", ":")).encode()


@router.post(
    "/kb/reload",
    summary="Load the knowledge base again (after edits) and swap it in as a whole",
    responses={
        422: {"description": "the edited knowledge base has problems; the old one stays live"}
    },
    operation_id="reloadKnowledgeBase",
    response_model=Reloaded,
)
async def reload_kb(hub: HubDep, runtime: RuntimeDep) -> dict[str, Any]:
    previous = hub.snapshot.kb_hash
    editor = runtime.editor
    if editor is not None:
        # A directory with a history: hand edits become a revision through the gate.
        outcome = await editor.pick_up_disk_edits()
        if editor.disk.files:
            raise KnowledgeBaseError(editor.disk.problems)
        changed = list(outcome.pushed) if outcome is not None else []
        return {"kb_hash": hub.snapshot.kb_hash, "previous_kb_hash": previous,
                "kb_revision": hub.snapshot.kb_revision, "changed": changed}
    loader = runtime.loader
    assert loader is not None  # set by create_app
    questions, strategy = hub.questions(), hub.strategy
    reloader = runtime.reloader

    def load() -> Decider:
        if reloader is not None:
            # Checked (and the robots' questions answered) in the sandbox first: a bomb
            # is refused within its budget and this process's memory does not grow.
            return reloader.load(runtime.settings.kb_dir, questions, strategy)
        snapshot = loader(runtime.settings.kb_dir)
        # The robots' current scenarios answered now (and the strategy checked), so that
        # switching every robot to the new knowledge base is lookups.
        snapshot.prepare(questions, strategy)
        return snapshot

    # Loading checks everything (rdflib, pySHACL, clingo): off the event loop, so pushes go on.
    snapshot = await asyncio.to_thread(load)
    try:
        changed = hub.swap_snapshot(snapshot)
    except UnknownNameError as exc:
        raise unknown_name(exc) from exc
    runtime.decide_cache.clear()
    return {"kb_hash": snapshot.kb_hash, "previous_kb_hash": previous,
            "kb_revision": snapshot.kb_revision, "changed": changed}


@router.put(
    "/strategy",
    summary="Swap the selection strategy at run time (robots whose decision changes get a push)",
    responses={422: {"description": "unknown strategy (lists the valid ones)"}},
    operation_id="setStrategy",
    response_model=StrategySet,
)
async def set_strategy(body: StrategyRequest, hub: HubDep, runtime: RuntimeDep) -> dict[str, Any]:
    previous = hub.strategy
    try:
        # A strategy not used before is checked (and the robots' scenarios answered) off the
        # event loop; a failing one is refused with its problems and nothing changes.
        await asyncio.to_thread(hub.snapshot.prepare, hub.questions(), body.strategy)
        changed = hub.set_strategy(body.strategy)
    except UnknownNameError as exc:
        raise unknown_name(exc, field="strategy") from exc
    if runtime.shared_strategy is not None:
        # Committed for the fleet (the other replicas swap on its news) before it is answered.
        await asyncio.to_thread(runtime.shared_strategy.set, hub.strategy)
    return {"strategy": hub.strategy, "previous": previous, "changed": changed}
