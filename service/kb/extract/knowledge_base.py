"""Read a loaded graph into the frozen :class:`~slipkb.ontology.model.KnowledgeBase`.

Every missing or malformed statement becomes a Problem naming the subject IRI and its file and
line; all of them are collected and raised together as one :class:`KnowledgeBaseError`, so a
knowledge engineer sees every mistake in one run.

What extraction checks is what it needs to build the values (a port has exactly one direction
and one known data type, a rank is an integer, a parameter value is a number, a string or a
list of numbers, ...). Relations between values (port types of connections, graph shape,
rankings naming known contexts, duplicate ranks, coverage) are checked later by the ASP
consistency rules.

This module only composes the parts, each in its own module and all sharing one
:class:`~slipkb.service.kb.extract.reader.Reader`: data types (``extract_types``), ports,
components and sensors (``extract_components``), detectors (``extract_graphs``), their and the
controllers' parameters (``extract_parameters``), controllers (``extract_controllers``),
contexts and rankings (``extract_contexts``), the conceptual space (``extract_space``), robots
and name uniqueness (``extract_robots``). The order of the parts is the order of the Problems.
"""

from __future__ import annotations

from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.kb.extract.components import components as read_components
from slipkb.service.kb.extract.components import sensors as read_sensors
from slipkb.service.kb.extract.contexts import motion_arbitration as read_arbitration
from slipkb.service.kb.extract.contexts import motion_contexts as read_motion_contexts
from slipkb.service.kb.extract.contexts import rankings as read_rankings
from slipkb.service.kb.extract.contexts import task_contexts as read_task_contexts
from slipkb.service.kb.extract.controllers import controllers as read_controllers
from slipkb.service.kb.extract.data_types import data_types as read_data_types
from slipkb.service.kb.extract.graphs import detectors as read_detectors
from slipkb.service.kb.extract.reader import Reader
from slipkb.service.kb.extract.robots import robots as read_robots
from slipkb.service.kb.extract.robots import unique_across, unique_names
from slipkb.service.kb.extract.space import conceptual_space
from slipkb.service.kb.loader import LoadedGraph


def extract(loaded: LoadedGraph) -> KnowledgeBase:
    """Read everything the ontology says into a :class:`KnowledgeBase`.

    Args:
        loaded: The result of :func:`slipkb.service.kb.loader.load_graph`.

    Returns:
        The frozen knowledge base; every tuple is sorted by name, so equal graphs give equal
        knowledge bases.

    Raises:
        KnowledgeBaseError: With one located Problem per missing or malformed statement.
    """
    reader = Reader(loaded)
    data_types = read_data_types(reader)
    known_types = {t.name for t in data_types}
    components = read_components(reader, known_types)
    sensors = read_sensors(reader)
    detectors = read_detectors(reader, {c.name: c for c in components})
    controllers = read_controllers(reader, known_types)
    motion_contexts = read_motion_contexts(reader)
    task_contexts = read_task_contexts(reader)
    detector_rankings, controller_rankings = read_rankings(
        reader, {d.name for d in detectors}, {c.name for c in controllers}
    )
    space = conceptual_space(reader, {m.name for m in motion_contexts})
    arbitration = read_arbitration(reader, {m.name for m in motion_contexts})
    robots = read_robots(reader)
    unique_names(
        reader,
        [
            ("data type", data_types),
            ("component", components),
            ("detector", detectors),
            ("controller", controllers),
            ("motion context", motion_contexts),
            ("task context", task_contexts),
            ("robot", robots),
        ],
    )
    unique_across(reader, [*components, *detectors, *controllers, *motion_contexts, *task_contexts])
    kb = KnowledgeBase(
        data_types=data_types,
        components=components,
        sensors=sensors,
        detectors=detectors,
        controllers=controllers,
        motion_contexts=motion_contexts,
        task_contexts=task_contexts,
        detector_rankings=detector_rankings,
        controller_rankings=controller_rankings,
        conceptual_space=space,
        robots=robots,
        sources=loaded.sources,
        motion_arbitration=arbitration,
    )
    if reader.problems:
        raise KnowledgeBaseError(reader.problems)
    return kb
