"""Ports, components and sensors read from the graph.

What is checked here is what building the values needs: a port has exactly one direction and
one known data type, a component is either a sensor or a processing component, a sensor has a
positive rate and gap-free pad indices. How ports are wired together is the perception graphs'
business (:mod:`slipkb.service.kb.extract.graphs`) and, beyond that, the ASP consistency rules'.
"""

from __future__ import annotations

from rdflib.term import Node, URIRef
from slipkb.ontology.model import Component, ComponentKind, Pad, Port, PortDirection, Sensor
from slipkb.service.kb.extract.reader import Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def port(reader: Reader, node: Node, known_types: set[str]) -> Port | None:
    """One port, or None (with a Problem) when its direction or data type is wrong.

    Args:
        reader: The shared reader; problems go to it.
        node: The port's node.
        known_types: The names of the data types read.

    Returns:
        The port, or None.
    """
    directions: list[PortDirection] = []
    if reader.is_a(node, SLIP.InPort):
        directions.append("in")
    if reader.is_a(node, SLIP.OutPort):
        directions.append("out")
    if len(directions) != 1:
        found = "both slip:InPort and slip:OutPort" if directions else "neither"
        reader.fail(
            node,
            f"port {local_name(node)} must be exactly one of slip:InPort and "
            f"slip:OutPort; it is {found}",
        )
        return None
    data_type = reader.one_iri(node, SLIP.dataType)
    if data_type is None:
        return None
    if local_name(data_type) not in known_types:
        reader.fail(
            node,
            f"port {local_name(node)}: data type {local_name(data_type)} is not "
            f"a slip:DataType; valid: {', '.join(sorted(known_types))}",
        )
        return None
    return Port(name=local_name(node), direction=directions[0], data_type=local_name(data_type))


def ports(reader: Reader, owner: URIRef, prop: URIRef, known_types: set[str]) -> tuple[Port, ...]:
    """The well-formed ports ``owner prop ?port``, sorted by name.

    A malformed port is left out and remembered in ``reader.bad_ports``.

    Args:
        reader: The shared reader; problems go to it.
        owner: The component or controller.
        prop: ``slip:hasPort`` or ``slip:inputPort``.
        known_types: The names of the data types read.

    Returns:
        The ports that could be read.
    """
    result = []
    for node in reader.graph.objects(owner, prop):
        found = port(reader, node, known_types)
        if found is not None:
            result.append(found)
        else:
            reader.bad_ports.add(local_name(node))
    return tuple(sorted(result, key=lambda p: p.name))


def components(reader: Reader, known_types: set[str]) -> tuple[Component, ...]:
    """Every sensor and processing component, with its ports, sorted by name.

    Args:
        reader: The shared reader; problems go to it.
        known_types: The names of the data types read.

    Returns:
        The components that are exactly one of sensor and processing component.
    """
    sensor_nodes = set(reader.instances(SLIP.SensorComponent, SLIP.Sensor))
    processing_nodes = set(reader.instances(SLIP.ProcessingComponent))
    result = []
    for node in sorted(sensor_nodes | processing_nodes, key=local_name):
        kind: ComponentKind
        if node in sensor_nodes and node in processing_nodes:
            reader.fail(
                node,
                f"component {local_name(node)} cannot be both a sensor and a processing component",
            )
            continue
        kind = "sensor" if node in sensor_nodes else "processing"
        found = ports(reader, node, SLIP.hasPort, known_types)
        if kind == "sensor" and any(p.direction == "in" for p in found):
            reader.fail(
                node,
                f"sensor {local_name(node)} has an in port; sensors are the roots "
                "of perception graphs and only have out ports",
            )
        result.append(
            Component(
                name=local_name(node),
                kind=kind,
                ports=found,
                label=reader.label(node),
                algorithm=reader.text(node, SLIP.algorithm) if kind == "processing" else "",
            )
        )
    for node in reader.instances(SLIP.Component):
        if (
            node not in sensor_nodes
            and node not in processing_nodes
            and not reader.is_a(node, SLIP.GraspController)
        ):
            reader.fail(
                node,
                f"{local_name(node)} is a slip:Component but not a "
                "slip:SensorComponent, slip:ProcessingComponent or "
                "slip:GraspController",
            )
    return tuple(result)


def sensors(reader: Reader) -> tuple[Sensor, ...]:
    """Every ``slip:Sensor`` with its data type, rate, device and pads, sorted by name.

    Args:
        reader: The shared reader; problems go to it.

    Returns:
        The sensors whose data type and rate could be read.
    """
    result = []
    for node in reader.instances(SLIP.Sensor):
        data_type = reader.one_iri(node, SLIP.providesType)
        rate = reader.number(node, SLIP.rateHz)
        if rate is not None and rate <= 0:
            reader.fail(
                node, f"sensor {local_name(node)}: slip:rateHz must be positive, found {rate}"
            )
        pads = []
        for pad in reader.graph.objects(node, SLIP.hasPad):
            index = reader.integer(pad, SLIP.padIndex, minimum=0)
            rows = reader.integer(pad, SLIP.rows, minimum=1)
            cols = reader.integer(pad, SLIP.cols, minimum=1)
            if index is not None and rows is not None and cols is not None:
                pads.append(Pad(name=local_name(pad), index=index, rows=rows, cols=cols))
        pads.sort(key=lambda p: p.index)
        indices = [p.index for p in pads]
        if indices != list(range(len(pads))) and len(indices) == len(pads):
            reader.fail(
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
                device=reader.text(node, SLIP.device),
                pads=tuple(pads),
                label=reader.label(node),
            )
        )
    return tuple(result)
