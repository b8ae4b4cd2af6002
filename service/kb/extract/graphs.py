"""Detectors read from the graph: perception graphs of member components, connections, output.

What is checked here is what building a detector needs: every member, connection end and the
output name a known component and one of its ports. Whether connected ports agree on their data
types and whether the graph has a sound shape are relations between values, checked later by
the ASP consistency rules.
"""

from __future__ import annotations

from rdflib.term import Node, URIRef
from slipkb.ontology.model import Component, Connection, Detector, Port, frozen_mapping
from slipkb.service.kb.extract.parameters import parameters
from slipkb.service.kb.extract.reader import MISSING, Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def detectors(reader: Reader, components: dict[str, Component]) -> tuple[Detector, ...]:
    """Every ``slip:SlipDetector`` or ``slip:PerceptionGraph``, sorted by name.

    Args:
        reader: The shared reader; problems go to it.
        components: The components read, by name.

    Returns:
        The detectors whose output could be read; connections are sorted.
    """
    result = []
    for node in reader.instances(SLIP.SlipDetector, SLIP.PerceptionGraph):
        name = local_name(node)
        members = sorted(local_name(c) for c in reader.graph.objects(node, SLIP.hasComponent))
        for member in members:
            if member not in components:
                reader.fail(
                    node,
                    f"detector {name}: component {member} is not a sensor or processing component",
                )
        connections = []
        for edge in reader.graph.objects(node, SLIP.hasConnection):
            found = connection(reader, node, edge, components, set(members))
            if found is not None:
                connections.append(found)
        output = reader.one(node, SLIP.hasOutput)
        if output is MISSING:
            continue
        out_component = reader.one_iri(output, SLIP.outputComponent)
        out_port = reader.one_iri(output, SLIP.outputPort)
        if out_component is None or out_port is None:
            continue
        port = member_port(reader, node, out_component, out_port, components, set(members))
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
                parameters=frozen_mapping(parameters(reader, node)),
                label=reader.label(node),
            )
        )
    return tuple(result)


def member_port(
    reader: Reader,
    graph_node: URIRef,
    component: URIRef,
    port: URIRef,
    components: dict[str, Component],
    members: set[str],
) -> Port | None:
    """The port ``component.port`` of a detector, or None (with a Problem).

    Args:
        reader: The shared reader; problems go to it.
        graph_node: The detector, named in the messages.
        component: The component the detector uses.
        port: The port of that component.
        components: The components read, by name.
        members: The detector's ``slip:hasComponent`` names.

    Returns:
        The port, or None when the component or the port is unknown.
    """
    c_name, p_name = local_name(component), local_name(port)
    where = f"detector {local_name(graph_node)}"
    if c_name not in components:
        reader.fail(graph_node, f"{where}: {c_name} is not a sensor or processing component")
        return None
    if c_name not in members:
        reader.fail(graph_node, f"{where}: {c_name} is used but not listed with slip:hasComponent")
    found = components[c_name].port(p_name)
    # A port already reported as malformed is not reported again as missing.
    if found is None and p_name not in reader.bad_ports:
        valid = ", ".join(p.name for p in components[c_name].ports) or "(none)"
        reader.fail(graph_node, f"{where}: {p_name} is not a port of {c_name}; its ports: {valid}")
    return found


def connection(
    reader: Reader,
    graph_node: URIRef,
    edge: Node,
    components: dict[str, Component],
    members: set[str],
) -> Connection | None:
    """One ``slip:hasConnection`` of a detector, or None (with a Problem).

    Args:
        reader: The shared reader; problems go to it.
        graph_node: The detector, named in the messages.
        edge: The connection's node.
        components: The components read, by name.
        members: The detector's ``slip:hasComponent`` names.

    Returns:
        The connection, or None when an end is missing or unknown.
    """
    parts = [
        reader.one_iri(edge, prop)
        for prop in (SLIP.fromComponent, SLIP.fromPort, SLIP.toComponent, SLIP.toPort)
    ]
    source, source_port, target, target_port = parts
    if source is None or source_port is None or target is None or target_port is None:
        return None
    ok_from = member_port(reader, graph_node, source, source_port, components, members)
    ok_to = member_port(reader, graph_node, target, target_port, components, members)
    if ok_from is None or ok_to is None:
        return None
    return Connection(
        source=local_name(source),
        source_port=ok_from.name,
        target=local_name(target),
        target_port=ok_to.name,
    )


def _connection_key(c: Connection) -> tuple[str, str, str, str]:
    return (c.source, c.source_port, c.target, c.target_port)
