"""Clients of the slipkb service: the task planner's client and the ``slipkb`` command."""

from slipkb.clients.errors import BadResponse, ClientError, ProblemError, ServiceUnavailable
from slipkb.clients.planner import (
    ActiveState,
    AsyncPlannerClient,
    CandidateResult,
    DecisionResult,
    Event,
    KbReload,
    PlannerClient,
    RobotState,
    Strategies,
    StrategyChange,
)

__all__ = [
    "ActiveState",
    "AsyncPlannerClient",
    "BadResponse",
    "CandidateResult",
    "ClientError",
    "DecisionResult",
    "Event",
    "KbReload",
    "PlannerClient",
    "ProblemError",
    "RobotState",
    "ServiceUnavailable",
    "Strategies",
    "StrategyChange",
]
