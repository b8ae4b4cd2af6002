"""OWL 2 consistency and classification with HermiT, through owlready2.

Each call works in its own temporary folder and its own owlready2 ``World`` (an in-memory
quadstore), so nothing leaks between runs or into owlready2's default world:

1. the loaded graph is written as N-Triples into the temporary folder, without ``owl:imports``
   (owlready2 would try to fetch them) and without list-valued ``slip:value`` annotations
   (parameter vectors and matrices: plain RDF lists that OWL 2 DL cannot type and that carry
   no class meaning);
2. a fresh World loads that file by its ``file://`` IRI;
3. ``sync_reasoner_hermit`` runs HermiT (a Java process, about 1-2 s) and writes the entailed
   types back into the World;
4. every named individual's entailed classes are compared with what was asserted before.

HermiT needs Java; without it the result has a clear Problem instead of a traceback.
The Pellet bundled with owlready2 0.50/0.51 needs Java 25 and is not used.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from rdflib import Graph
from rdflib.namespace import OWL, RDF, RDFS
from rdflib.term import BNode, Node, URIRef
from slipkb.ontology.errors import Problem
from slipkb.service.kb.loader import LoadedGraph, local_name
from slipkb.service.kb.vocab import SLIP

#: rdf:type objects that make a subject a vocabulary term, not an individual.
_SCHEMA_TYPES = frozenset(
    {
        OWL.Class,
        OWL.ObjectProperty,
        OWL.DatatypeProperty,
        OWL.AnnotationProperty,
        OWL.FunctionalProperty,
        OWL.TransitiveProperty,
        OWL.Ontology,
        OWL.AllDisjointClasses,
        OWL.Restriction,
        RDF.Property,
        RDFS.Class,
    }
)


@dataclass(frozen=True)
class ReasonerResult:
    """What HermiT said about the knowledge base.

    Attributes:
        consistent: True or False as HermiT found; None when the reasoner could not run (then
            ``problems`` says why).
        problems: ``check="owl"`` Problems: inconsistency, Java missing, HermiT errors.
        inferred: For each named individual, the named classes (local names) the reasoner
            entails beyond
            the asserted ones (and their asserted super classes), e.g.
            ``inferred["force_slip_detector"]`` contains ``"DirectionalSlipDetector"``. Keys
            are local names; a local name used by two IRIs (``cob:hold`` and ``ms:hold``) is
            keyed by the full IRIs instead.
        classes: For each named individual, every named class it belongs to after reasoning
            (asserted and inferred, with super classes; ``Thing`` left out), keyed as above.
        seconds: Wall time of the whole run (export, load, HermiT).
    """

    consistent: bool | None
    problems: tuple[Problem, ...] = ()
    inferred: Mapping[str, frozenset[str]] = field(default_factory=lambda: MappingProxyType({}))
    classes: Mapping[str, frozenset[str]] = field(default_factory=lambda: MappingProxyType({}))
    seconds: float = 0.0


#: Seconds HermiT may run before it is killed (the shipped ontology takes 1-3 s).
DEFAULT_TIMEOUT_S = 120.0


def classify(loaded: LoadedGraph, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> ReasonerResult:
    """Check OWL consistency and classify every named individual with HermiT.

    Args:
        loaded: The result of :func:`slipkb.service.kb.loader.load_graph`.
        timeout_s: HermiT's Java process is killed after this many seconds (a Problem says so).

    Returns:
        The result; never raises for a reasoner failure (see ``ReasonerResult.problems``).
    """
    started = time.perf_counter()
    import owlready2  # imported here: it is slow to import and only `validate` needs it

    def done(consistent: bool | None, *problems: Problem, **kwargs: Any) -> ReasonerResult:
        return ReasonerResult(
            consistent=consistent,
            problems=tuple(problems),
            seconds=time.perf_counter() - started,
            **kwargs,
        )

    java = shutil.which(owlready2.JAVA_EXE)
    if java is None:
        return done(
            None,
            Problem(
                check="owl",
                message=(
                    f"Java not found (looked for {owlready2.JAVA_EXE!r} on PATH): the HermiT "
                    "reasoner needs a Java runtime; install one (e.g. apt-get install "
                    "default-jre-headless) or run the other checks without the OWL reasoner"
                ),
            ),
        )
    individuals = _individuals(loaded.graph)
    with tempfile.TemporaryDirectory(prefix="slipkb-owl-") as folder:
        path = Path(folder) / "knowledge_base.nt"
        _reasoner_graph(loaded.graph).serialize(path, format="nt", encoding="utf-8")
        world = owlready2.World()
        try:
            world.get_ontology(path.as_uri()).load()
            before = {iri: _named_classes(world, iri) for iri in individuals}
            try:
                _run_hermit(owlready2, world, timeout_s)
            except subprocess.TimeoutExpired:
                return done(
                    None,
                    Problem(
                        check="owl",
                        message=f"HermiT did not finish within {timeout_s:g} s and was stopped",
                    ),
                )
            except owlready2.OwlReadyInconsistentOntologyError:
                return done(
                    False,
                    Problem(
                        check="owl",
                        message=(
                            "HermiT: the ontology is inconsistent. Typical causes: an individual "
                            "in two disjoint classes (a port that is both slip:InPort and "
                            "slip:OutPort, a sensor that is also a processing component, a "
                            "context that is both a motion and a task context), two values of a "
                            "functional property (two slip:dataType of one port), or a value "
                            "outside a range (slip:rank must be a positive integer)"
                        ),
                    ),
                )
            except (owlready2.OwlReadyJavaError, OSError) as exc:
                return done(
                    None,
                    Problem(check="owl", message=f"HermiT could not run: {exc}".strip()),
                )
            after = {iri: _named_classes(world, iri) for iri in individuals}
        finally:
            world.close()
    keys = _keys(individuals)
    inferred = {keys[iri]: frozenset(after[iri] - before[iri]) for iri in individuals}
    classes = {keys[iri]: frozenset(after[iri]) for iri in individuals}
    return done(
        True,
        inferred=MappingProxyType(inferred),
        classes=MappingProxyType(classes),
    )


def _run_hermit(owlready2: Any, world: Any, timeout_s: float) -> None:
    """``sync_reasoner_hermit`` with a time limit on its Java process.

    owlready2 passes its module-level ``_subprocess_kargs`` to ``subprocess.check_output``;
    a ``timeout`` there makes subprocess kill HermiT and raise ``TimeoutExpired``. The key is
    removed again afterwards, so other owlready2 users see no change.
    """
    kwargs: dict[str, Any] = owlready2.reasoning._subprocess_kargs
    kwargs["timeout"] = timeout_s
    try:
        owlready2.sync_reasoner_hermit(world, infer_property_values=False, debug=0)
    finally:
        kwargs.pop("timeout", None)


def _reasoner_graph(graph: Graph) -> Graph:
    """The graph HermiT sees: no owl:imports, no list-valued slip:value annotations."""
    dropped: set[Node] = set()
    for value in graph.objects(None, SLIP.value):
        stack: list[Node] = [value] if isinstance(value, BNode) else []
        while stack:
            node = stack.pop()
            if node in dropped:
                continue
            dropped.add(node)
            stack.extend(o for o in graph.objects(node, None) if isinstance(o, BNode))
    out = Graph()
    for subject, predicate, obj in graph:
        if predicate == OWL.imports or subject in dropped:
            continue
        if predicate == SLIP.value and obj in dropped:
            continue
        out.add((subject, predicate, obj))
    return out


def _individuals(graph: Graph) -> list[str]:
    types: dict[Node, set[Node]] = defaultdict(set)
    for subject, cls in graph.subject_objects(RDF.type):
        types[subject].add(cls)
    return sorted(
        str(s)
        for s, cs in types.items()
        if isinstance(s, URIRef) and not cs & _SCHEMA_TYPES and cs - {OWL.NamedIndividual}
    )


def _named_classes(world: Any, iri: str) -> set[str]:
    entity = world[iri]
    if entity is None:
        return set()
    return {
        local_name(c.iri)
        for c in entity.INDIRECT_is_a
        if hasattr(c, "iri") and str(c.iri) != str(OWL.Thing)
    }


def _keys(individuals: list[str]) -> dict[str, str]:
    count: dict[str, int] = defaultdict(int)
    for iri in individuals:
        count[local_name(iri)] += 1
    return {iri: local_name(iri) if count[local_name(iri)] == 1 else iri for iri in individuals}
