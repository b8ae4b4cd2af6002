"""Read a loaded graph into the frozen :class:`~slipkb.ontology.model.KnowledgeBase`.

Plain triple look-ups only (rdflib's SPARQL costs milliseconds per query). Every missing or
malformed statement becomes a Problem naming the subject IRI and its file and line; all of them
are collected and raised together as one :class:`KnowledgeBaseError`, so a knowledge engineer
sees every mistake in one run.

What this module checks is what it needs to build the values (a port has exactly one direction
and one known data type, a rank is an integer, a parameter value is a number, a string or a
list of numbers, ...). Relations between values (port types of connections, graph shape,
rankings naming known contexts, duplicate ranks, coverage) are checked later by the ASP
consistency rules, so a ranking for an unknown context is passed through here, by name.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from decimal import Decimal
from types import MappingProxyType
from typing import Any

from rdflib import Graph
from rdflib.collection import Collection
from rdflib.namespace import DCTERMS, RDF, RDFS
from rdflib.term import BNode, Literal, Node, URIRef
from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.ontology.model import (
    Component,
    ComponentKind,
    ConceptualSpace,
    Connection,
    Controller,
    DataType,
    Detector,
    Domain,
    KnowledgeBase,
    MotionContext,
    Pad,
    ParameterValue,
    Port,
    PortDirection,
    Prototype,
    Ranking,
    Robot,
    Sensor,
    TaskContext,
    frozen_mapping,
)
from slipkb.service.kb.loader import LoadedGraph, local_name, show_node
from slipkb.service.kb.vocab import SLIP

_MISSING = object()


def extract(loaded: LoadedGraph) -> KnowledgeBase:
    """Read everything the ontology says into a :class:`KnowledgeBase`.

    Args:
        loaded: The result of :func:`slipkb.service.kb.loader.load_graph`.

    Returns:
        The frozen knowledge base; every tuple is sorted by name, so equal graphs give equal
        knowledge bases.

    Raises:
        KnowledgeBaseError: With one located Problem per missing or malformed statement.
    """
    reader = _Reader(loaded)
    kb = reader.read()
    if reader.problems:
        raise KnowledgeBaseError(reader.problems)
    return kb


class _Reader:
    """One pass over the graph; collects Problems instead of stopping at the first."""

    def __init__(self, loaded: LoadedGraph) -> None:
        self.loaded = loaded
        self.graph: Graph = loaded.graph
        self.problems: list[Problem] = []
        # Ports already reported as malformed, so a connection using one is not reported again.
        self.bad_ports: set[str] = set()
        self.types: dict[Node, set[Node]] = defaultdict(set)
        for subject, cls in self.graph.subject_objects(RDF.type):
            self.types[subject].add(cls)

    # --- small helpers -----------------------------------------------------------------------

    def fail(self, subject: Node, message: str, check: str = "extract") -> None:
        self.problems.append(self.loaded.problem(check, message, subject))

    def instances(self, *classes: URIRef) -> list[URIRef]:
        found: set[URIRef] = set()
        for cls in classes:
            for subject in self.graph.subjects(RDF.type, cls):
                if isinstance(subject, URIRef):
                    found.add(subject)
                else:
                    self.fail(
                        subject, f"a {local_name(cls)} must be named by an IRI, not a blank node"
                    )
        return sorted(found, key=local_name)

    def is_a(self, node: Node, *classes: URIRef) -> bool:
        return any(cls in self.types.get(node, ()) for cls in classes)

    def one(self, subject: Node, prop: URIRef, *, required: bool = True) -> Any:
        values = list(self.graph.objects(subject, prop))
        if len(values) == 1:
            return values[0]
        name = self.describe(subject)
        if len(values) > 1:
            shown = ", ".join(sorted(show_node(v) for v in values))
            self.fail(
                subject,
                f"{name} has {len(values)} values of slip:{local_name(prop)} "
                f"({shown}); exactly one is allowed",
            )
        elif required:
            self.fail(subject, f"{name} has no slip:{local_name(prop)}")
        return _MISSING

    def one_iri(self, subject: Node, prop: URIRef, *, required: bool = True) -> URIRef | None:
        value = self.one(subject, prop, required=required)
        if value is _MISSING:
            return None
        if not isinstance(value, URIRef):
            self.fail(
                subject,
                f"{self.describe(subject)}: slip:{local_name(prop)} must name an "
                f"individual (IRI), found {show_node(value)}",
            )
            return None
        return value

    def integer(
        self, subject: Node, prop: URIRef, *, required: bool = True, minimum: int | None = None
    ) -> int | None:
        value = self.one(subject, prop, required=required)
        if value is _MISSING:
            return None
        number = value.toPython() if isinstance(value, Literal) else None
        if isinstance(number, bool) or not isinstance(number, int):
            self.fail(
                subject,
                f"{self.describe(subject)}: slip:{local_name(prop)} must be an "
                f"integer, found {show_node(value)}",
            )
            return None
        if minimum is not None and number < minimum:
            self.fail(
                subject,
                f"{self.describe(subject)}: slip:{local_name(prop)} must be at least "
                f"{minimum}, found {number}",
            )
            return None
        return number

    def number(self, subject: Node, prop: URIRef, *, required: bool = True) -> float | None:
        value = self.one(subject, prop, required=required)
        if value is _MISSING:
            return None
        number = _as_number(value)
        if number is None:
            self.fail(
                subject,
                f"{self.describe(subject)}: slip:{local_name(prop)} must be a "
                f"number, found {show_node(value)}",
            )
        return number

    def text(self, subject: Node, prop: URIRef) -> str:
        values = sorted(str(v) for v in self.graph.objects(subject, prop) if isinstance(v, Literal))
        return values[0] if values else ""

    def label(self, subject: Node) -> str:
        return self.text(subject, RDFS.label)

    def describe(self, node: Node) -> str:
        """A name for messages: the local name, or for a blank node its type and owner."""
        if isinstance(node, URIRef):
            return local_name(node)
        kinds = sorted(local_name(t) for t in self.types.get(node, ()))
        owner = self.loaded.owner(node) if isinstance(node, BNode) else None
        what = f"a {kinds[0]}" if kinds else "a blank node"
        return f"{what} of {local_name(owner)}" if owner is not None else what

    # --- the parts ---------------------------------------------------------------------------

    def read(self) -> KnowledgeBase:
        data_types = self.data_types()
        known_types = {t.name for t in data_types}
        components = self.components(known_types)
        sensors = self.sensors()
        component_map = {c.name: c for c in components}
        detectors = self.detectors(component_map)
        controllers = self.controllers(known_types)
        motion_contexts = tuple(
            MotionContext(name=local_name(m), label=self.label(m))
            for m in self.instances(SLIP.MotionContext)
        )
        task_contexts = self.task_contexts()
        detector_rankings, controller_rankings = self.rankings(
            {d.name for d in detectors}, {c.name for c in controllers}
        )
        space = self.conceptual_space({m.name for m in motion_contexts})
        robots = self.robots()
        self.unique_names(
            [
                ("data type", data_types),
                ("component", components),
                ("detector", detectors),
                ("controller", controllers),
                ("motion context", motion_contexts),
                ("task context", task_contexts),
                ("robot", robots),
            ]
        )
        self.unique_across(
            [*components, *detectors, *controllers, *motion_contexts, *task_contexts]
        )
        return KnowledgeBase(
            data_types=data_types,
            components=components,
            sensors=sensors,
            detectors=detectors,
            controllers=controllers,
            motion_contexts=motion_contexts,
            task_contexts=task_contexts,
            detector_rankings=detector_rankings,
            controller_rankings=controller_rankings,
            conceptual_space=space,
            robots=robots,
            sources=self.loaded.sources,
        )

    def data_types(self) -> tuple[DataType, ...]:
        nodes = self.instances(SLIP.DataType)
        known = set(nodes)
        parents: dict[URIRef, list[URIRef]] = {}
        explicit: dict[URIRef, bool | None] = {}
        for node in nodes:
            direct: list[URIRef] = []
            for parent in self.graph.objects(node, SLIP.specialises):
                if parent not in known:
                    self.fail(
                        node,
                        f"data type {local_name(node)} specialises "
                        f"{show_node(parent)}, which is not a slip:DataType",
                    )
                elif isinstance(parent, URIRef):
                    direct.append(parent)
            parents[node] = sorted(direct, key=local_name)
            flag = self.one(node, SLIP.directional, required=False)
            if flag is _MISSING:
                explicit[node] = None
            elif isinstance(flag, Literal) and isinstance(flag.toPython(), bool):
                explicit[node] = bool(flag.toPython())
            else:
                explicit[node] = None
                self.fail(
                    node,
                    f"data type {local_name(node)}: slip:directional must be true or "
                    f"false, found {show_node(flag)}",
                )
        result = []
        for node in nodes:
            ancestors = _ancestors(node, parents)
            if node in ancestors:
                self.fail(
                    node,
                    f"data type {local_name(node)} specialises itself "
                    "(a cycle in slip:specialises)",
                )
            inherited = [a for a in ancestors if explicit.get(a) and a != node]
            directional = bool(explicit[node]) or bool(inherited)
            if explicit[node] is False and inherited:
                # The OWL axioms say a subtype of a directional type is directional.
                self.fail(
                    node,
                    f"data type {local_name(node)} says slip:directional false but "
                    f"specialises the directional type "
                    f"{local_name(sorted(inherited, key=local_name)[0])}",
                )
            result.append(
                DataType(
                    name=local_name(node),
                    parents=tuple(local_name(p) for p in parents[node]),
                    directional=directional,
                    label=self.label(node),
                )
            )
        return tuple(result)

    def port(self, node: Node, known_types: set[str]) -> Port | None:
        directions: list[PortDirection] = []
        if self.is_a(node, SLIP.InPort):
            directions.append("in")
        if self.is_a(node, SLIP.OutPort):
            directions.append("out")
        if len(directions) != 1:
            found = "both slip:InPort and slip:OutPort" if directions else "neither"
            self.fail(
                node,
                f"port {local_name(node)} must be exactly one of slip:InPort and "
                f"slip:OutPort; it is {found}",
            )
            return None
        data_type = self.one_iri(node, SLIP.dataType)
        if data_type is None:
            return None
        if local_name(data_type) not in known_types:
            self.fail(
                node,
                f"port {local_name(node)}: data type {local_name(data_type)} is not "
                f"a slip:DataType; valid: {', '.join(sorted(known_types))}",
            )
            return None
        return Port(name=local_name(node), direction=directions[0], data_type=local_name(data_type))

    def ports(self, owner: URIRef, prop: URIRef, known_types: set[str]) -> tuple[Port, ...]:
        ports = []
        for node in self.graph.objects(owner, prop):
            port = self.port(node, known_types)
            if port is not None:
                ports.append(port)
            else:
                self.bad_ports.add(local_name(node))
        return tuple(sorted(ports, key=lambda p: p.name))

    def components(self, known_types: set[str]) -> tuple[Component, ...]:
        sensor_nodes = set(self.instances(SLIP.SensorComponent, SLIP.Sensor))
        processing_nodes = set(self.instances(SLIP.ProcessingComponent))
        result = []
        for node in sorted(sensor_nodes | processing_nodes, key=local_name):
            kind: ComponentKind
            if node in sensor_nodes and node in processing_nodes:
                self.fail(
                    node,
                    f"component {local_name(node)} cannot be both a sensor and a "
                    "processing component",
                )
                continue
            kind = "sensor" if node in sensor_nodes else "processing"
            ports = self.ports(node, SLIP.hasPort, known_types)
            if kind == "sensor" and any(p.direction == "in" for p in ports):
                self.fail(
                    node,
                    f"sensor {local_name(node)} has an in port; sensors are the roots "
                    "of perception graphs and only have out ports",
                )
            result.append(
                Component(name=local_name(node), kind=kind, ports=ports, label=self.label(node))
            )
        for node in self.instances(SLIP.Component):
            if (
                node not in sensor_nodes
                and node not in processing_nodes
                and not self.is_a(node, SLIP.GraspController)
            ):
                self.fail(
                    node,
                    f"{local_name(node)} is a slip:Component but not a "
                    "slip:SensorComponent, slip:ProcessingComponent or "
                    "slip:GraspController",
                )
        return tuple(result)

    def sensors(self) -> tuple[Sensor, ...]:
        result = []
        for node in self.instances(SLIP.Sensor):
            data_type = self.one_iri(node, SLIP.providesType)
            rate = self.number(node, SLIP.rateHz)
            if rate is not None and rate <= 0:
                self.fail(
                    node, f"sensor {local_name(node)}: slip:rateHz must be positive, found {rate}"
                )
            pads = []
            for pad in self.graph.objects(node, SLIP.hasPad):
                index = self.integer(pad, SLIP.padIndex, minimum=0)
                rows = self.integer(pad, SLIP.rows, minimum=1)
                cols = self.integer(pad, SLIP.cols, minimum=1)
                if index is not None and rows is not None and cols is not None:
                    pads.append(Pad(name=local_name(pad), index=index, rows=rows, cols=cols))
            pads.sort(key=lambda p: p.index)
            indices = [p.index for p in pads]
            if indices != list(range(len(pads))) and len(indices) == len(pads):
                self.fail(
                    node,
                    f"sensor {local_name(node)}: pad indices must be 0..{len(pads) - 1}"
                    f" without gaps or repeats, found {indices}",
                )
            if data_type is None or rate is None:
                continue
            result.append(
                Sensor(
                    name=local_name(node),
                    data_type=local_name(data_type),
                    rate_hz=rate,
                    device=self.text(node, SLIP.device),
                    pads=tuple(pads),
                    label=self.label(node),
                )
            )
        return tuple(result)

    def parameters(self, owner: URIRef) -> dict[str, ParameterValue]:
        result: dict[str, ParameterValue] = {}
        for node in self.graph.objects(owner, SLIP.hasParameter):
            name = self.one(node, SLIP.parameterName)
            value = self.one(node, SLIP.value)
            if name is _MISSING or value is _MISSING:
                continue
            key = str(name)
            if key in result:
                self.fail(owner, f"{local_name(owner)} has two parameters named {key!r}")
                continue
            converted = self.parameter_value(owner, key, value)
            if converted is not None:
                result[key] = converted
        return dict(sorted(result.items()))

    def parameter_value(self, owner: URIRef, key: str, value: Node) -> ParameterValue | None:
        if isinstance(value, Literal):
            python = value.toPython()
            if isinstance(python, bool | int | str):
                return python
            if isinstance(python, float | Decimal):
                return float(python)
            return str(value)
        if value == RDF.nil or isinstance(value, BNode):
            items = self.list_items(value)
            if items is None:
                self.fail(
                    owner,
                    f"{local_name(owner)}: parameter {key!r} is a blank node but not an rdf:List",
                )
                return None
            numbers = [_as_number(item) for item in items]
            if all(n is not None for n in numbers):
                return tuple(float(n) for n in numbers if n is not None)
            rows = [self.list_items(item) for item in items]
            if all(r is not None for r in rows):
                matrix = [[_as_number(x) for x in row or ()] for row in rows]
                if all(x is not None for row in matrix for x in row):
                    return tuple(tuple(float(x) for x in row if x is not None) for row in matrix)
        self.fail(
            owner,
            f"{local_name(owner)}: parameter {key!r} must be a literal, a list of "
            f"numbers or a list of lists of numbers, found {show_node(value)}",
        )
        return None

    def list_items(self, node: Node) -> list[Node] | None:
        if node == RDF.nil:
            return []
        if not isinstance(node, BNode) or (node, RDF.first, None) not in self.graph:
            return None
        return list(Collection(self.graph, node))

    def detectors(self, components: dict[str, Component]) -> tuple[Detector, ...]:
        result = []
        for node in self.instances(SLIP.SlipDetector, SLIP.PerceptionGraph):
            name = local_name(node)
            members = sorted(local_name(c) for c in self.graph.objects(node, SLIP.hasComponent))
            for member in members:
                if member not in components:
                    self.fail(
                        node,
                        f"detector {name}: component {member} is not a sensor or "
                        "processing component",
                    )
            connections = []
            for edge in self.graph.objects(node, SLIP.hasConnection):
                connection = self.connection(node, edge, components, set(members))
                if connection is not None:
                    connections.append(connection)
            output = self.one(node, SLIP.hasOutput)
            if output is _MISSING:
                continue
            out_component = self.one_iri(output, SLIP.outputComponent)
            out_port = self.one_iri(output, SLIP.outputPort)
            if out_component is None or out_port is None:
                continue
            port = self.member_port(node, out_component, out_port, components, set(members))
            if port is None:
                continue
            result.append(
                Detector(
                    name=name,
                    components=tuple(members),
                    connections=tuple(sorted(connections, key=_connection_key)),
                    output_component=local_name(out_component),
                    output_port=port.name,
                    output_type=port.data_type,
                    sensors=frozenset(
                        m for m in members if m in components and components[m].kind == "sensor"
                    ),
                    parameters=frozen_mapping(self.parameters(node)),
                    label=self.label(node),
                )
            )
        return tuple(result)

    def member_port(
        self,
        graph_node: URIRef,
        component: URIRef,
        port: URIRef,
        components: dict[str, Component],
        members: set[str],
    ) -> Port | None:
        """The port ``component.port`` of a detector, or None (with a Problem)."""
        c_name, p_name = local_name(component), local_name(port)
        where = f"detector {local_name(graph_node)}"
        if c_name not in components:
            self.fail(graph_node, f"{where}: {c_name} is not a sensor or processing component")
            return None
        if c_name not in members:
            self.fail(
                graph_node, f"{where}: {c_name} is used but not listed with slip:hasComponent"
            )
        found = components[c_name].port(p_name)
        if found is None and p_name not in self.bad_ports:
            valid = ", ".join(p.name for p in components[c_name].ports) or "(none)"
            self.fail(
                graph_node, f"{where}: {p_name} is not a port of {c_name}; its ports: {valid}"
            )
        return found

    def connection(
        self, graph_node: URIRef, edge: Node, components: dict[str, Component], members: set[str]
    ) -> Connection | None:
        parts = [
            self.one_iri(edge, prop)
            for prop in (SLIP.fromComponent, SLIP.fromPort, SLIP.toComponent, SLIP.toPort)
        ]
        source, source_port, target, target_port = parts
        if source is None or source_port is None or target is None or target_port is None:
            return None
        ok_from = self.member_port(graph_node, source, source_port, components, members)
        ok_to = self.member_port(graph_node, target, target_port, components, members)
        if ok_from is None or ok_to is None:
            return None
        return Connection(
            source=local_name(source),
            source_port=ok_from.name,
            target=local_name(target),
            target_port=ok_to.name,
        )

    def controllers(self, known_types: set[str]) -> tuple[Controller, ...]:
        result = []
        for node in self.instances(SLIP.GraspController):
            ports = self.ports(node, SLIP.inputPort, known_types)
            if len(ports) != 1 or ports[0].direction != "in":
                if len(list(self.graph.objects(node, SLIP.inputPort))) != 1:
                    self.fail(
                        node,
                        f"grasp controller {local_name(node)} needs exactly one slip:inputPort",
                    )
                elif ports:
                    self.fail(
                        node,
                        f"grasp controller {local_name(node)}: its slip:inputPort "
                        f"{ports[0].name} must be a slip:InPort",
                    )
                continue
            result.append(
                Controller(
                    name=local_name(node),
                    input_port=ports[0].name,
                    input_type=ports[0].data_type,
                    parameters=frozen_mapping(self.parameters(node)),
                    label=self.label(node),
                )
            )
        return tuple(result)

    def task_contexts(self) -> tuple[TaskContext, ...]:
        result = []
        for node in self.instances(SLIP.TaskContext):
            miss = self.integer(node, SLIP.missCost, minimum=0)
            false_alarm = self.integer(node, SLIP.falseAlarmCost, minimum=0)
            if miss is None or false_alarm is None:
                continue
            result.append(
                TaskContext(
                    name=local_name(node),
                    miss_cost=miss,
                    false_alarm_cost=false_alarm,
                    label=self.label(node),
                )
            )
        return tuple(result)

    def rankings(
        self, detectors: set[str], controllers: set[str]
    ) -> tuple[tuple[Ranking, ...], tuple[Ranking, ...]]:
        for_detectors: list[Ranking] = []
        for_controllers: list[Ranking] = []
        for node in self.instances(SLIP.ContextRanking):
            subject = self.one_iri(node, SLIP.rankedComponent)
            context = self.one_iri(node, SLIP.forContext)
            rank = self.integer(node, SLIP.rank, minimum=1)
            counts = [
                self.integer(node, prop, required=False, minimum=0)
                for prop in (
                    SLIP.falsePositives,
                    SLIP.negativeTrials,
                    SLIP.truePositives,
                    SLIP.positiveTrials,
                )
            ]
            if subject is None or context is None or rank is None:
                continue
            ranking = Ranking(
                subject=local_name(subject),
                context=local_name(context),
                rank=rank,
                false_positives=counts[0],
                negative_trials=counts[1],
                true_positives=counts[2],
                positive_trials=counts[3],
                source=self.provenance(node),
            )
            # Which list it goes to follows the ranked thing; an unknown context is left for
            # the ASP consistency check (unknown_context), which reports it with its location.
            if ranking.subject in detectors:
                for_detectors.append(ranking)
            elif ranking.subject in controllers:
                for_controllers.append(ranking)
            elif self.is_a(context, SLIP.MotionContext):
                for_detectors.append(ranking)
            elif self.is_a(context, SLIP.TaskContext):
                for_controllers.append(ranking)
            else:
                self.fail(
                    node,
                    f"ranking {local_name(node)} ranks {ranking.subject}, which is "
                    f"neither a detector ({', '.join(sorted(detectors))}) nor a "
                    f"controller ({', '.join(sorted(controllers))})",
                    check="unknown_name",
                )
        key = _ranking_key
        return tuple(sorted(for_detectors, key=key)), tuple(sorted(for_controllers, key=key))

    def provenance(self, node: Node) -> str:
        parts = [self.text(node, DCTERMS.source), self.text(node, SLIP.provenance)]
        robots = sorted(
            self.label(r) or local_name(r) for r in self.graph.objects(node, SLIP.measuredOn)
        )
        if robots:
            parts.append("robot " + ", ".join(robots))
        parts.append(self.text(node, DCTERMS.created))
        return "; ".join(p for p in parts if p)

    def conceptual_space(self, motion_contexts: set[str]) -> ConceptualSpace | None:
        spaces = self.instances(SLIP.ConceptualSpace)
        if not spaces:
            return None
        if len(spaces) > 1:
            for space in spaces[1:]:
                self.fail(
                    space,
                    f"a knowledge base has one slip:ConceptualSpace; found "
                    f"{', '.join(local_name(s) for s in spaces)}",
                )
            return None
        space = spaces[0]
        domains: list[tuple[int, Domain]] = []
        dimension_nodes: dict[str, URIRef] = {}
        for domain in self.graph.objects(space, SLIP.hasDomain):
            index = self.integer(domain, SLIP.index, minimum=0)
            weight = self.number(domain, SLIP.weight, required=False)
            dims: list[tuple[int, str]] = []
            for dimension in self.graph.objects(domain, SLIP.hasDimension):
                d_index = self.integer(dimension, SLIP.index, minimum=0)
                if isinstance(dimension, URIRef) and d_index is not None:
                    name = local_name(dimension)
                    if name in dimension_nodes:
                        self.fail(dimension, f"dimension {name} is in more than one domain")
                    dimension_nodes[name] = dimension
                    dims.append((d_index, name))
            dims.sort()
            if [i for i, _ in dims] != list(range(len(dims))):
                self.fail(
                    domain,
                    f"domain {local_name(domain)}: dimension indices must be "
                    f"0..{len(dims) - 1}, found {[i for i, _ in dims]}",
                )
            if weight is not None and weight < 0:
                self.fail(domain, f"domain {local_name(domain)}: weight must not be negative")
            if index is not None:
                domains.append(
                    (
                        index,
                        Domain(
                            name=local_name(domain),
                            dimensions=tuple(n for _, n in dims),
                            weight=1.0 if weight is None else weight,
                        ),
                    )
                )
        domains.sort(key=lambda item: item[0])
        if [i for i, _ in domains] != list(range(len(domains))):
            self.fail(
                space,
                f"conceptual space {local_name(space)}: domain indices must be "
                f"0..{len(domains) - 1}, found {[i for i, _ in domains]}",
            )
        prototypes = []
        for node in self.instances(SLIP.Prototype):
            concept = self.one_iri(node, SLIP.prototypeOf)
            if concept is not None and local_name(concept) not in motion_contexts:
                self.fail(
                    node,
                    f"prototype {local_name(node)} is of {local_name(concept)}, which "
                    f"is not a motion context; valid: "
                    f"{', '.join(sorted(motion_contexts))}",
                )
                concept = None
            values: dict[str, float] = {}
            for coordinate in self.graph.objects(node, SLIP.coordinate):
                dim_iri = self.one_iri(coordinate, SLIP.dimension)
                value = self.number(coordinate, SLIP.value)
                if dim_iri is None or value is None:
                    continue
                d_name = local_name(dim_iri)
                if d_name not in dimension_nodes:
                    self.fail(
                        node,
                        f"prototype {local_name(node)}: {d_name} is not a dimension of "
                        f"{local_name(space)}",
                    )
                elif d_name in values:
                    self.fail(node, f"prototype {local_name(node)} gives {d_name} twice")
                else:
                    values[d_name] = value
            if concept is not None:
                prototypes.append(
                    Prototype(
                        name=local_name(node),
                        concept=local_name(concept),
                        values=MappingProxyType(values),
                    )
                )
        order = {name: i for i, name in enumerate(n for _, d in domains for n in d.dimensions)}
        prototypes = [
            Prototype(
                name=p.name,
                concept=p.concept,
                values=MappingProxyType(
                    dict(sorted(p.values.items(), key=lambda kv: order.get(kv[0], len(order))))
                ),
            )
            for p in prototypes
        ]
        return ConceptualSpace(
            name=local_name(space),
            domains=tuple(d for _, d in domains),
            prototypes=tuple(prototypes),
        )

    def robots(self) -> tuple[Robot, ...]:
        return tuple(
            Robot(
                name=local_name(node),
                sensors=tuple(
                    sorted(local_name(s) for s in self.graph.objects(node, SLIP.hasSensor))
                ),
                label=self.label(node),
            )
            for node in self.instances(SLIP.Robot)
        )

    def unique_names(self, groups: Iterable[tuple[str, Iterable[Any]]]) -> None:
        for kind, items in groups:
            seen: set[str] = set()
            for item in items:
                if item.name in seen:
                    self.problems.append(
                        Problem(
                            check="duplicate_name",
                            message=f"two {kind}s are named {item.name!r} (in different "
                            "namespaces); names must be unique",
                            subject=item.name,
                        )
                    )
                seen.add(item.name)

    def unique_across(self, items: Iterable[Any]) -> None:
        """Detectors, components, controllers and contexts share one name space in ASP facts."""
        owners: dict[str, str] = {}
        for item in items:
            kind = type(item).__name__
            other = owners.get(item.name)
            if other is not None and other != kind:
                where = self.loaded.locate(item.name)
                self.problems.append(
                    Problem(
                        check="duplicate_name",
                        message=f"{item.name!r} names both a {other} and a {kind}; "
                        "one name must mean one thing",
                        file=where[0] if where else None,
                        line=where[1] if where else None,
                        subject=item.name,
                    )
                )
            owners.setdefault(item.name, kind)


def _ancestors(node: URIRef, parents: dict[URIRef, list[URIRef]]) -> set[URIRef]:
    seen: set[URIRef] = set()
    stack = list(parents.get(node, ()))
    while stack:
        current = stack.pop()
        if current in seen:
            continue
        seen.add(current)
        stack.extend(parents.get(current, ()))
    return seen


def _as_number(node: Node) -> float | None:
    if not isinstance(node, Literal):
        return None
    value = node.toPython()
    if isinstance(value, bool) or not isinstance(value, int | float | Decimal):
        return None
    return float(value)


def _connection_key(c: Connection) -> tuple[str, str, str, str]:
    return (c.source, c.source_port, c.target, c.target_port)


def _ranking_key(r: Ranking) -> tuple[str, str, int]:
    return (r.context, r.subject, r.rank)

