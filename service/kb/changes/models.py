"""The structured edits of a knowledge base, as pydantic models (the wire form of a change).

Each edit is one JSON object whose ``op`` says which it is (a discriminated union, so an
unknown ``op`` or an unknown field is refused before anything is read)::

    {"op": "set_detector_rank", "detector": "tactile_slip_detector", "motion": "move_base",
     "rank": 1, "false_positives": 1, "negative_trials": 60, "source": "bench run 2027-01-04"}
    {"op": "remove_detector_rank", "detector": "force_slip_detector", "motion": "move_arm"}
    {"op": "set_controller_rank", "controller": "tighten_on_slip_controller", "task": "place",
     "rank": 1}
    {"op": "remove_controller_rank", "controller": "tighten_on_slip_controller", "task": "place"}
    {"op": "set_parameter", "component": "force_slip_detector", "name": "threshold",
     "value": 2.0}
    {"op": "add_motion_prototype", "motion": "move_base", "name": "move_base_sideways",
     "label": "the base drives sideways", "values": {"base_y": 0.2}}
    {"op": "remove_motion_prototype", "motion": "move_base", "name": "move_base_turn"}
    {"op": "add_task_context", "name": "wipe", "label": "wipe", "miss_cost": 4,
     "false_alarm_cost": 2}
    {"op": "add_case", "name": "grasp_wipe_picks_force", "motion": "grasp", "task": "wipe",
     "detector": "force_slip_detector", "controller": "tighten_on_slip_controller"}

Names are identifiers (what the ASP facts and the IRIs' local names can be). Numbers are
strict: ``true`` is not a count and ``"5"`` is not a rank.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints
from slipkb.ontology.protocol import (
    MAX_NAME_LENGTH,
    MAX_STRATEGY_LENGTH,
    NAME_PATTERN,
    STRATEGY_PATTERN,
)

#: A name of the knowledge base: an identifier, as the IRIs' local names and ASP constants are
#: (the wire's one pattern of names, ``protocol.py``).
Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN, max_length=MAX_NAME_LENGTH)]
#: ``ranked``, ``expected_cost``, ``fixed:force_slip_detector``, ... (the engine knows which).
StrategySpec = Annotated[
    str, StringConstraints(pattern=STRATEGY_PATTERN, max_length=MAX_STRATEGY_LENGTH)
]
Text = Annotated[str, StringConstraints(min_length=1, max_length=2000)]
Label = Annotated[str, StringConstraints(max_length=200)]
# Bounded so that the ASP programs' integer arithmetic (ranks, per-mille rates, costs) cannot
# overflow; far beyond any real trial count.
Count = Annotated[int, Field(ge=0, le=1_000_000_000)]
Rank = Annotated[int, Field(ge=1, le=1_000_000)]
Cost = Annotated[int, Field(ge=0, le=1_000_000)]
Number = Annotated[float, Field(allow_inf_nan=False)]
#: What a ``slip:value`` of a parameter holds: a literal, a list of numbers or a matrix.
ParameterValue = (
    bool
    | int
    | Number
    | Annotated[str, StringConstraints(max_length=2000)]
    | Annotated[list[Number], Field(max_length=256)]
    | Annotated[list[Annotated[list[Number], Field(max_length=256)]], Field(max_length=256)]
)


class _Op(BaseModel):
    # strict: a JSON true is not a count, "5" not a rank; frozen: an edit is a value.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class _Counts(_Op):
    """The measurements a rank was derived from (``slip:falsePositives`` ...).

    In a ``set_*_rank`` that replaces a ranking, a count left out keeps the ranking's value and
    a count given as ``null`` removes it (JSON merge-patch); a new ranking has the counts given.
    """

    false_positives: Count | None = None
    negative_trials: Count | None = None
    true_positives: Count | None = None
    positive_trials: Count | None = None
    # Given, it replaces everything the ranking said about where it came from (dcterms:source,
    # slip:provenance, slip:measuredOn, dcterms:created): those described the old measurement.
    source: Text | None = None


class SetDetectorRank(_Counts):
    """Create or replace the ranking of ``detector`` for the motion context ``motion``."""

    op: Literal["set_detector_rank"]
    detector: Name
    motion: Name
    rank: Rank


class RemoveDetectorRank(_Op):
    """Remove the ranking of ``detector`` for ``motion`` (it must exist)."""

    op: Literal["remove_detector_rank"]
    detector: Name
    motion: Name


class SetControllerRank(_Counts):
    """Create or replace the ranking of ``controller`` for the task context ``task``."""

    op: Literal["set_controller_rank"]
    controller: Name
    task: Name
    rank: Rank


class RemoveControllerRank(_Op):
    """Remove the ranking of ``controller`` for ``task`` (it must exist)."""

    op: Literal["remove_controller_rank"]
    controller: Name
    task: Name


class SetParameter(_Op):
    """Set an existing parameter of a detector or controller to a value of the same kind.

    The kind is the current value's: a boolean, an integer, a number (an integer given is
    written as a decimal), a string, a list of numbers or a list of lists of numbers.
    """

    op: Literal["set_parameter"]
    component: Name
    name: Name
    value: ParameterValue


class AddMotionPrototype(_Op):
    """A new prototype ``name`` of ``motion``: a typical joint velocity per dimension.

    ``values`` maps a dimension of the conceptual space to its velocity; dimensions left out
    are 0 (the motion monitor's convention, ``motion_space.ttl``).
    """

    op: Literal["add_motion_prototype"]
    motion: Name
    name: Name
    label: Label = ""
    values: Annotated[dict[Name, Number], Field(max_length=1000)] = Field(default_factory=dict)


class RemoveMotionPrototype(_Op):
    """Remove the prototype ``name``, which must be one of ``motion``'s."""

    op: Literal["remove_motion_prototype"]
    motion: Name
    name: Name


class AddTaskContext(_Op):
    """A new task context with the costs of a missed slip and of a false alarm."""

    op: Literal["add_task_context"]
    name: Name
    label: Label = ""
    miss_cost: Cost
    false_alarm_cost: Cost


class AddCase(_Op):
    """A decision case appended to ``rules/cases.toml`` (``"none"``: nothing may be selected).

    ``sensors`` left out means every detector sensor of the robot; ``strategy`` left out means
    the default strategy (``ranked``), as in the cases file.
    """

    op: Literal["add_case"]
    name: Name
    motion: Name
    task: Name
    detector: Name
    controller: Name
    sensors: Annotated[list[Name], Field(max_length=64)] | None = None
    strategy: StrategySpec | None = None


class RemoveCase(_Op):
    """A decision case taken out of ``rules/cases.toml`` (with ``add_case`` in the same list:
    a case changed along with the ranking it pins)."""

    op: Literal["remove_case"]
    name: Name


Change = Annotated[
    SetDetectorRank
    | RemoveDetectorRank
    | SetControllerRank
    | RemoveControllerRank
    | SetParameter
    | AddMotionPrototype
    | RemoveMotionPrototype
    | AddTaskContext
    | AddCase
    | RemoveCase,
    Field(discriminator="op"),
]


class ChangeList(_Op):
    """Edits applied in order, as one change of the knowledge base (1 to 100 of them)."""

    changes: Annotated[list[Change], Field(min_length=1, max_length=100)]
