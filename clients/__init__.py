"""Clients of the slipkb service: the task planner's client and the ``slipkb`` command.

The public names are imported when first used (PEP 562): the planner client brings httpx
(about 0.1 s), and the ``slipkb`` command, which imports this package first, needs it only for
the verbs that talk to a service. ``from slipkb.clients import PlannerClient`` works as before;
type checkers and IDEs read the names from the ``TYPE_CHECKING`` block.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from slipkb.clients.errors import (
        AccessDenied,
        BadResponse,
        ChangeConflict,
        ChangeRejected,
        ClientError,
        ProblemError,
        ServiceUnavailable,
    )
    from slipkb.clients.planner import (
        ActiveState,
        AsyncPlannerClient,
        CandidateResult,
        DecisionChangeResult,
        DecisionResult,
        EditOutcome,
        Event,
        FileDiff,
        Impact,
        KbDiff,
        KbFile,
        KbReload,
        KbRevision,
        KbState,
        LocatedProblem,
        PlannerClient,
        RevisionPage,
        RobotChangeResult,
        RobotPage,
        RobotState,
        Strategies,
        StrategyChange,
    )

__all__ = [
    "AccessDenied",
    "ActiveState",
    "AsyncPlannerClient",
    "BadResponse",
    "CandidateResult",
    "ChangeConflict",
    "ChangeRejected",
    "ClientError",
    "DecisionChangeResult",
    "DecisionResult",
    "EditOutcome",
    "Event",
    "FileDiff",
    "Impact",
    "KbDiff",
    "KbFile",
    "KbReload",
    "KbRevision",
    "KbState",
    "LocatedProblem",
    "PlannerClient",
    "ProblemError",
    "RevisionPage",
    "RobotChangeResult",
    "RobotPage",
    "RobotState",
    "ServiceUnavailable",
    "Strategies",
    "StrategyChange",
]

# The module of this package that defines each public name, as the TYPE_CHECKING block says.
_HOMES = {
    "AccessDenied": "errors",
    "ActiveState": "planner",
    "AsyncPlannerClient": "planner",
    "BadResponse": "errors",
    "CandidateResult": "planner",
    "ChangeConflict": "errors",
    "ChangeRejected": "errors",
    "ClientError": "errors",
    "DecisionChangeResult": "planner",
    "DecisionResult": "planner",
    "EditOutcome": "planner",
    "Event": "planner",
    "FileDiff": "planner",
    "Impact": "planner",
    "KbDiff": "planner",
    "KbFile": "planner",
    "KbReload": "planner",
    "KbRevision": "planner",
    "KbState": "planner",
    "LocatedProblem": "planner",
    "PlannerClient": "planner",
    "ProblemError": "errors",
    "RevisionPage": "planner",
    "RobotChangeResult": "planner",
    "RobotPage": "planner",
    "RobotState": "planner",
    "ServiceUnavailable": "errors",
    "Strategies": "planner",
    "StrategyChange": "planner",
}


def __getattr__(name: str) -> object:
    """A public name, imported from its module on first use and then kept in this module.

    Raises:
        AttributeError: ``name`` is not a public name (nor an imported submodule); ``from
            slipkb.clients import worker_link`` relies on it to import the submodule.
    """
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value  # the next lookup is an ordinary one
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
