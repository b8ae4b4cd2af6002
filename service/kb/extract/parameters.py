"""The ``slip:hasParameter`` values of detectors and controllers.

A parameter value is a literal (boolean, integer, string, or a number as a float), a list of
numbers or a list of lists of numbers (``rdf:List``); lists become tuples so the values stay
frozen. Whether a detector or controller accepts a parameter is not known here.
"""

from __future__ import annotations

from decimal import Decimal

from rdflib.collection import Collection
from rdflib.namespace import RDF
from rdflib.term import BNode, Literal, Node, URIRef
from slipkb.ontology.model import ParameterValue
from slipkb.service.kb.extract.reader import MISSING, Reader, as_number
from slipkb.service.kb.loader import local_name, show_node
from slipkb.service.kb.vocab import SLIP


def parameters(reader: Reader, owner: URIRef) -> dict[str, ParameterValue]:
    """The parameters of ``owner`` by name, sorted by name.

    Args:
        reader: The shared reader; problems go to it.
        owner: The detector or controller.

    Returns:
        Every parameter with one name and one well-formed value; a name used twice is a Problem.
    """
    result: dict[str, ParameterValue] = {}
    for node in reader.graph.objects(owner, SLIP.hasParameter):
        name = reader.one(node, SLIP.parameterName)
        value = reader.one(node, SLIP.value)
        if name is MISSING or value is MISSING:
            continue
        key = str(name)
        if key in result:
            reader.fail(owner, f"{local_name(owner)} has two parameters named {key!r}")
            continue
        converted = parameter_value(reader, owner, key, value)
        if converted is not None:
            result[key] = converted
    return dict(sorted(result.items()))


def parameter_value(reader: Reader, owner: URIRef, key: str, value: Node) -> ParameterValue | None:
    """One parameter's value as a Python value, or None (with a Problem).

    Args:
        reader: The shared reader; problems go to it.
        owner: The detector or controller, named in the message.
        key: The parameter's name, named in the message.
        value: The object of ``slip:value``.

    Returns:
        A bool, int, str or float; a tuple of floats; a tuple of tuples of floats; or None.
    """
    if isinstance(value, Literal):
        python = value.toPython()
        if isinstance(python, bool | int | str):
            return python
        if isinstance(python, float | Decimal):
            return float(python)
        return str(value)
    if value == RDF.nil or isinstance(value, BNode):
        items = list_items(reader, value)
        if items is None:
            reader.fail(
                owner,
                f"{local_name(owner)}: parameter {key!r} is a blank node but not an rdf:List",
            )
            return None
        numbers = [as_number(item) for item in items]
        if all(n is not None for n in numbers):
            return tuple(float(n) for n in numbers if n is not None)
        rows = [list_items(reader, item) for item in items]
        if all(r is not None for r in rows):
            matrix = [[as_number(x) for x in row or ()] for row in rows]
            if all(x is not None for row in matrix for x in row):
                return tuple(tuple(float(x) for x in row if x is not None) for row in matrix)
    reader.fail(
        owner,
        f"{local_name(owner)}: parameter {key!r} must be a literal, a list of "
        f"numbers or a list of lists of numbers, found {show_node(value)}",
    )
    return None


def list_items(reader: Reader, node: Node) -> list[Node] | None:
    """The members of an ``rdf:List``, or None when ``node`` does not start one."""
    if node == RDF.nil:
        return []
    if not isinstance(node, BNode) or (node, RDF.first, None) not in reader.graph:
        return None
    return list(Collection(reader.graph, node))
