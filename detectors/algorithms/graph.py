"""A detector composed from its perception graph: the knowledge base says what runs.

:func:`compose` walks the detector's graph back from its output port: a sensor is a leaf, a
processing component is built by its registered algorithm (``slip:algorithm``, looked up in
the catalog of :mod:`slipkb.ontology.algorithms`) from its resolved parameters and, per in-port
data type, what the graph connects there. A detector that reuses the registered algorithms
under a new name, with other parameters or another axis, needs no code; a plugin's algorithm
takes part the same way.

The result is a :class:`GraphDetector`: the output node under the detector's name, with what a
worker needs beside the samples: the threshold a grasp controller reads a continuous signal
relative to (None for an event output, whose events need none) and the threshold its reported
``value`` is compared with (for plots).
"""

from __future__ import annotations

from collections.abc import Mapping

from slipkb.detectors.algorithms.frames import Sample, SlipDetector, SlipOutput
from slipkb.ontology.algorithms import (
    Catalog,
    detector_parameters,
    detector_schema,
    load_catalog,
    resolve,
    unknown_algorithm,
)
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import Detector, KnowledgeBase, ParameterValue, Sensor

#: Output types that are slip events, not continuous signals.
EVENT_TYPES = frozenset({"directional_slip_event", "slip_event"})


class GraphDetector:
    """A composed detector: its output node under the detector's name."""

    def __init__(
        self,
        name: str,
        node: SlipDetector,
        output_type: str,
        parameters: Mapping[str, ParameterValue],
    ) -> None:
        self.name = name
        self.node = node
        self.output_type = output_type
        self.inputs = node.inputs
        #: The typed values it runs with (defaults filled in): what the push carried.
        self.parameters = dict(parameters)
        self.discrete = output_type in EVENT_TYPES
        self.threshold = None if self.discrete else _number(parameters, "threshold", name)
        #: What ``value`` is plotted against: the threshold, or the fusion's unsigned one.
        self.value_threshold = (
            _number(parameters, "tactile_threshold", name)
            if self.discrete and "tactile_threshold" in parameters
            else self.threshold or 1.0
        )

    def reset(self) -> None:
        self.node.reset()

    def feed(self, sample: Sample) -> SlipOutput | None:
        return self.node.feed(sample)

    def available(self, now: float) -> bool:
        return self.node.available(now)


def compose(
    detector: Detector,
    kb: KnowledgeBase,
    parameters: Mapping[str, ParameterValue] | None = None,
    catalog: Catalog | None = None,
) -> GraphDetector:
    """Build ``detector`` from its graph.

    Args:
        detector: The knowledge base's detector (its graph; its parameters unless given).
        kb: For the components, sensors and pads.
        parameters: Values to run with instead of the knowledge base's (a pushed decision's);
            checked against the graph's schema like the knowledge base's.
        catalog: The installed algorithms (default: the entry points).

    Raises:
        ParameterError: an unregistered algorithm, a bad parameter, or a graph the algorithms
            cannot be wired into; nothing is built then.
    """
    catalog = catalog or load_catalog()
    where = f"detector {detector.name}"
    if parameters is None:
        values = detector_parameters(detector, kb, catalog)
    else:
        values = resolve(detector_schema(detector, kb, catalog), parameters, where)
    feeds: dict[str, list[tuple[str, str]]] = {}
    for c in detector.connections:
        feeds.setdefault(c.target, []).append((c.target_port, c.source))
    built: dict[str, SlipDetector] = {}

    def build(name: str, path: tuple[str, ...]) -> SlipDetector | Sensor:
        if name in path:
            raise ParameterError(f"{where}: its graph has a cycle through {name}")
        component = kb.component(name)
        if component.kind == "sensor":
            return kb.sensor(name)
        if name in built:
            raise ParameterError(
                f"{where}: {name}'s output feeds two components; a node feeds one consumer"
            )
        algorithm = catalog.algorithm(component.algorithm)
        if algorithm is None:
            message = unknown_algorithm(name, component.algorithm, catalog)
            raise ParameterError(f"{where}: {message}")
        inputs: dict[str, SlipDetector | Sensor] = {}
        for port_name, source in feeds.get(name, []):
            port = component.port(port_name)
            assert port is not None  # extraction keeps only connections between known ports
            inputs[port.data_type] = build(source, (*path, name))
        own = {s.name for s in algorithm.parameters}
        if name == detector.output_component:
            own |= {s.name for s in algorithm.output_parameters}
        try:
            node = algorithm.load()({k: v for k, v in values.items() if k in own}, inputs)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        built[name] = node
        return node

    root = build(detector.output_component, ())
    if isinstance(root, Sensor):
        raise ParameterError(f"{where}: its output is a sensor; a detector's output is processed")
    return GraphDetector(detector.name, root, detector.output_type, values)


def _number(parameters: Mapping[str, ParameterValue], key: str, where: str) -> float:
    value = parameters.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(
            f"detector {where}: its output is a continuous signal, so it needs a numeric "
            f"{key!r} (the grasp controller reads the signal relative to it)"
        )
    return float(value)
