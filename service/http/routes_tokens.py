"""The tokens in force (admin): who may call, never their secrets or hashes."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from slipkb.service.access import TokensFileError
from slipkb.service.http.deps import RuntimeDep
from slipkb.service.http.problems import ProblemError, field_error
from slipkb.service.http.views import TokenList, TokensReloaded

router = APIRouter(prefix="/v1/tokens", tags=["tokens"])


def _registry(runtime: RuntimeDep) -> Any:
    if runtime.tokens is None:
        raise ProblemError(
            409, "no-tokens", "No tokens configured",
            "the service runs without tokens (loopback only, everyone local may do "
            "everything); start it with --tokens FILE (SLIPKB_TOKENS_FILE), or with --store URL "
            "--tokens-in-store",
        )
    return runtime.tokens


# A token without its own rate has no "rate" key (exclude_unset keeps it absent).
@router.get("", summary="The tokens in force: id, subject, roles, robots, created (no hashes)",
            operation_id="listTokens", response_model=TokenList, response_model_exclude_unset=True)
async def list_tokens(runtime: RuntimeDep) -> dict[str, Any]:
    registry = _registry(runtime)
    return {"tokens": [r.public() for r in registry.records], "problem": registry.problem}


@router.post(
    "/reload",
    summary="Read the tokens again now (a file is also re-read within a second of a change, "
    "the shared store's on the news of one)",
    responses={422: {"description": "the file does not read; the tokens in force stay"}},
    operation_id="reloadTokens",
)
async def reload_tokens(runtime: RuntimeDep) -> TokensReloaded:
    registry = _registry(runtime)
    try:
        records = registry.reload()
    except TokensFileError as exc:
        raise ProblemError(
            422, "invalid-tokens-file", "Invalid tokens file",
            f"{exc}; the tokens in force stay as they were",
            [field_error(exc.where or "file", str(exc))],
        ) from exc
    return TokensReloaded(tokens=len(records))
