"""What runs a perception graph: registered algorithms, their ports and typed parameters.

The knowledge base says what runs (§3.1 of the paper, RPSL): every processing component names
the algorithm that implements it (``slip:algorithm "force_projection"``), every grasp
controller the controller algorithm (``slip:algorithm "tighten_on_slip"``). An algorithm is
registered in code with its name, its port types and a typed parameter schema; a detector is
whatever graph of registered algorithms the ontology describes.

Algorithms come from installed packages through two Python entry-point groups, the way pytest
and rdflib take plugins: ``slipkb.algorithms`` (processing components) and
``slipkb.controllers`` (grasp controllers). slipkb's own (``slipkb.detectors.algorithms.
catalog``) are registered the same way, in slipkb's ``pyproject.toml``. Each entry point
names one :class:`Algorithm` or :class:`ControllerAlgorithm` object; the entry's name is the
algorithm's name. Loading a declaration imports nothing heavy: ``build`` is a
``"module:function"`` reference, imported only when a worker builds a detector.

A detector's parameters are stated on the detector (``slip:hasParameter``) in one namespace:
the union of the ``parameters`` of the algorithms in its graph and the ``output_parameters``
of the algorithm whose out port is the detector's output (the threshold that turns a continuous
signal into slip states, the hold-off between events). :func:`detector_schema` builds that
union, :func:`check_values` checks values against it (every problem, for ``slipkb validate``),
:func:`resolve` returns the typed values with the defaults filled in: what the service pushes
and what the worker runs, so no value is read twice or defaulted silently.

Nothing here imports numpy, rdflib or the web framework: the service checks a knowledge base
against the catalog without importing the detectors.
"""

from __future__ import annotations

import difflib
import importlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import entry_points
from types import MappingProxyType
from typing import Any, Literal

from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import Controller, Detector, KnowledgeBase, ParameterValue

ALGORITHM_GROUP = "slipkb.algorithms"
CONTROLLER_GROUP = "slipkb.controllers"

ParameterKind = Literal[
    "number", "integer", "vector3", "direction", "matrix3", "rotation", "string", "boolean"
]

#: How each kind reads in messages.
_KIND_WORDS: Mapping[str, str] = MappingProxyType(
    {
        "number": "a number",
        "integer": "an integer",
        "vector3": "a list of 3 numbers, e.g. ( 1.0 0.0 0.0 )",
        "direction": "a list of 3 numbers, not all 0, e.g. ( 1.0 0.0 0.0 )",
        "matrix3": "a 3x3 row-major matrix, e.g. "
        "( ( 1.0 0.0 0.0 ) ( 0.0 1.0 0.0 ) ( 0.0 0.0 1.0 ) )",
        "rotation": "a 3x3 row-major rotation matrix (orthonormal, determinant +1), e.g. "
        "( ( 1.0 0.0 0.0 ) ( 0.0 1.0 0.0 ) ( 0.0 0.0 1.0 ) )",
        "string": "a string",
        "boolean": "true or false",
    }
)


@dataclass(frozen=True)
class ParameterSpec:
    """One typed parameter of an algorithm.

    Attributes:
        name: The ``slip:parameterName``.
        kind: Its type; numbers are floats, integers ints, vectors and matrices tuples.
        doc: One line: what it does.
        unit: Its unit (``N``, ``s``, ``1`` for a ratio), empty where it has none.
        default: The value when the knowledge base gives none; None makes it required.
        minimum, maximum: Bounds of a number or integer (inclusive unless ``exclusive``).
        exclusive: The minimum itself is not allowed (``> 0`` rather than ``>= 0``).
    """

    name: str
    kind: ParameterKind
    doc: str
    unit: str = ""
    default: ParameterValue | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False

    @property
    def required(self) -> bool:
        return self.default is None

    def bounds(self) -> str:
        """``> 0``, ``0 .. 1``, ``>= 0`` or empty."""
        low = "" if self.minimum is None else f"{'>' if self.exclusive else '>='} {self.minimum:g}"
        if self.maximum is None:
            return low
        if self.minimum is None:
            return f"<= {self.maximum:g}"
        low_word = " (not the minimum)" if self.exclusive else ""
        return f"{self.minimum:g} .. {self.maximum:g}{low_word}"

    def describe(self) -> str:
        """``number in N, > 0, default 1.5``: what is valid, for messages and docs."""
        parts = [self.kind + (f" in {self.unit}" if self.unit else "")]
        if self.bounds():
            parts.append(self.bounds())
        parts.append("required" if self.required else f"default {_show(self.default)}")
        return ", ".join(parts)

    def check(self, value: ParameterValue) -> ParameterValue:
        """The value as its kind's Python type, or a ParameterError saying what is valid."""
        checked = _convert(self.kind, value)
        if checked is None:
            raise ParameterError(
                f"parameter {self.name!r} must be {_KIND_WORDS[self.kind]}, got {_show(value)}"
            )
        if isinstance(checked, int | float) and not isinstance(checked, bool):
            low, high = self.minimum, self.maximum
            below = low is not None and (checked <= low if self.exclusive else checked < low)
            if below or (high is not None and checked > high) or not math.isfinite(checked):
                unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
                raise ParameterError(
                    f"parameter {self.name!r} must be finite and {self.bounds()}{unit}, "
                    f"got {_show(value)}"
                )
        return checked


@dataclass(frozen=True)
class Algorithm:
    """A processing component's implementation: typed ports and parameters, how to build it.

    Attributes:
        name: What ``slip:algorithm`` names.
        doc: One line for ``slipkb algorithms`` and the guide.
        inputs: The data types of its in ports, one port per type.
        output: The data type of its one out port.
        parameters: What it reads wherever it sits in a graph.
        output_parameters: What it reads only when its out port is the detector's output.
        build: ``"module:function"`` (or the function): ``build(parameters, inputs)`` gets the
            resolved values and, per in-port data type, the upstream built node or the sensor
            (:class:`~slipkb.ontology.model.Sensor`) feeding it, and returns a streaming
            detector node (see ``slipkb.detectors.algorithms.graph``).
    """

    name: str
    doc: str
    inputs: tuple[str, ...]
    output: str
    parameters: tuple[ParameterSpec, ...] = ()
    output_parameters: tuple[ParameterSpec, ...] = ()
    build: str | Callable[..., Any] = ""

    def load(self) -> Callable[..., Any]:
        return _load_ref(self.build, f"algorithm {self.name}")


@dataclass(frozen=True)
class ControllerAlgorithm:
    """A grasp controller's implementation.

    Attributes:
        name: What a ``slip:GraspController``'s ``slip:algorithm`` names.
        doc: One line.
        input: The data type its in port takes (a detector's output of this type, or of one
            that specialises it, can feed it).
        parameters: Its typed parameters.
        build: ``"module:function"``: ``build(parameters, threshold)`` returns a controller;
            ``threshold`` is what a continuous input is read relative to (None for events).
    """

    name: str
    doc: str
    input: str
    parameters: tuple[ParameterSpec, ...] = ()
    build: str | Callable[..., Any] = ""

    def load(self) -> Callable[..., Any]:
        return _load_ref(self.build, f"controller algorithm {self.name}")


@dataclass(frozen=True)
class Catalog:
    """Every algorithm and controller algorithm installed, by name.

    ``problems`` are the entry points that could not be loaded (a broken plugin is reported,
    never silently dropped: a knowledge base that names it then fails ``slipkb validate``).
    """

    algorithms: Mapping[str, Algorithm]
    controllers: Mapping[str, ControllerAlgorithm]
    problems: tuple[str, ...] = ()

    def algorithm(self, name: str) -> Algorithm | None:
        return self.algorithms.get(name)

    def controller(self, name: str) -> ControllerAlgorithm | None:
        return self.controllers.get(name)


@lru_cache(maxsize=1)
def load_catalog() -> Catalog:
    """The installed algorithms (entry points read once per process)."""
    return catalog_of(
        entry_points(group=ALGORITHM_GROUP), entry_points(group=CONTROLLER_GROUP)
    )


def catalog_of(algorithm_entries: Iterable[Any], controller_entries: Iterable[Any]) -> Catalog:
    """A catalog from entry points (anything with ``name`` and ``load()``)."""
    problems: list[str] = []
    found: dict[str, dict[str, Any]] = {"algorithm": {}, "controller": {}}
    for kind, entries, cls in (
        ("algorithm", algorithm_entries, Algorithm),
        ("controller", controller_entries, ControllerAlgorithm),
    ):
        for entry in entries:
            where = f"entry point {entry.name!r} of {getattr(entry, 'group', kind)}"
            try:
                obj = entry.load()
            except Exception as exc:  # a broken plugin must not take slipkb down
                problems.append(f"{where}: cannot be loaded ({type(exc).__name__}: {exc})")
                continue
            if not isinstance(obj, cls):
                problems.append(f"{where}: is a {type(obj).__name__}, not a {cls.__name__}")
            elif obj.name != entry.name:
                problems.append(f"{where}: names {cls.__name__} {obj.name!r}; the names must agree")
            elif obj.name in found[kind]:
                problems.append(f"{where}: {kind} {obj.name!r} is registered twice")
            else:
                found[kind][obj.name] = obj
    return Catalog(
        MappingProxyType(dict(sorted(found["algorithm"].items()))),
        MappingProxyType(dict(sorted(found["controller"].items()))),
        tuple(problems),
    )


# --- a detector's and a controller's schema -----------------------------------------------------


def detector_schema(
    detector: Detector, kb: KnowledgeBase, catalog: Catalog | None = None
) -> dict[str, ParameterSpec]:
    """Every parameter the detector's graph reads, by name.

    Raises:
        ParameterError: a processing component names no registered algorithm, or two of its
            algorithms declare one name with different kinds or units.
    """
    catalog = catalog or load_catalog()
    specs: dict[str, ParameterSpec] = {}
    owners: dict[str, str] = {}
    for member in detector.components:
        component = kb.component(member)
        if component.kind != "processing":
            continue
        algorithm = catalog.algorithm(component.algorithm)
        if algorithm is None:
            raise ParameterError(unknown_algorithm(component.name, component.algorithm, catalog))
        own = list(algorithm.parameters)
        if member == detector.output_component:
            own += algorithm.output_parameters
        for spec in own:
            other = specs.get(spec.name)
            if other is not None and (other.kind, other.unit) != (spec.kind, spec.unit):
                raise ParameterError(
                    f"detector {detector.name}: parameter {spec.name!r} is {spec.describe()} for "
                    f"{algorithm.name} but {other.describe()} for {owners[spec.name]}; one "
                    "name must mean one thing in a graph"
                )
            if other is None:
                specs[spec.name] = spec
                owners[spec.name] = algorithm.name
    return dict(sorted(specs.items()))


def controller_schema(
    controller: Controller, catalog: Catalog | None = None
) -> dict[str, ParameterSpec]:
    """The controller algorithm's parameters, by name (ParameterError when unregistered)."""
    catalog = catalog or load_catalog()
    algorithm = catalog.controller(controller.algorithm)
    if algorithm is None:
        raise ParameterError(unknown_controller(controller.name, controller.algorithm, catalog))
    return {spec.name: spec for spec in algorithm.parameters}


def check_values(
    specs: Mapping[str, ParameterSpec], values: Mapping[str, ParameterValue]
) -> tuple[dict[str, ParameterValue], list[str]]:
    """The typed values with defaults filled in, and every problem (unknown, bad, missing).

    An unknown name is answered with the closest declared one ("did you mean"); a missing
    required one and a bad value say what is valid.
    """
    resolved: dict[str, ParameterValue] = {}
    problems: list[str] = []
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            close = difflib.get_close_matches(name, list(specs), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            problems.append(
                f"unknown parameter {name!r}{hint} (valid: {', '.join(specs) or 'none'})"
            )
            continue
        try:
            resolved[name] = spec.check(value)
        except ParameterError as exc:
            problems.append(f"{exc} ({spec.describe()})")
    for name, spec in specs.items():
        if name in resolved or name in values:
            continue
        if spec.default is None:
            problems.append(f"parameter {name!r} is missing ({spec.describe()}: {spec.doc})")
        else:
            resolved[name] = spec.default
    return dict(sorted(resolved.items())), problems


def resolve(
    specs: Mapping[str, ParameterSpec], values: Mapping[str, ParameterValue], where: str
) -> dict[str, ParameterValue]:
    """:func:`check_values`, raising one ParameterError naming ``where`` and every problem."""
    resolved, problems = check_values(specs, values)
    if problems:
        raise ParameterError(f"{where}: " + "; ".join(problems))
    return resolved


def detector_parameters(
    detector: Detector, kb: KnowledgeBase, catalog: Catalog | None = None
) -> dict[str, ParameterValue]:
    """The typed values the detector runs with (ParameterError naming it on any problem)."""
    schema = detector_schema(detector, kb, catalog)
    return resolve(schema, detector.parameters, f"detector {detector.name}")


def controller_parameters(
    controller: Controller, catalog: Catalog | None = None
) -> dict[str, ParameterValue]:
    """The typed values the controller runs with (ParameterError naming it on any problem)."""
    schema = controller_schema(controller, catalog)
    return resolve(schema, controller.parameters, f"controller {controller.name}")


def unknown_algorithm(component: str, algorithm: str, catalog: Catalog) -> str:
    return _unknown("processing component", component, "algorithm", algorithm, catalog.algorithms)


def unknown_controller(controller: str, algorithm: str, catalog: Catalog) -> str:
    return _unknown(
        "grasp controller", controller, "controller algorithm", algorithm, catalog.controllers
    )


def _unknown(what: str, name: str, kind: str, algorithm: str, known: Iterable[str]) -> str:
    known = list(known)
    if not algorithm:
        return (
            f"{what} {name} names no slip:algorithm; registered: {', '.join(known) or 'none'}"
        )
    close = difflib.get_close_matches(algorithm, known, n=1)
    hint = f" did you mean {close[0]!r}?" if close else ""
    return (
        f"{what} {name}: no {kind} {algorithm!r} is installed;{hint} registered: "
        f"{', '.join(known) or 'none'} (a plugin registers more through the "
        f"{ALGORITHM_GROUP if kind == 'algorithm' else CONTROLLER_GROUP} entry points)"
    )


# --- helpers ------------------------------------------------------------------------------------


def _load_ref(ref: str | Callable[..., Any], what: str) -> Callable[..., Any]:
    if callable(ref):
        return ref
    module, _, attr = ref.partition(":")
    if not module or not attr:
        raise ParameterError(f"{what}: build must be 'module:function', got {ref!r}")
    try:
        found = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ParameterError(f"{what}: cannot import its build {ref!r} ({exc})") from None
    if not callable(found):
        raise ParameterError(f"{what}: build {ref!r} is not callable")
    return found


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _convert(kind: ParameterKind, value: ParameterValue) -> ParameterValue | None:
    """``value`` as ``kind``'s type, or None when it is not one."""
    if kind == "number":
        return float(value) if _is_number(value) else None  # type: ignore[arg-type]
    if kind == "integer":
        if isinstance(value, float) and value.is_integer():
            return int(value)
        return value if isinstance(value, int) and not isinstance(value, bool) else None
    if kind == "boolean":
        return value if isinstance(value, bool) else None
    if kind == "string":
        return value if isinstance(value, str) else None
    if kind in ("vector3", "direction"):
        if not (isinstance(value, tuple) and len(value) == 3 and all(map(_is_number, value))):
            return None
        vector = tuple(float(v) for v in value)  # type: ignore[arg-type]
        if not all(map(math.isfinite, vector)):
            return None
        return None if kind == "direction" and not any(vector) else vector
    if not (isinstance(value, tuple) and len(value) == 3):  # matrix3, rotation
        return None
    rows = [
        tuple(float(v) for v in row)
        for row in value
        if isinstance(row, tuple) and len(row) == 3 and all(map(_is_number, row))
    ]
    if len(rows) != 3 or not all(math.isfinite(v) for row in rows for v in row):
        return None
    if kind == "rotation" and not _is_rotation(rows):
        return None
    return tuple(rows)


def _is_rotation(rows: list[tuple[float, ...]]) -> bool:
    """Orthonormal rows (R R^T = I within 1e-6) and determinant +1."""
    for i in range(3):
        for j in range(3):
            dot = sum(rows[i][k] * rows[j][k] for k in range(3))
            if abs(dot - (1.0 if i == j else 0.0)) > 1e-6:
                return False
    (a, b, c), (d, e, f), (g, h, k) = rows
    return a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g) > 0


def _show(value: object) -> str:
    if isinstance(value, tuple):
        return "(" + " ".join(_show(v) for v in value) + ")"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)
