"""Data types read from the graph: their ``slip:specialises`` parents and directionality.

A data type is directional when it says so or specialises a directional type; what is checked
here is what building the values needs (known parents, no cycle, a boolean flag that does not
contradict an inherited one). Whether connected ports agree on types is left to the ASP
consistency rules.
"""

from __future__ import annotations

from rdflib.term import Literal, URIRef
from slipkb.ontology.model import DataType
from slipkb.service.kb.extract.reader import MISSING, Reader
from slipkb.service.kb.loader import local_name, show_node
from slipkb.service.kb.vocab import SLIP


def data_types(reader: Reader) -> tuple[DataType, ...]:
    """Every ``slip:DataType``, sorted by name.

    Args:
        reader: The shared reader; problems go to it.

    Returns:
        One DataType per IRI typed ``slip:DataType``, with its direct parents sorted by name.
    """
    nodes = reader.instances(SLIP.DataType)
    parents, explicit = _parents_and_flags(reader, nodes)
    result = []
    for node in nodes:
        ancestors = _ancestors(node, parents)
        if node in ancestors:
            reader.fail(
                node,
                f"data type {local_name(node)} specialises itself (a cycle in slip:specialises)",
            )
        inherited = [a for a in ancestors if explicit.get(a) and a != node]
        directional = bool(explicit[node]) or bool(inherited)
        if explicit[node] is False and inherited:
            # The OWL axioms say a subtype of a directional type is directional.
            reader.fail(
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
                label=reader.label(node),
            )
        )
    return tuple(result)


def _parents_and_flags(
    reader: Reader, nodes: list[URIRef]
) -> tuple[dict[URIRef, list[URIRef]], dict[URIRef, bool | None]]:
    """The direct parents (sorted) and the stated ``slip:directional`` (None if unsaid) of each.

    Both are read for every type before any type is built, because directionality is inherited.
    """
    known = set(nodes)
    parents: dict[URIRef, list[URIRef]] = {}
    explicit: dict[URIRef, bool | None] = {}
    for node in nodes:
        direct: list[URIRef] = []
        for parent in reader.graph.objects(node, SLIP.specialises):
            if parent not in known:
                reader.fail(
                    node,
                    f"data type {local_name(node)} specialises "
                    f"{show_node(parent)}, which is not a slip:DataType",
                )
            elif isinstance(parent, URIRef):
                direct.append(parent)
        parents[node] = sorted(direct, key=local_name)
        flag = reader.one(node, SLIP.directional, required=False)
        if flag is MISSING:
            explicit[node] = None
        elif isinstance(flag, Literal) and isinstance(flag.toPython(), bool):
            explicit[node] = bool(flag.toPython())
        else:
            explicit[node] = None
            reader.fail(
                node,
                f"data type {local_name(node)}: slip:directional must be true or "
                f"false, found {show_node(flag)}",
            )
    return parents, explicit


def _ancestors(node: URIRef, parents: dict[URIRef, list[URIRef]]) -> set[URIRef]:
    """Every type ``node`` specialises, directly or not; contains ``node`` itself on a cycle."""
    seen: set[URIRef] = set()
    stack = list(parents.get(node, ()))
    while stack:
        current = stack.pop()
        if current in seen:
            continue
        seen.add(current)
        stack.extend(parents.get(current, ()))
    return seen
