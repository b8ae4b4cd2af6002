"""The knowledge base as plain, immutable Python values.

This is the contract between the parts of slipkb:

* ``service.extract`` reads the Turtle files into a :class:`KnowledgeBase`;
* ``service.facts`` turns a :class:`KnowledgeBase` into clingo facts;
* ``service.compile`` turns the strategy's answer into a :class:`DecisionTable`;
* the HTTP layer, the CLI and the detector workers only read these values;
* :class:`Decider` is what each of them reads a compiled knowledge base through.

Every name here is the local name of the ontology individual (``force_slip_detector``,
``move_base``, ``wrench_sensor``, ...), so one thing has one name in the ontology, the rules,
the code, the API and the CLI. Everything is frozen: a loaded knowledge base is a snapshot that
later live edits replace as a whole, never change in place.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, Literal, Protocol

#: A parameter value as the ontology states it (``slip:value`` literal or a list of them).
ParameterValue = float | int | str | bool | tuple[float, ...] | tuple[tuple[float, ...], ...]

PortDirection = Literal["in", "out"]
#: A discrete slip event: ``slip_up``/``slip_down`` from a directional detector, ``slip`` from
#: one that cannot tell the direction.
SlipKind = Literal["slip", "slip_up", "slip_down"]
ComponentKind = Literal["sensor", "processing"]


def frozen_mapping(
    items: Mapping[str, ParameterValue] | None = None,
) -> Mapping[str, ParameterValue]:
    """A read-only view of a fresh dict (used for parameter maps inside frozen dataclasses)."""
    return MappingProxyType(dict(items or {}))


@dataclass(frozen=True)
class DataType:
    """A port data type (``wrench``, ``pressure_matrix``, ``signed_slip_signal``, ...).

    ``parents`` are the direct super types (``signed_slip_signal`` is a
    ``continuous_slip_signal`` and a ``directional_slip_signal``). An out port of type A may
    feed an in port of type B when A is B or A specialises B (transitively).
    ``directional`` is true when values of the type carry the direction of the slip.
    """

    name: str
    parents: tuple[str, ...] = ()
    directional: bool = False
    label: str = ""


@dataclass(frozen=True)
class Port:
    name: str
    direction: PortDirection
    data_type: str


@dataclass(frozen=True)
class Component:
    """A node of a perception graph: a sensor (root) or a processing component."""

    name: str
    kind: ComponentKind
    ports: tuple[Port, ...]
    label: str = ""
    #: The registered algorithm a processing component runs (``slip:algorithm``); empty for
    #: sensors.
    algorithm: str = ""

    def port(self, name: str) -> Port | None:
        return next((p for p in self.ports if p.name == name), None)


@dataclass(frozen=True)
class Connection:
    """An edge of a perception graph: ``source.source_port -> target.target_port``."""

    source: str
    source_port: str
    target: str
    target_port: str


@dataclass(frozen=True)
class Pad:
    """One tactile pad of a tactile sensor: a ``rows x cols`` pressure matrix."""

    name: str
    index: int
    rows: int
    cols: int


@dataclass(frozen=True)
class Sensor:
    """A sensor of the robot; as a component it is the root of perception graphs."""

    name: str
    data_type: str
    rate_hz: float
    device: str = ""
    pads: tuple[Pad, ...] = ()
    label: str = ""


@dataclass(frozen=True)
class Ranking:
    """How well a detector suits a motion context, or a controller a task context.

    ``rank`` 1 is best. The counts are the measurements the rank was derived from, where known
    (Tables 1-2 of the paper): ``false_positives`` out of ``negative_trials`` non-slip trials,
    ``true_positives`` out of ``positive_trials`` slip trials. ``source`` says where it came from.
    """

    subject: str
    context: str
    rank: int
    false_positives: int | None = None
    negative_trials: int | None = None
    true_positives: int | None = None
    positive_trials: int | None = None
    source: str = ""

    def to_json(self) -> dict[str, object]:
        """The ranking of one component: its context, rank, counts and source."""
        return {
            "context": self.context,
            "rank": self.rank,
            "false_positives": self.false_positives,
            "negative_trials": self.negative_trials,
            "true_positives": self.true_positives,
            "positive_trials": self.positive_trials,
            "source": self.source,
        }

    @property
    def fp_permille(self) -> int | None:
        if self.false_positives is None or not self.negative_trials:
            return None
        return round(1000 * self.false_positives / self.negative_trials)

    @property
    def tp_permille(self) -> int | None:
        if self.true_positives is None or not self.positive_trials:
            return None
        return round(1000 * self.true_positives / self.positive_trials)


@dataclass(frozen=True)
class Detector:
    """A slip detector: a perception graph whose roots are sensors.

    ``output_type`` is the data type of the graph's final out port; ``sensors`` are its roots.
    ``parameters`` are the detector's parameters as the ontology states them, e.g.
    ``threshold``, ``direction`` (3-vector), ``grasp_rotation`` (3x3, row-major tuples).
    """

    name: str
    components: tuple[str, ...]
    connections: tuple[Connection, ...]
    output_component: str
    output_port: str
    output_type: str
    sensors: frozenset[str]
    parameters: Mapping[str, ParameterValue] = field(default_factory=frozen_mapping)
    label: str = ""


@dataclass(frozen=True)
class Controller:
    """A grasp controller: consumes one slip signal type on its input port."""

    name: str
    input_port: str
    input_type: str
    parameters: Mapping[str, ParameterValue] = field(default_factory=frozen_mapping)
    label: str = ""
    #: The registered controller algorithm it runs (``slip:algorithm``).
    algorithm: str = ""


@dataclass(frozen=True)
class MotionContext:
    """What the robot's body is doing.

    The motion monitor reports it when it has a prototype in the conceptual space;
    ``commanded`` marks one given from outside instead (the planner, or a command), which
    needs no prototype.
    """

    name: str
    label: str = ""
    commanded: bool = False


#: Who sets the motion context when a command announces one (``slip:precedence``).
Precedence = Literal["command", "monitor"]
#: What a contradicted command gives way to (``slip:onContradiction``).
OnContradiction = Literal["monitor", "keep"]


@dataclass(frozen=True)
class MotionArbitration:
    """How an announced (commanded) motion context and the motion monitor's are fused.

    The rule (``docs/motion.md``; :mod:`slipkb.detectors.algorithms.arbiter` applies it):

    * ``precedence = "command"``: a command's context takes effect at once, before the joints
      move, and holds for its expected duration plus ``grace`` seconds (the duration is the
      commander's estimate). ``"monitor"``: commands are recorded but only the monitor sets
      the context (the paper's behaviour).
    * The monitor **confirms** a command when it reports the commanded context. It
      **contradicts** it when it has not confirmed it ``confirm_within`` seconds after the
      command (the motion did not start), or when it reports a motion other than the commanded
      one and other than ``rest`` (the body does something else).
    * On a contradiction ``on_contradiction = "monitor"`` gives the context back to the monitor
      at once; ``"keep"`` keeps the command until it ends and only records the disagreement.
    * When a command ends (its time is up, or it is cancelled) the monitor's context is used.
    """

    precedence: Precedence = "command"
    confirm_within: float = 1.0
    grace: float = 0.5
    on_contradiction: OnContradiction = "monitor"
    #: The context the monitor reports while the commanded motion has not begun or has ended:
    #: not a contradiction within ``confirm_within``.
    rest: str = "hold"
    #: The IRI local name of the individual that said so (``""``: the built-in default).
    name: str = ""


@dataclass(frozen=True)
class TaskContext:
    """A symbolic task context set by the planner.

    ``miss_cost`` and ``false_alarm_cost`` (integers) weigh a missed slip against a false alarm
    in this task for the ``expected_cost`` strategy.
    """

    name: str
    miss_cost: int = 1
    false_alarm_cost: int = 1
    label: str = ""


@dataclass(frozen=True)
class Domain:
    """A domain of the motion monitor's conceptual space: a group of joint-velocity dimensions."""

    name: str
    dimensions: tuple[str, ...]
    weight: float = 1.0


@dataclass(frozen=True)
class Prototype:
    """A typical point of a concept (= motion context) in the conceptual space.

    ``values`` maps a dimension (joint name) to its typical velocity; dimensions left out are 0.
    """

    name: str
    concept: str
    values: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))


#: What a dimension of the conceptual space measures of its joint (:class:`Feature`).
VELOCITY = "velocity"
WINDOW_MAX = "window_max"
WINDOW_MIN = "window_min"
FEATURE_KINDS: tuple[str, ...] = (VELOCITY, WINDOW_MAX, WINDOW_MIN)


@dataclass(frozen=True)
class Feature:
    """What one dimension measures: a causal feature of one joint's velocity.

    ``velocity``: the sample's velocity (the paper's space). ``window_max`` / ``window_min``:
    the highest / lowest velocity of the joint over the samples of the last ``window`` seconds
    (``t_now - window < t <= t_now``, the current sample included).
    """

    joint: str
    kind: str = VELOCITY
    window: float = 0.0


@dataclass(frozen=True)
class ConceptualSpace:
    """The motion monitor's space. ``features`` says what a dimension measures; a dimension
    not in it is the velocity of the joint of the same name (the paper's space)."""

    name: str
    domains: tuple[Domain, ...]
    prototypes: tuple[Prototype, ...]
    features: Mapping[str, Feature] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def dimensions(self) -> tuple[str, ...]:
        return tuple(d for domain in self.domains for d in domain.dimensions)

    def feature(self, dimension: str) -> Feature:
        """What ``dimension`` measures (the velocity of the joint of its name by default)."""
        return self.features.get(dimension) or Feature(dimension)


@dataclass(frozen=True)
class Robot:
    name: str
    sensors: tuple[str, ...]
    label: str = ""


@dataclass(frozen=True)
class SourceFile:
    """A file the knowledge base was read from, with the sha256 of its bytes."""

    path: str
    sha256: str


@dataclass(frozen=True)
class KnowledgeBase:
    """Everything the ontology says, as read from the Turtle files (no decisions yet)."""

    data_types: tuple[DataType, ...]
    components: tuple[Component, ...]
    sensors: tuple[Sensor, ...]
    detectors: tuple[Detector, ...]
    controllers: tuple[Controller, ...]
    motion_contexts: tuple[MotionContext, ...]
    task_contexts: tuple[TaskContext, ...]
    detector_rankings: tuple[Ranking, ...]
    controller_rankings: tuple[Ranking, ...]
    conceptual_space: ConceptualSpace | None
    robots: tuple[Robot, ...]
    sources: tuple[SourceFile, ...] = ()
    #: How commanded and monitored motion contexts are fused (the default when none is said).
    motion_arbitration: MotionArbitration = MotionArbitration()

    def detector(self, name: str) -> Detector:
        return _by_name(self.detectors, name, "detector")

    def controller(self, name: str) -> Controller:
        return _by_name(self.controllers, name, "controller")

    def component(self, name: str) -> Component:
        return _by_name(self.components, name, "component")

    def sensor(self, name: str) -> Sensor:
        return _by_name(self.sensors, name, "sensor")

    def data_type(self, name: str) -> DataType:
        return _by_name(self.data_types, name, "data type")


def _by_name(items: tuple[Any, ...], name: str, kind: str) -> Any:
    from slipkb.ontology.errors import UnknownNameError

    for item in items:
        if item.name == name:
            return item
    raise UnknownNameError(kind, name, [item.name for item in items])


# --- decisions ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Candidate:
    """One detector or controller the strategy considered for a context.

    ``score`` is the strategy's figure for it (a rank for ``ranked``, an expected cost for
    ``expected_cost``); ``selected`` marks the winner; a loser has ``reason``: the rule or
    constraint that excluded it, in words (``"needs sensor wrench_sensor, not available"``,
    ``"rank 2, worse than rank 1 of combined_slip_detector"``, ...).
    """

    kind: Literal["detector", "controller"]
    name: str
    score: int | None
    selected: bool
    reason: str = ""


@dataclass(frozen=True)
class Explanation:
    candidates: tuple[Candidate, ...]
    summary: str  # one line: why the winner won

    def losers(self) -> tuple[Candidate, ...]:
        return tuple(c for c in self.candidates if not c.selected)


@dataclass(frozen=True)
class Decision:
    """What to run in one context. ``detector``/``controller`` are None when nothing fits.

    The explanation is built when it is first read (:attr:`explanation`, then kept): a decision
    table of thousands of scenarios holds the selections, and only the decisions someone looks
    at, or that are pushed with their one-line reason, pay for their candidates and reasons.
    Two decisions are equal when they select the same in the same context.
    """

    motion: str
    task: str
    sensors: frozenset[str]
    detector: str | None
    controller: str | None
    strategy: str
    kb_hash: str  # content hash of the knowledge base (ontology + rules)
    #: Builds the explanation; called at most once (see :attr:`explanation`).
    explain: Callable[[], Explanation] = field(repr=False, compare=False)

    @cached_property
    def explanation(self) -> Explanation:
        """The candidates and why each loser lost, and the one-line summary."""
        return self.explain()

    def to_json(self) -> dict[str, object]:
        return {
            "motion": self.motion,
            "task": self.task,
            "sensors": sorted(self.sensors),
            "detector": self.detector,
            "controller": self.controller,
            "strategy": self.strategy,
            "kb_hash": self.kb_hash,
            "explanation": {
                "summary": self.explanation.summary,
                "candidates": [
                    {
                        "kind": c.kind,
                        "name": c.name,
                        "score": c.score,
                        "selected": c.selected,
                        "reason": c.reason,
                    }
                    for c in self.explanation.candidates
                ],
            },
        }


# --- reading a compiled knowledge base ---------------------------------------------------------


class Decider(Protocol):
    """What every reader of a compiled knowledge base needs: its names, strategies, decisions.

    The fleet hub, the HTTP layer and the detectors' evaluation read a knowledge base through
    this; ``slipkb.service.engine.snapshot.Snapshot`` implements it. It lives here, not beside
    the snapshot, because the detectors may not import the service and this is the one module
    both sides share.

    Attributes:
        kb: What the ontology says.
        kb_hash: Content hash of the ontology and rules files.
        kb_revision: Revision number in the knowledge base's history (None: no history).
        strategies: The registered strategy names.
        default_strategy: The strategy :meth:`decide` uses when given none.
    """

    @property
    def kb(self) -> KnowledgeBase: ...
    @property
    def kb_hash(self) -> str: ...
    @property
    def kb_revision(self) -> int | None: ...
    @property
    def strategies(self) -> Sequence[str]: ...
    @property
    def default_strategy(self) -> str: ...

    def decide(
        self,
        motion: str,
        task: str,
        sensors: Iterable[str] | None = None,
        strategy: str | None = None,
    ) -> Decision:
        """The decision for a context; ``sensors`` None means all of the robot's.

        Raises:
            UnknownNamesError: unknown motion, task or sensors, every one located (as
                :meth:`check_names` does); reported before a bad strategy.
            UnknownNameError: unknown strategy (lists the valid ones).
        """
        ...

    def prepare(
        self,
        questions: Iterable[tuple[str, str, Sequence[str] | None]],
        strategy: str | None = None,
    ) -> None:
        """Make ``strategy`` ready and answer the ``(motion, task, sensors)`` questions now, so
        that deciding them later is a lookup (names it does not have are left out).

        Raises:
            UnknownNameError: unknown strategy.
            KnowledgeBaseError: the strategy fails its checks.
        """
        ...

    def check_names(
        self,
        motion: str | None = None,
        task: str | None = None,
        sensors: Iterable[str] | None = None,
    ) -> None:
        """Check the names of a query that cannot be decided yet (a context still unknown).

        The one name check: :meth:`decide` makes the same one, so use this only where there is
        nothing to decide. None skips a field.

        Raises:
            UnknownNamesError: every name the knowledge base does not have, located by field
                (``motion``, ``task``, ``sensors.N``) with the valid names.
        """
        ...
