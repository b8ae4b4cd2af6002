"""The slipkb vocabulary as closed rdflib namespaces.

``SLIP`` lists every term of ``ontology/slipkb.ttl`` (classes, properties and the data-type
individuals); with ``_fail = True`` a misspelt term raises ``AttributeError`` instead of making a
new IRI. ``tests/test_ontology_load.py`` checks that this list and the Turtle file agree.

The individuals of a knowledge base (the robot, its detectors, contexts, ...) are data, not
vocabulary: ``COB`` (the paper's Care-O-bot 3) and ``MS`` (its motion space) are therefore open
namespaces, and code reads those names from the graph, never from here.
"""

from __future__ import annotations

from rdflib.namespace import DefinedNamespace, Namespace
from rdflib.term import URIRef

COB = Namespace("https://slipkb.org/cob3#")
MS = Namespace("https://slipkb.org/motion#")

#: The IRI of the vocabulary ontology itself.
SLIP_ONTOLOGY = URIRef("https://slipkb.org/ns")


class SLIP(DefinedNamespace):
    """Terms of ``https://slipkb.org/ns#``."""

    _NS = Namespace("https://slipkb.org/ns#")
    _fail = True

    # classes
    Component: URIRef
    Concept: URIRef
    ConceptualSpace: URIRef
    Connection: URIRef
    Context: URIRef
    ContextRanking: URIRef
    ContinuousController: URIRef
    ContinuousSlipDetector: URIRef
    ContinuousType: URIRef
    Coordinate: URIRef
    DataType: URIRef
    Dimension: URIRef
    DirectionalController: URIRef
    DirectionalSlipDetector: URIRef
    DirectionalType: URIRef
    Domain: URIRef
    GraphOutput: URIRef
    GraspController: URIRef
    InPort: URIRef
    MotionArbitration: URIRef
    MotionContext: URIRef
    OutPort: URIRef
    Parameter: URIRef
    PerceptionGraph: URIRef
    Port: URIRef
    PressureBasedDetector: URIRef
    ProcessingComponent: URIRef
    Prototype: URIRef
    Robot: URIRef
    Sensor: URIRef
    SensorComponent: URIRef
    SlipDetector: URIRef
    TactilePad: URIRef
    TaskContext: URIRef
    WrenchBasedDetector: URIRef

    # properties
    algorithm: URIRef
    cols: URIRef
    commandGrace: URIRef
    commanded: URIRef
    confirmWithin: URIRef
    consumesType: URIRef
    coordinate: URIRef
    dataType: URIRef
    device: URIRef
    dimension: URIRef
    directional: URIRef
    falseAlarmCost: URIRef
    falsePositives: URIRef
    forContext: URIRef
    fromComponent: URIRef
    fromPort: URIRef
    hasComponent: URIRef
    feature: URIRef
    hasConnection: URIRef
    hasDimension: URIRef
    hasDomain: URIRef
    hasOutput: URIRef
    hasPad: URIRef
    hasParameter: URIRef
    hasPort: URIRef
    hasSensor: URIRef
    index: URIRef
    inputPort: URIRef
    joint: URIRef
    measuredOn: URIRef
    missCost: URIRef
    negativeTrials: URIRef
    onContradiction: URIRef
    outputComponent: URIRef
    outputPort: URIRef
    padIndex: URIRef
    parameterName: URIRef
    positiveTrials: URIRef
    precedence: URIRef
    producesType: URIRef
    prototypeOf: URIRef
    provenance: URIRef
    providesType: URIRef
    rank: URIRef
    rankedComponent: URIRef
    rateHz: URIRef
    restContext: URIRef
    rows: URIRef
    specialises: URIRef
    toComponent: URIRef
    toPort: URIRef
    truePositives: URIRef
    value: URIRef
    weight: URIRef
    window: URIRef

    # data types (individuals of DataType)
    continuous_slip_signal: URIRef
    directional_slip_event: URIRef
    directional_slip_signal: URIRef
    joint_state: URIRef
    pressure_matrix: URIRef
    signed_slip_signal: URIRef
    slip_signal: URIRef
    unsigned_slip_signal: URIRef
    wrench: URIRef
