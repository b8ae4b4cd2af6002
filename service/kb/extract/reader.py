"""The shared reader of extraction: triple look-ups that report what is wrong instead of raising.

Plain triple look-ups only (rdflib's SPARQL costs milliseconds per query). Every missing or
malformed statement becomes a Problem naming the subject IRI and its file and line; the reader
collects all of them, so the extraction modules keep going after a mistake and a knowledge
engineer sees every mistake in one run.
"""

from __future__ import annotations

from collections import defaultdict
from decimal import Decimal
from typing import Any

from rdflib import Graph
from rdflib.namespace import RDF, RDFS
from rdflib.term import BNode, Literal, Node, URIRef
from slipkb.ontology.errors import Problem
from slipkb.service.kb.loader import LoadedGraph, local_name, show_node

#: What :meth:`Reader.one` returns for a missing or repeated value (None could be a value).
MISSING = object()


class Reader:
    """One pass over the graph; collects Problems instead of stopping at the first.

    Attributes:
        loaded: The loaded graph being read; it locates each Problem at its file and line.
        graph: ``loaded.graph``, the data triples.
        problems: Every Problem found so far, in the order found.
        bad_ports: Ports already reported as malformed.
        types: The ``rdf:type`` classes of every subject, looked up once.
    """

    def __init__(self, loaded: LoadedGraph) -> None:
        self.loaded = loaded
        self.graph: Graph = loaded.graph
        self.problems: list[Problem] = []
        # Ports already reported as malformed, so a connection using one is not reported again.
        self.bad_ports: set[str] = set()
        self.types: dict[Node, set[Node]] = defaultdict(set)
        for subject, cls in self.graph.subject_objects(RDF.type):
            self.types[subject].add(cls)

    def fail(self, subject: Node, message: str, check: str = "extract") -> None:
        """Record a Problem about ``subject``, located where the subject is defined."""
        self.problems.append(self.loaded.problem(check, message, subject))

    def instances(self, *classes: URIRef) -> list[URIRef]:
        """The IRIs typed with any of ``classes``, sorted by local name (blank nodes fail)."""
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
        """Whether ``node`` is typed with any of ``classes`` (asserted types only)."""
        return any(cls in self.types.get(node, ()) for cls in classes)

    def one(self, subject: Node, prop: URIRef, *, required: bool = True) -> Any:
        """The single value of ``subject prop``.

        Args:
            subject: The node the statement is about.
            prop: The property.
            required: Whether a missing value is a Problem (more than one always is).

        Returns:
            The value, or :data:`MISSING` when there is none or more than one.
        """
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
        return MISSING

    def one_iri(self, subject: Node, prop: URIRef, *, required: bool = True) -> URIRef | None:
        """Like :meth:`one`, but the value must be an IRI; None when it is missing or not."""
        value = self.one(subject, prop, required=required)
        if value is MISSING:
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
        """Like :meth:`one`, but an integer literal (not a boolean) of at least ``minimum``."""
        value = self.one(subject, prop, required=required)
        if value is MISSING:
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
        """Like :meth:`one`, but a numeric literal, as a float."""
        value = self.one(subject, prop, required=required)
        if value is MISSING:
            return None
        number = as_number(value)
        if number is None:
            self.fail(
                subject,
                f"{self.describe(subject)}: slip:{local_name(prop)} must be a "
                f"number, found {show_node(value)}",
            )
        return number

    def text(self, subject: Node, prop: URIRef) -> str:
        """The first (sorted, so stable) literal of ``subject prop``, or "" when there is none."""
        values = sorted(str(v) for v in self.graph.objects(subject, prop) if isinstance(v, Literal))
        return values[0] if values else ""

    def label(self, subject: Node) -> str:
        """The ``rdfs:label`` of ``subject``, or ""."""
        return self.text(subject, RDFS.label)

    def describe(self, node: Node) -> str:
        """A name for messages: the local name, or for a blank node its type and owner."""
        if isinstance(node, URIRef):
            return local_name(node)
        kinds = sorted(local_name(t) for t in self.types.get(node, ()))
        owner = self.loaded.owner(node) if isinstance(node, BNode) else None
        what = f"a {kinds[0]}" if kinds else "a blank node"
        return f"{what} of {local_name(owner)}" if owner is not None else what


def as_number(node: Node) -> float | None:
    """A numeric literal as a float; None for anything else (booleans included)."""
    if not isinstance(node, Literal):
        return None
    value = node.toPython()
    if isinstance(value, bool) or not isinstance(value, int | float | Decimal):
        return None
    return float(value)
