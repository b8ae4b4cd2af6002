"""The knowledge base against the installed algorithms: what it says runs is there and fits.

Checked when a knowledge base loads (``slipkb validate``, every reload and live edit), against
the installed algorithms (:mod:`slipkb.ontology.algorithms`, the ``slipkb.algorithms`` and
``slipkb.controllers`` entry points), so a mistake is caught before any robot sees it:

* ``[algorithm]`` every processing component names a registered algorithm whose port types
  are the component's (in ports one per input type, the one out port its output type); every
  grasp controller names a registered controller algorithm that takes its input port's type;
  a plugin that cannot be loaded is reported;
* ``[parameters]`` every detector's parameters against the schema of its graph (the union of
  its algorithms' parameters, and the output algorithm's output parameters), every
  controller's against its algorithm's: an unknown name (with "did you mean"), a wrong type, a
  value out of bounds, a missing one without default, each at the parameter's own line.

Nothing here imports the detectors: the catalog holds declarations, not numpy code.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable

from slipkb.ontology.algorithms import (
    Catalog,
    check_values,
    controller_schema,
    detector_schema,
    load_catalog,
    unknown_algorithm,
    unknown_controller,
)
from slipkb.ontology.errors import ParameterError, Problem
from slipkb.ontology.model import KnowledgeBase

#: ``name -> (file, line)`` of a subject, or None.
Locate = Callable[[str], "tuple[str, int] | None"]
#: ``(file, line, parameter) -> line`` of the parameter inside the subject's block.
ParameterLine = Callable[[str, int, str], int]


def installed_problems(
    kb: KnowledgeBase,
    locate: Locate | None = None,
    catalog: Catalog | None = None,
    parameter_line: ParameterLine | None = None,
) -> list[Problem]:
    """Every problem of the knowledge base's link to the installed algorithms, located."""
    catalog = catalog or load_catalog()
    problems = [Problem("algorithm", message) for message in catalog.problems]

    def at(check: str, subject: str, message: str, parameter: str | None = None) -> Problem:
        where = locate(subject) if locate else None
        if where is None:
            return Problem(check, message, subject=subject)
        line = where[1]
        if parameter is not None and parameter_line is not None:
            line = parameter_line(where[0], line, parameter)
        return Problem(check, message, file=where[0], line=line, subject=subject)

    broken: set[str] = set()
    for component in kb.components:
        if component.kind != "processing":
            continue
        algorithm = catalog.algorithm(component.algorithm)
        if algorithm is None:
            broken.add(component.name)
            message = unknown_algorithm(component.name, component.algorithm, catalog)
            problems.append(at("algorithm", component.name, message))
            continue
        ins = Counter(p.data_type for p in component.ports if p.direction == "in")
        outs = Counter(p.data_type for p in component.ports if p.direction == "out")
        if ins != Counter(algorithm.inputs) or outs != Counter([algorithm.output]):
            broken.add(component.name)
            problems.append(at("algorithm", component.name, (
                f"processing component {component.name} runs {algorithm.name}, whose ports "
                f"are in {_types(algorithm.inputs)}, out {_types([algorithm.output])}; "
                f"{component.name}'s are in {_types(ins.elements())}, out "
                f"{_types(outs.elements())}"
            )))

    for detector in kb.detectors:
        if broken.intersection(detector.components):
            continue  # its algorithms are reported; its schema is not known
        try:
            schema = detector_schema(detector, kb, catalog)
        except ParameterError as exc:
            problems.append(at("parameters", detector.name, str(exc)))
            continue
        _, found = check_values(schema, detector.parameters)
        for message in found:
            name = _parameter_of(message)
            problems.append(
                at("parameters", detector.name, f"detector {detector.name}: {message}", name)
            )

    for controller in kb.controllers:
        runs = catalog.controller(controller.algorithm)
        if runs is None:
            message = unknown_controller(controller.name, controller.algorithm, catalog)
            problems.append(at("algorithm", controller.name, message))
            continue
        if controller.input_type != runs.input:
            problems.append(at("algorithm", controller.name, (
                f"grasp controller {controller.name} runs {runs.name}, which takes "
                f"{runs.input}; its input port {controller.input_port} says "
                f"{controller.input_type}"
            )))
        _, found = check_values(controller_schema(controller, catalog), controller.parameters)
        for message in found:
            problems.append(at(
                "parameters", controller.name, f"controller {controller.name}: {message}",
                _parameter_of(message),
            ))
    return problems


def parameter_line_in(read: Callable[[str], str]) -> ParameterLine:
    """A :data:`ParameterLine` over file texts (``read(file) -> text``): the first line at or
    after the subject's that names the parameter; the subject's line when there is none
    (a missing parameter is the subject's mistake)."""

    def line_of(file: str, line: int, parameter: str) -> int:
        try:
            lines = read(file).splitlines()
        except OSError:
            return line
        pattern = re.compile(r'slip:parameterName\s+"' + re.escape(parameter) + '"')
        for number in range(line, len(lines) + 1):
            text = lines[number - 1]
            if pattern.search(text):
                return number
            if number > line and re.match(r"\S", text) and not text.startswith("#"):
                break  # the next subject's block: the parameter is not stated here
        return line

    return line_of


def _parameter_of(message: str) -> str | None:
    found = re.match(r"(?:unknown )?parameter '([^']+)'", message)
    return found.group(1) if found else None


def _types(types: object) -> str:
    listed = sorted(types)  # type: ignore[call-overload]
    return "(" + ", ".join(listed) + ")" if listed else "(none)"
