"""Grasp controllers read from the graph: one input port and their parameters.

A controller takes exactly one in port; whether some detector's output feeds it is a relation
between values, checked later by the ASP consistency rules.
"""

from __future__ import annotations

from slipkb.ontology.model import Controller, frozen_mapping
from slipkb.service.kb.extract.components import ports
from slipkb.service.kb.extract.parameters import parameters
from slipkb.service.kb.extract.reader import Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def controllers(reader: Reader, known_types: set[str]) -> tuple[Controller, ...]:
    """Every ``slip:GraspController``, sorted by name.

    Args:
        reader: The shared reader; problems go to it.
        known_types: The names of the data types read.

    Returns:
        The controllers with exactly one well-formed in port.
    """
    result = []
    for node in reader.instances(SLIP.GraspController):
        found = ports(reader, node, SLIP.inputPort, known_types)
        if len(found) != 1 or found[0].direction != "in":
            if len(list(reader.graph.objects(node, SLIP.inputPort))) != 1:
                reader.fail(
                    node,
                    f"grasp controller {local_name(node)} needs exactly one slip:inputPort",
                )
            elif found:
                reader.fail(
                    node,
                    f"grasp controller {local_name(node)}: its slip:inputPort "
                    f"{found[0].name} must be a slip:InPort",
                )
            continue
        result.append(
            Controller(
                name=local_name(node),
                input_port=found[0].name,
                input_type=found[0].data_type,
                parameters=frozen_mapping(parameters(reader, node)),
                label=reader.label(node),
                algorithm=reader.text(node, SLIP.algorithm),
            )
        )
    return tuple(result)
