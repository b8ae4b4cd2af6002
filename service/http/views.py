"""What the service answers, as pydantic models: the one source of the answers' shapes.

Each route declares its model (``response_model``, or, where a route builds its ``Response``
itself, :func:`dump` and ``responses={200: {"model": ...}}``), so the answer is validated and
serialised through the model and the OpenAPI document's schema is the model's: a field added
to an answer and not here is dropped (and a test sees it), one of the wrong type is a 500,
never a silent change of the contract. Fields that may be null are typed ``X | None``; fields
that may be absent have a default and are left out of the answer when not set
(``response_model_exclude_unset``).

The fields are those of the domain's ``to_json`` (``RobotState``, ``Decision``, ``Outcome``,
``Revision``, ...): those stay the domain's (the fleet and the editor must not know FastAPI);
these models say what they are to a client in any language.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from slipkb.ontology.model import ComponentKind, PortDirection, SlipKind
from slipkb.ontology.protocol import ActiveState, CommandInfo, MotionSource

#: A parameter of a detector or controller (``ontology.model.ParameterValue``): a number, a
#: flag, a word, or a list (of numbers, or of lists of numbers).
ParameterValue = int | float | bool | str | list[float] | list[list[float]]
#: A figure that is an integer for some strategies (a rank) and a real for others (a cost).
Score = int | float


class View(BaseModel):
    # Answers are built by the service: a field it does not know is a bug, not a client's.
    model_config = ConfigDict(extra="forbid")


def dump(model: type[View], answer: Any) -> Any:
    """``answer`` validated by ``model`` and as JSON would carry it (for a route that builds
    its own ``Response``)."""
    return model.model_validate(answer).model_dump(mode="json", by_alias=True,
                                                   exclude_unset=True)


# --- health -----------------------------------------------------------------------------------


class Health(View):
    status: Literal["ok"]


class Readiness(View):
    status: Literal["ready"]
    kb_hash: str = Field(description="content hash of the served knowledge base")
    kb_revision: int | None = Field(description="its revision (null: no history)")
    strategy: str = Field(description="the current selection strategy")
    strategies: list[str]
    robots: int = Field(description="registered robots")
    replica: str | None = Field(
        default=None, description="this replica's name (null: one service, no shared store)")
    store: Literal["ok", "unavailable"] | None = Field(
        default=None, description="whether the shared store answers (null: no shared store); "
        "while it is unavailable writes get 503, reads and pushes go on")


class ReplicaInfo(View):
    replica: str
    url: str | None
    pid: int
    started: float = Field(description="Unix time it started")
    seen_seconds_ago: float
    alive: bool = Field(description="seen within the last 5 s")
    workers: int = Field(description="robots whose worker it holds, as the shared store says")


class ReplicaList(View):
    replica: str | None = Field(description="the replica that answered (null: no replicas)")
    replicas: list[ReplicaInfo]


# --- the knowledge base -----------------------------------------------------------------------


class MotionContext(View):
    name: str
    label: str


class MotionContextList(View):
    motion_contexts: list[MotionContext]


class TaskContext(View):
    name: str
    label: str
    miss_cost: int = Field(description="the cost of a missed slip")
    false_alarm_cost: int = Field(description="the cost of a false alarm")


class TaskContextList(View):
    task_contexts: list[TaskContext]


class Ranking(View):
    """How well a component suits a context (rank 1 is best), with the counts it came from."""

    context: str
    rank: int
    false_positives: int | None
    negative_trials: int | None
    true_positives: int | None
    positive_trials: int | None
    source: str


class Port(View):
    name: str
    direction: PortDirection
    data_type: str


class Component(View):
    name: str
    kind: ComponentKind | None = Field(description="null: not declared in the ontology")
    ports: list[Port]


class Connection(View):
    source: str
    source_port: str
    target: str
    target_port: str


class OutputPort(View):
    component: str
    port: str


class Detector(View):
    name: str
    label: str
    sensors: list[str]
    output_type: str
    output: OutputPort
    parameters: dict[str, ParameterValue]
    components: list[Component]
    connections: list[Connection]
    rankings: list[Ranking]


class DetectorList(View):
    detectors: list[Detector]


class InputPort(View):
    port: str
    data_type: str


class Controller(View):
    name: str
    label: str
    input: InputPort
    parameters: dict[str, ParameterValue]
    rankings: list[Ranking]


class ControllerList(View):
    controllers: list[Controller]


class StrategyList(View):
    strategies: list[str]
    current: str
    default: str
    kb_hash: str


class Candidate(View):
    kind: Literal["detector", "controller"]
    name: str
    score: Score | None = Field(description="the strategy's figure: a rank, an expected cost")
    selected: bool
    reason: str = Field(description="why a loser lost (empty for the winner)")


class Explanation(View):
    summary: str
    candidates: list[Candidate]


class Decision(View):
    """What to run in one context (``ontology.model.Decision.to_json``)."""

    motion: str
    task: str
    sensors: list[str]
    detector: str | None = Field(description="null: no detector fits")
    controller: str | None = Field(description="null: no controller fits")
    strategy: str
    kb_hash: str
    explanation: Explanation


class DecideAnswer(Decision):
    kb_revision: int | None = Field(description="revision of the knowledge base (null: none)")


class Reloaded(View):
    kb_hash: str
    previous_kb_hash: str
    kb_revision: int | None
    changed: list[str] = Field(description="robots whose decision changed")


class StrategySet(View):
    strategy: str
    previous: str
    changed: list[str] = Field(description="robots whose decision changed")


# --- robots -----------------------------------------------------------------------------------


class SlipEvent(View):
    """A robot's last slip event as published, with ``received`` (the service's Unix time)."""

    type: Literal["slip"]
    detector: str
    kind: SlipKind
    value: float
    t: float
    across_gap: bool
    gap_seconds: float
    gap_frames: int
    received: float


class RobotState(View):
    """One robot (``service.fleet.robots.RobotState.to_json``)."""

    robot: str
    registered: float | None = Field(description="Unix time of registration (null: not yet)")
    task: str | None
    motion: str | None
    confidence: float | None
    motion_source: MotionSource | None
    motion_note: str | None
    command: CommandInfo | None
    sensors: list[str] | None = Field(description="null until its worker said hello")
    sensor_health: dict[str, str] = Field(description="sensor -> why it is not healthy")
    strategy: str
    kb_revision: int | None
    decision_seq: int
    decision: Decision | None
    acknowledged: ActiveState | None
    worker_connected: bool
    worker_replica: str | None = Field(
        default=None,
        description="which replica (slipkb serve --store ... --replica NAME) holds the robot's "
        "worker; null: no worker, or a service without replicas")
    last_slip: SlipEvent | None


class RobotPage(View):
    robots: list[RobotState]
    next: str | None = Field(description="the `after` of the next page; null on the last")


# --- access -----------------------------------------------------------------------------------


class TokenInfo(View):
    id: str
    subject: str
    roles: list[str]
    robots: list[str] | None = Field(description="null: every robot")
    created: str
    rate: float | None = Field(default=None, description="its own request rate (absent: the "
                               "service's)")


class TokenList(View):
    tokens: list[TokenInfo]
    problem: str | None = Field(description="why the file last failed to read (null: it read)")


class TokensReloaded(View):
    tokens: int = Field(description="tokens in force")


# --- the knowledge base's history -------------------------------------------------------------


class KbProblem(View):
    """A problem the gate found, located."""

    check: str
    message: str
    file: str | None
    line: int | None
    subject: str | None
    location: str


class Revision(View):
    kb_revision: int
    kb_hash: str
    time: str = Field(description="ISO 8601, UTC")
    author: str
    message: str
    files: list[str]
    commit: str


class KbFile(View):
    path: str
    size: int
    sha256: str


class DiskState(View):
    status: Literal["clean", "rejected"]
    files: list[str]
    problems: list[KbProblem]


class KnowledgeBase(View):
    kb_revision: int
    kb_hash: str
    strategy: str
    revision: Revision
    files: list[KbFile]
    disk: DiskState


class Choice(View):
    detector: str | None
    controller: str | None


class DecisionChange(View):
    motion: str
    task: str
    sensors: list[str]
    before: Choice | None = Field(description="null: the context did not exist")
    after: Choice | None = Field(description="null: the context no longer exists")


class DecisionDiff(View):
    strategy: str
    scope: Literal["all", "asked"]
    compared: int
    changed: list[DecisionChange]


class RobotChange(View):
    robot: str
    before: Choice | None
    after: Choice | None
    pushed: bool
    worker_connected: bool


class Cases(View):
    passed: int
    failed: list[KbProblem]


class Impact(View):
    files: list[str]
    decisions: DecisionDiff | None
    parameters: list[str]
    robots: list[RobotChange]
    cases: Cases


class RevisionRef(View):
    kb_revision: int
    kb_hash: str


class ChangeOutcome(View):
    applied: bool
    dry_run: bool
    kb_revision: int
    kb_hash: str
    previous: RevisionRef
    revision: Revision
    impact: Impact
    pushed: list[str]


class RevisionList(View):
    kb_revision: int
    revisions: list[Revision]
    next_before: int | None


class FileChange(View):
    path: str
    status: Literal["added", "removed", "modified"]
    diff: str


class HashChange(View):
    model_config = ConfigDict(populate_by_name=True)

    from_: str = Field(alias="from")
    to: str


class RevisionDiff(View):
    """Two revisions compared; against revision 0 (the empty knowledge base) only the files."""

    model_config = ConfigDict(populate_by_name=True)

    from_: int | None = Field(default=None, alias="from", description="absent against 0")
    to: int | None = Field(default=None, description="absent against revision 0")
    files: list[FileChange]
    decisions: DecisionDiff | None
    kb_hash: HashChange | None = Field(default=None, description="absent against revision 0")


class RevisionDetail(Revision):
    diff: RevisionDiff
