"""Parameter values and numbers as RDF nodes, and what kind of value a parameter holds.

Extraction (:mod:`slipkb.service.kb.extract.parameters`) reads a ``slip:value`` as a boolean,
an integer, a number, a string, a list of numbers or a list of lists of numbers; an edit
writes them so that they read back as the same Python values, and numbers as ``xsd:decimal``
(``1.5``), the form the packaged files use.
"""

from __future__ import annotations

from decimal import Decimal

from rdflib import Graph
from rdflib.collection import Collection
from rdflib.namespace import RDF, XSD
from rdflib.term import BNode, Literal, Node
from slipkb.service.kb.changes.models import ParameterValue


def value_kind(graph: Graph, node: Node | None) -> str:
    """What a parameter's current ``slip:value`` is, in words (as extraction reads it)."""
    if isinstance(node, Literal):
        python = node.toPython()
        if isinstance(python, bool):
            return "boolean"
        if isinstance(python, int):
            return "integer"
        return "number" if isinstance(python, float | Decimal) else "string"
    if node == RDF.nil:
        return "empty list"
    if isinstance(node, BNode):
        items = list(Collection(graph, node))
        if items and all(isinstance(i, BNode) or i == RDF.nil for i in items):
            return "list of lists of numbers"
        return "list of numbers"
    return "string"


def given_kind(value: ParameterValue) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if not value:
        return "empty list"
    return "list of lists of numbers" if isinstance(value[0], list) else "list of numbers"


def fits(want: str, given: str) -> bool:
    """Whether a value of kind ``given`` may replace one of kind ``want``."""
    if want == given or (want, given) == ("number", "integer"):
        return True
    # An empty list is a list of anything.
    return "list" in want and "list" in given and "empty list" in (want, given)


def decimal(value: float) -> Literal:
    """A number as an ``xsd:decimal`` (written ``1.5``, as in the packaged files), exactly.

    repr is the shortest text that reads back as the same float; "f" spells out an exponent,
    which a Turtle decimal cannot have, and the ".0" keeps it from reading back as an integer.
    """
    text = format(Decimal(repr(float(value))), "f")
    return Literal(text if "." in text else text + ".0", datatype=XSD.decimal)


def value_node(graph: Graph, value: ParameterValue | list[float], *, number: bool) -> Node:
    """A parameter value as the object of its ``slip:value`` (a list as an ``rdf:List``)."""
    if isinstance(value, bool | str):
        return Literal(value)
    if isinstance(value, int | float):
        return decimal(value) if number else Literal(value)
    if not value:
        return RDF.nil
    head = BNode()
    Collection(graph, head, [value_node(graph, v, number=True) for v in value])
    return head
