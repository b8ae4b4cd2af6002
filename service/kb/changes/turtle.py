"""The data Turtle files of a knowledge base, each parsed into its own graph and edited there.

Each file keeps its own graph so that an edit lands in one file and only that file is written
back; names are looked up across all of them, in their current (edited) state, so a later edit
can use what an earlier one added.

A file is written back as a patch of its own text (:mod:`.textpatch`): the objects that
changed are replaced where they are written, new subjects are new statements in the file's
style, removed ones lose their lines, and the comments and layout of everything else are kept.
When the difference is not one that module patches with certainty (or its patch does not
parse back to the edited graph), the whole file is written by rdflib's Turtle serializer
instead: its triples and prefixes survive, its comments and layout do not. Both outputs are
deterministic. The serializer's: subjects are in IRI order, rdflib orders predicates and
objects by their text, and blank nodes (parameters, coordinates, lists) are renamed first
after their content, because rdflib's own blank-node ids are random on every parse.
"""

from __future__ import annotations

from collections.abc import Iterator
from io import BytesIO
from pathlib import Path

from rdflib import Graph
from rdflib.namespace import DCTERMS, OWL, RDF, RDFS, XSD
from rdflib.plugins.serializers.turtle import TurtleSerializer
from rdflib.term import BNode, Node, URIRef
from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.service.kb.changes.textpatch import patch_text, same_graph
from slipkb.service.kb.files import read_kb_file
from slipkb.service.kb.loader import SHAPES_SUFFIX, local_name, ontology_files
from slipkb.service.kb.vocab import SLIP

# Bound when a file lacks them, so that triples an edit adds are written with these prefixes
# (rdflib would invent "ns1" for a predicate's namespace that has no prefix).
_PREFIXES: dict[str, str] = {
    "rdf": str(RDF),
    "rdfs": str(RDFS),
    "xsd": str(XSD),
    "dcterms": str(DCTERMS),
    "slip": str(SLIP._NS),
}


class TurtleFiles:
    """The ``*.ttl`` data files of ``kb_dir/ontology`` (not the shapes), by POSIX path.

    Attributes:
        graphs: ``ontology/<file>.ttl`` (relative to the knowledge-base folder) -> its graph,
            in file-name order.
    """

    def __init__(self, kb_dir: Path, ontology_dir: Path) -> None:
        self.graphs: dict[str, Graph] = {}
        self._text: dict[str, tuple[str, str]] = {}  # the file's text and base IRI, as read
        self._before: dict[str, Graph] = {}  # a copy of a file's graph before its first edit
        files, _ = ontology_files(ontology_dir)  # refused files are the gate's to report
        for path in files:
            if path.name.endswith(SHAPES_SUFFIX):
                continue  # shapes are not data: no name lives there
            key = path.relative_to(kb_dir).as_posix()
            graph = Graph(bind_namespaces="none")
            # The loader's base IRI, so relative IRIs resolve as the loader resolves them.
            base = path.resolve().as_uri()
            try:
                # Bytes decoded as they are (no newline translation): a patch keeps them.
                text = read_kb_file(path, kb_dir).decode("utf-8")
                graph.parse(data=text, format="turtle", publicID=base)
            except Exception as exc:  # rdflib raises BadSyntax and assorted others
                raise KnowledgeBaseError(
                    [Problem("turtle", f"cannot read the current file: {exc}", file=key)]
                ) from exc
            self.graphs[key] = graph
            self._text[key] = (text, base)

    def instances(self, *classes: URIRef) -> dict[str, URIRef]:
        """Local name -> IRI of every individual typed with one of ``classes`` (asserted)."""
        found: dict[str, URIRef] = {}
        for graph in self.graphs.values():
            for cls in classes:
                named = [n for n in graph.subjects(RDF.type, cls) if isinstance(n, URIRef)]
                for node in sorted(named):
                    found.setdefault(local_name(node), node)
        return dict(sorted(found.items()))

    def triples(
        self, pattern: tuple[Node | None, Node | None, Node | None]
    ) -> Iterator[tuple[str, tuple[Node, Node, Node]]]:
        """``(file, triple)`` for each triple of any file that matches ``pattern``."""
        for key, graph in self.graphs.items():
            for triple in sorted(graph.triples(pattern)):
                yield key, triple

    def home(self, node: URIRef) -> str:
        """The file that types ``node``, else the first where it is a subject.

        Raises:
            KeyError: no file says anything about ``node`` (callers look up named things).
        """
        for key, graph in self.graphs.items():
            if (node, RDF.type, None) in graph:
                return key
        for key, graph in self.graphs.items():
            if (node, None, None) in graph:
                return key
        raise KeyError(node)

    def used(self, node: URIRef) -> bool:
        """Whether any file says anything about ``node`` or refers to it."""
        return any((node, None, None) in g or (None, None, node) in g for g in self.graphs.values())

    def edit(self, key: str) -> Graph:
        """The graph of file ``key``, to be changed (and written back if it then differs)."""
        graph = self.graphs[key]
        if key not in self._before:
            # The same node objects, blank nodes too: the patch maps them onto the text.
            before = Graph(bind_namespaces="none")
            for prefix, namespace in graph.namespaces():
                before.bind(prefix, namespace)
            for triple in graph:
                before.add(triple)
            self._before[key] = before
        return graph

    def remove(self, node: URIRef) -> None:
        """Remove every statement about ``node``, with the blank nodes only it refers to."""
        for key, graph in self.graphs.items():
            if (node, None, None) in graph:
                remove_tree(self.edit(key), node)

    def changed(self) -> dict[str, bytes]:
        """The new text of every edited file whose triples (or prefixes) changed.

        A file is patched where the edits changed it (comments and layout kept), else
        written whole by :func:`serialize` (see the module docstring).
        """
        result = {}
        for key, before in self._before.items():
            after = self.graphs[key]
            same_prefixes = sorted(before.namespaces()) == sorted(after.namespaces())
            if same_prefixes and len(before) == len(after) and all(t in before for t in after):
                continue
            if same_prefixes and same_graph(before, after):
                continue  # other blank nodes for the same content (a list set to itself)
            text, base = self._text[key]
            patched = patch_text(text, base, before, after, _PREFIXES) if same_prefixes else None
            if patched is not None:
                result[key] = patched.encode("utf-8")
                continue
            after_text = serialize(after)
            if after_text != serialize(before):
                result[key] = after_text
        return result


def remove_tree(graph: Graph, node: Node) -> None:
    """Remove ``node``'s statements and, recursively, the blank nodes nothing else refers to."""
    for _, predicate, value in list(graph.triples((node, None, None))):
        graph.remove((node, predicate, value))
        if isinstance(value, BNode) and (None, None, value) not in graph:
            remove_tree(graph, value)


def serialize(graph: Graph) -> bytes:
    """``graph`` as UTF-8 Turtle, the same bytes for the same triples and prefixes."""
    out = Graph(bind_namespaces="none")
    for prefix, namespace in graph.namespaces():
        out.bind(prefix, namespace)
    bound = {str(namespace) for _, namespace in out.namespaces()}
    taken = {prefix for prefix, _ in out.namespaces()}
    for prefix, iri in _PREFIXES.items():
        if iri not in bound and prefix not in taken:
            out.bind(prefix, iri)
    names = _blank_names(graph)
    for s, p, o in graph:
        out.add((names.get(s, s), p, names.get(o, o)))
    stream = BytesIO()
    _Serializer(out).serialize(stream, encoding="utf-8")
    return stream.getvalue()


class _Serializer(TurtleSerializer):
    """rdflib's Turtle with the ontology header first and the other subjects in IRI order.

    rdflib orders subjects by how often they are referred to, so a new reference (a ranking
    of a new task context) would move a subject elsewhere in the file and blur the diff.
    """

    topClasses = [OWL.Ontology, RDFS.Class]  # noqa: RUF012 - rdflib's own class attribute

    def orderSubjects(self) -> list[Node]:
        subjects = super().orderSubjects()
        top = [s for s in subjects if s in self._topLevels]
        rest = sorted((isinstance(s, BNode), s) for s in subjects if s not in self._topLevels)
        return top + [s for _, s in rest]


def _blank_names(graph: Graph) -> dict[Node, BNode]:
    """A name for each blank node, in the order of what it says (then who refers to it)."""
    keys: dict[Node, str] = {}

    def content(node: Node, path: frozenset[Node]) -> str:
        if not isinstance(node, BNode):
            return node.n3()
        if node in keys:
            return keys[node]
        if node in path:
            return "[cycle]"
        inner = path | {node}
        text = (
            "["
            + ";".join(
                sorted(f"{p.n3()} {content(o, inner)}" for p, o in graph.predicate_objects(node))
            )
            + "]"
        )
        keys[node] = text
        return text

    blanks = {n for triple in graph for n in (triple[0], triple[2]) if isinstance(n, BNode)}

    def order(node: Node) -> tuple[str, list[str]]:
        referrers = sorted(
            f"{content(s, frozenset())} {p.n3()}" for s, p in graph.subject_predicates(node)
        )
        return content(node, frozenset()), referrers

    # Zero-padded, so that rdflib's ordering of the ids (as text) is this order.
    return {node: BNode(f"b{i:06d}") for i, node in enumerate(sorted(blanks, key=order))}
