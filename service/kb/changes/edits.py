"""What each edit does to the files: one function per kind of edit, on the shared Editor.

New triples go where the same kind of thing already is: a ranking beside that component's
other rankings (else beside the rankings of its kind, else beside its definition), a prototype
beside that motion's (else any) prototypes, a task context beside the other task contexts.
"""

from __future__ import annotations

from collections.abc import Mapping

from rdflib import Graph
from rdflib.namespace import DCTERMS, RDF, RDFS
from rdflib.term import BNode, Literal, Node, URIRef
from slipkb.service.kb.changes.cases_file import NONE
from slipkb.service.kb.changes.editor import Editor, article, listed, namespace
from slipkb.service.kb.changes.models import (
    AddCase,
    AddMotionPrototype,
    AddTaskContext,
    Change,
    RemoveCase,
    RemoveControllerRank,
    RemoveDetectorRank,
    RemoveMotionPrototype,
    SetControllerRank,
    SetDetectorRank,
    SetParameter,
)
from slipkb.service.kb.changes.turtle import remove_tree
from slipkb.service.kb.changes.values import decimal, fits, given_kind, value_kind, value_node
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP

#: The dcterms:source of a new ranking whose edit gave none (SHACL requires one).
DEFAULT_SOURCE = "unknown: set by a slipkb change without a source"

_COUNTS = {
    "false_positives": SLIP.falsePositives,
    "negative_trials": SLIP.negativeTrials,
    "true_positives": SLIP.truePositives,
    "positive_trials": SLIP.positiveTrials,
}
# What a ranking says about where it came from; a new source replaces all of it.
_ORIGIN = (DCTERMS.source, SLIP.provenance, SLIP.measuredOn, DCTERMS.created)


def apply_edit(ed: Editor, index: int, change: Change) -> None:
    """Apply edit number ``index``; what cannot be done goes to ``ed.problems``."""
    ed.start(index)
    match change:
        case SetDetectorRank() | RemoveDetectorRank():
            rank(ed, change, change.detector, "detector", change.motion, "motion")
        case SetControllerRank() | RemoveControllerRank():
            rank(ed, change, change.controller, "controller", change.task, "task")
        case SetParameter():
            set_parameter(ed, change)
        case AddMotionPrototype():
            add_prototype(ed, change)
        case RemoveMotionPrototype():
            remove_prototype(ed, change)
        case AddTaskContext():
            add_task(ed, change)
        case AddCase():
            add_case(ed, change)
        case RemoveCase():
            if not ed.cases.remove(change.name):
                valid = ", ".join(sorted(ed.cases.names())) or "none"
                ed.fail("name", "unknown_name",
                        f"no case {change.name!r} in {ed.cases.key}; valid: {valid}")


# --- rankings ----------------------------------------------------------------------------


def rank(
    ed: Editor,
    change: SetDetectorRank | RemoveDetectorRank | SetControllerRank | RemoveControllerRank,
    name: str,
    kind: str,
    context: str,
    context_field: str,
) -> None:
    """Set (create or replace) or remove the ranking of ``name``, a ``kind``, for ``context``."""
    names = ed.names()
    context_kind = f"{context_field} context"
    subject = ed.lookup(kind, kind, name, names[kind])
    target = ed.lookup(context_field, context_kind, context, names[context_field])
    if subject is None or target is None:
        return
    rankings = rankings_of(ed, subject)
    existing = [(key, node) for key, node, ctx in rankings if ctx == target]
    if isinstance(change, RemoveDetectorRank | RemoveControllerRank):
        if not existing:
            ranked = sorted({local_name(ctx) for _, _, ctx in rankings})
            ed.fail(
                context_field,
                "no_ranking",
                f"{name} has no ranking for {context_kind} {context!r} to remove; it is "
                f"ranked for: {', '.join(ranked) or '(nothing)'}",
            )
        for _, node in existing:
            ed.files.remove(node)
        return
    if existing:
        key, node = existing[0]
        # One ranking per component and context: a duplicate is replaced along with it.
        for _, extra in existing[1:]:
            ed.files.remove(extra)
    else:
        # Beside the component's other rankings, else beside the rankings of its kind (the
        # detector rankings have a file of their own, one a robot's measured ones replace),
        # else beside its definition.
        key = (rankings[0][0] if rankings
               else ranked_in(ed, names[kind]) or ed.files.home(subject))
        node = ed.fresh(namespace(subject), f"ranking_{name}_{context}")
    graph = ed.files.edit(key)
    if not existing:
        graph.add((node, RDF.type, SLIP.ContextRanking))
        graph.add((node, SLIP.rankedComponent, subject))
        graph.add((node, SLIP.forContext, target))
    graph.set((node, SLIP.rank, Literal(change.rank)))
    for field, prop in _COUNTS.items():
        # Merge-patch: left out keeps the value, null removes it, a number sets it.
        if field in change.model_fields_set:
            graph.remove((node, prop, None))
            value = getattr(change, field)
            if value is not None:
                graph.add((node, prop, Literal(value)))
    if change.source is not None or not existing:
        for prop in _ORIGIN:
            graph.remove((node, prop, None))
        graph.add((node, DCTERMS.source, Literal(change.source or DEFAULT_SOURCE)))


def ranked_in(ed: Editor, components: Mapping[str, URIRef]) -> str | None:
    """The file of the first ranking of any of ``components`` (those of one kind), or None."""
    members = set(components.values())
    for key, (_, _, component) in ed.files.triples((None, SLIP.rankedComponent, None)):
        if component in members:
            return key
    return None


def rankings_of(ed: Editor, subject: URIRef) -> list[tuple[str, URIRef, Node]]:
    """``(file, ranking, context)`` of every ranking of ``subject``."""
    found = []
    for key, (node, _, _) in ed.files.triples((None, SLIP.rankedComponent, subject)):
        if not isinstance(node, URIRef):
            continue  # a blank-node ranking is extraction's to refuse, not ours to edit
        for context in ed.files.graphs[key].objects(node, SLIP.forContext):
            found.append((key, node, context))
    return found


# --- parameters --------------------------------------------------------------------------


def set_parameter(ed: Editor, change: SetParameter) -> None:
    """Replace the ``slip:value`` of one existing parameter, keeping its kind."""
    names = ed.names()
    known = {**names["controller"], **names["detector"]}
    owner = ed.lookup("component", "detector or controller", change.component, known)
    if owner is None:
        return
    found = {
        str(name): (key, node)
        for key, (_, _, node) in ed.files.triples((owner, SLIP.hasParameter, None))
        for name in ed.files.graphs[key].objects(node, SLIP.parameterName)
    }
    if change.name not in found:
        ed.fail(
            "name",
            "unknown_name",
            f"{change.component} has no parameter {change.name!r}; valid: {listed(found)}",
        )
        return
    key, node = found[change.name]
    old = ed.files.graphs[key].value(node, SLIP.value)
    want, given = value_kind(ed.files.graphs[key], old), given_kind(change.value)
    # The parameter keeps its kind: a worker reads it as the kind it is in the files now.
    if not fits(want, given):
        ed.fail(
            "value",
            "value_type",
            f"{change.component}'s parameter {change.name!r} holds {article(want)}; "
            f"got {article(given)}: {change.value!r}",
        )
        return
    graph = ed.files.edit(key)
    if old is not None:
        graph.remove((node, SLIP.value, old))
        if isinstance(old, BNode) and (None, None, old) not in graph:
            remove_tree(graph, old)
    graph.add((node, SLIP.value, value_node(graph, change.value, number=want != "integer")))


# --- conceptual space --------------------------------------------------------------------


def add_prototype(ed: Editor, change: AddMotionPrototype) -> None:
    """A new ``slip:Prototype`` with one ``slip:coordinate`` per value given."""
    motion = ed.lookup("motion", "motion context", change.motion, ed.names()["motion"])
    prototypes = ed.files.instances(SLIP.Prototype)
    dimensions = ed.files.instances(SLIP.Dimension)
    if change.name in prototypes:
        ed.fail("name", "name_taken", f"a prototype {change.name!r} exists already")
    for dimension in change.values:
        if dimension not in dimensions:
            ed.fail(
                f"values.{dimension}",
                "unknown_name",
                f"unknown dimension {dimension!r}; valid: {listed(dimensions)}",
            )
    # Beside the same motion's prototypes, else any prototype, else the space.
    of_motion = [p for p in prototypes.values() if concept(ed, p) == motion]
    spaces = list(ed.files.instances(SLIP.ConceptualSpace).values())
    near = next(iter([*of_motion, *prototypes.values(), *spaces]), None)
    if near is None:
        ed.fail(
            "motion",
            "no_space",
            "the knowledge base has no slip:ConceptualSpace to add a prototype to",
        )
    if motion is None or near is None or not ed.ok():
        return
    found = new_subject(ed, near, change.name, SLIP.Prototype, change.label)
    if found is None:
        return
    graph, node = found
    graph.add((node, SLIP.prototypeOf, motion))
    for dimension, value in change.values.items():
        coordinate = BNode()
        graph.add((node, SLIP.coordinate, coordinate))
        graph.add((coordinate, SLIP.dimension, dimensions[dimension]))
        graph.add((coordinate, SLIP.value, decimal(value)))


def remove_prototype(ed: Editor, change: RemoveMotionPrototype) -> None:
    """Remove a prototype of the motion, with its coordinates."""
    motion = ed.lookup("motion", "motion context", change.motion, ed.names()["motion"])
    if motion is None:
        return
    prototypes = ed.files.instances(SLIP.Prototype)
    own = {n: p for n, p in prototypes.items() if concept(ed, p) == motion}
    if change.name in own:
        ed.files.remove(own[change.name])
        return
    other = concept(ed, prototypes[change.name]) if change.name in prototypes else None
    why = (
        f"that is a prototype of {local_name(other)}"
        if other is not None
        else f"its prototypes: {listed(own)}"
    )
    message = f"{change.motion} has no prototype {change.name!r}; {why}"
    ed.fail("name", "unknown_name", message)


def concept(ed: Editor, prototype: URIRef) -> Node | None:
    """The motion context a prototype is of (``slip:prototypeOf``), if it says one."""
    return next((o for _, (_, _, o) in ed.files.triples((prototype, SLIP.prototypeOf, None))), None)


# --- task contexts and cases -------------------------------------------------------------


def add_task(ed: Editor, change: AddTaskContext) -> None:
    """A new ``slip:TaskContext`` with its two costs."""
    names = ed.names()
    # Components, detectors, controllers and contexts share one name space in the rules.
    taken = [kind for kind, known in names.items() if change.name in known]
    if taken:
        what = {"task": "task context", "motion": "motion context"}.get(taken[0], taken[0])
        ed.fail(
            "name",
            "name_taken",
            f"{change.name!r} names a {what} already; a name must mean one thing",
        )
        return
    # Beside the other task contexts, else beside the motion contexts.
    near = next(iter([*names["task"].values(), *names["motion"].values()]), None)
    if near is None:
        ed.fail(
            "name",
            "no_home",
            "the knowledge base has no task or motion context to put a new task context beside",
        )
        return
    found = new_subject(ed, near, change.name, SLIP.TaskContext, change.label)
    if found is None:
        return
    graph, node = found
    graph.add((node, SLIP.missCost, Literal(change.miss_cost)))
    graph.add((node, SLIP.falseAlarmCost, Literal(change.false_alarm_cost)))


def new_subject(
    ed: Editor, near: URIRef, name: str, kind: URIRef, label: str
) -> tuple[Graph, URIRef] | None:
    """A new individual ``name`` of ``kind`` in the namespace and file of ``near`` (its graph
    and IRI), labelled when a label is given; None (a Problem) when the IRI is in use."""
    node = URIRef(namespace(near) + name)
    if ed.files.used(node):
        ed.fail("name", "name_taken", f"{name!r} ({node}) is in use already")
        return None
    graph = ed.files.edit(ed.files.home(near))
    graph.add((node, RDF.type, kind))
    if label:
        graph.add((node, RDFS.label, Literal(label)))
    return graph, node


def add_case(ed: Editor, change: AddCase) -> None:
    """A new decision case, appended to the cases file, whose names the files know."""
    names = ed.names()
    if change.name in ed.cases.names():
        ed.fail("name", "name_taken", f"a case {change.name!r} is in {ed.cases.key} already")
    ed.lookup("motion", "motion context", change.motion, names["motion"])
    ed.lookup("task", "task context", change.task, names["task"])
    for field in ("detector", "controller"):
        # "none": nothing may be selected (the cases file's convention).
        known = {NONE: URIRef(NONE), **names[field]}
        ed.lookup(field, field, getattr(change, field), known)
    for i, sensor in enumerate(change.sensors or ()):
        ed.lookup(f"sensors.{i}", "sensor", sensor, names["sensor"])
    if ed.ok():
        ed.cases.append(change)
