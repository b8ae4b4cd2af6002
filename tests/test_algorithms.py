"""The algorithm registry: the contract every registered algorithm and controller keeps, a
detector composed in Turtle from registered algorithms (no Python), and a plugin package."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from kb_fixtures import copy_kb, edit
from slipkb.detectors.algorithms.controllers import make_controller
from slipkb.detectors.algorithms.frames import SlipDetector
from slipkb.detectors.algorithms.graph import compose
from slipkb.detectors.algorithms.params import TactileParameters, pads_of
from slipkb.detectors.algorithms.registry import build_detector
from slipkb.detectors.algorithms.tactile import TactileSlipDetector
from slipkb.ontology import algorithms
from slipkb.ontology.algorithms import ParameterSpec, check_values, load_catalog, resolve
from slipkb.ontology.errors import ControllerError, ParameterError
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.engine.validate import check_kb
from test_detector_registry import recording, samples

CATALOG = load_catalog()
ALGORITHMS = sorted(CATALOG.algorithms)
CONTROLLERS = sorted(CATALOG.controllers)


@pytest.fixture(scope="module")
def kb(snapshot: Snapshot) -> KnowledgeBase:
    return snapshot.kb


def every_spec() -> list[tuple[str, ParameterSpec]]:
    found = []
    for a in CATALOG.algorithms.values():
        found += [(a.name, s) for s in (*a.parameters, *a.output_parameters)]
    for c in CATALOG.controllers.values():
        found += [(c.name, s) for s in c.parameters]
    return found


SPECS = every_spec()


def wrong_kind(spec: ParameterSpec) -> object:
    """A value of another kind than ``spec``'s."""
    return "fast" if spec.kind != "string" else 1.0


def out_of_bounds(spec: ParameterSpec) -> float | None:
    if spec.minimum is not None:
        return spec.minimum - 1.0 if not spec.exclusive else spec.minimum
    if spec.maximum is not None:
        return spec.maximum + 1.0
    return None


# --- contract over the registry -----------------------------------------------------------------


def test_the_catalog_loads_every_builtin_through_its_entry_points() -> None:
    assert CATALOG.problems == ()
    assert ALGORITHMS == ["force_projection", "slip_fusion", "tactile_flow"]
    assert CONTROLLERS == ["force_minimising", "release_on_slip_up", "tighten_on_slip"]


@pytest.mark.parametrize("name", ALGORITHMS)
def test_an_algorithm_has_known_port_types_and_a_build(name: str, kb: KnowledgeBase) -> None:
    algorithm = CATALOG.algorithms[name]
    types = {t.name for t in kb.data_types}
    assert set(algorithm.inputs) <= types and algorithm.output in types
    assert len(set(algorithm.inputs)) == len(algorithm.inputs)  # one port per type
    assert callable(algorithm.load())
    assert algorithm.doc


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_controller_algorithm_builds_with_its_defaults(name: str, kb: KnowledgeBase) -> None:
    algorithm = CATALOG.controllers[name]
    assert algorithm.input in {t.name for t in kb.data_types}
    ctl = make_controller(name, threshold=1.0)
    values = resolve({s.name: s for s in algorithm.parameters}, {}, name)
    assert ctl.parameters == values  # type: ignore[attr-defined]


@pytest.mark.parametrize(("owner", "spec"), SPECS, ids=[f"{o}.{s.name}" for o, s in SPECS])
def test_schema_round_trip_defaults_and_refusals(owner: str, spec: ParameterSpec) -> None:
    assert spec.doc and spec.describe()
    if spec.default is not None:
        assert spec.check(spec.default) == spec.default  # the default is valid and kept
    resolved, problems = check_values({spec.name: spec}, {})
    if spec.required:
        assert problems and spec.name in problems[0] and "missing" in problems[0]
    else:
        assert resolved == {spec.name: spec.default} and not problems
    with pytest.raises(ParameterError, match=spec.name):
        spec.check(wrong_kind(spec))  # type: ignore[arg-type]
    bad = out_of_bounds(spec)
    if bad is not None:
        with pytest.raises(ParameterError, match=spec.name):
            spec.check(bad)


def test_an_unknown_parameter_is_answered_with_the_closest_name() -> None:
    schema = {s.name: s for s in CATALOG.algorithms["force_projection"].parameters}
    _, problems = check_values(schema, {"tare_sample": 25})
    assert problems == [
        "unknown parameter 'tare_sample'; did you mean 'tare_samples'? "
        "(valid: direction, grasp_rotation, tare_samples, stale_after)"
    ]


def test_a_rotation_must_be_one() -> None:
    spec = {s.name: s for s in CATALOG.algorithms["force_projection"].parameters}
    with pytest.raises(ParameterError, match="rotation"):
        spec["grasp_rotation"].check(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)))
    with pytest.raises(ParameterError, match="not all 0"):
        spec["direction"].check((0.0, 0.0, 0.0))


def test_a_bad_controller_parameter_names_the_parameter(kb: KnowledgeBase) -> None:
    with pytest.raises(ControllerError, match="'gain' must be a number"):
        make_controller(kb.controller("tighten_on_slip_controller"), parameters={"gain": "x"})
    with pytest.raises(ControllerError, match="unknown parameter 'release_grip'"):
        make_controller("tighten_on_slip", parameters={"release_grip": 0.1})


# --- composition ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["force_slip_detector", "tactile_slip_detector", "combined_slip_detector"]
)
def test_a_composed_paper_detector_equals_the_detector_called_directly(
    name: str, kb: KnowledgeBase
) -> None:
    composed = compose(kb.detector(name), kb)
    direct = build_detector(name, kb.detector(name), kb)
    assert isinstance(composed, SlipDetector)
    assert composed.name == name and composed.output_type == direct.output_type
    stream = samples(recording())
    got = [composed.feed(s) for s in stream]
    want = [direct.feed(s) for s in stream]
    assert got == want
    assert any(o is not None and o.event for o in got)


SENSITIVE = """
cob:fine_tactile_flow a slip:ProcessingComponent ;
    slip:algorithm "tactile_flow" ;
    slip:hasPort cob:fine_tactile_flow_in , cob:fine_tactile_flow_out .
cob:fine_tactile_flow_in a slip:InPort ; slip:dataType slip:pressure_matrix .
cob:fine_tactile_flow_out a slip:OutPort ; slip:dataType slip:unsigned_slip_signal .

cob:fine_tactile_slip_detector a slip:SlipDetector ;
    rdfs:label "fine tactile slip detector" ;
    slip:hasComponent cob:tactile_sensor , cob:fine_tactile_flow ;
    slip:hasConnection [
        a slip:Connection ;
        slip:fromComponent cob:tactile_sensor ; slip:fromPort cob:tactile_sensor_out ;
        slip:toComponent cob:fine_tactile_flow ; slip:toPort cob:fine_tactile_flow_in
    ] ;
    slip:hasOutput [
        a slip:GraphOutput ;
        slip:outputComponent cob:fine_tactile_flow ; slip:outputPort cob:fine_tactile_flow_out
    ] ;
    slip:hasParameter
        [ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 0.0004 ] ,
        [ a slip:Parameter ; slip:parameterName "hold_off" ; slip:value 0.5 ] .
"""


def with_fine_detector(tmp_path: Path) -> Path:
    """The shipped knowledge base plus a tactile detector composed in Turtle, ranked ahead of
    every detector for ``hold`` (no Python)."""
    root = copy_kb(tmp_path)
    cob = root / "ontology" / "care_o_bot3.ttl"
    rankings = root / "ontology" / "detector_rankings.ttl"
    cob.write_text(cob.read_text(encoding="utf-8") + SENSITIVE, encoding="utf-8")
    # the paper's detectors move one rank down for hold
    text = re.sub(
        r"(slip:forContext cob:hold ;\s*slip:rank )(\d)",
        lambda m: m.group(1) + str(int(m.group(2)) + 1),
        rankings.read_text(encoding="utf-8"),
    )
    rankings.write_text(text + textwrap.dedent("""
        cob:ranking_fine_tactile_slip_detector_hold a slip:ContextRanking ;
            slip:rankedComponent cob:fine_tactile_slip_detector ;
            slip:forContext cob:hold ;
            slip:rank 1 ;
            dcterms:source "a test" ;
            slip:provenance "a test: ranked first for hold" .
    """), encoding="utf-8")
    return root


def test_a_detector_composed_in_turtle_validates_is_selected_and_runs(tmp_path: Path) -> None:
    root = with_fine_detector(tmp_path)
    snapshot = load_snapshot(root)
    kb = snapshot.kb
    assert snapshot.decide("hold", "carry").detector == "fine_tactile_slip_detector"
    composed = compose(kb.detector("fine_tactile_slip_detector"), kb)
    direct = TactileSlipDetector(
        TactileParameters(threshold=0.0004, hold_off=0.5, pads=pads_of(
            kb.detector("tactile_slip_detector"), kb))
    )
    stream = samples(recording())
    got = [composed.feed(s) for s in stream]
    assert got == [direct.feed(s) for s in stream]
    assert composed.threshold == 0.0004
    assert sum(1 for o in got if o is not None and o.event) >= 1


def test_a_misspelt_algorithm_and_parameter_of_a_composed_detector_are_located(
    tmp_path: Path,
) -> None:
    root = with_fine_detector(tmp_path)
    cob = root / "ontology" / "care_o_bot3.ttl"
    edit(cob, '"hold_off" ; slip:value 0.5', '"hold_of" ; slip:value 0.5')
    report = check_kb(root)
    lines = cob.read_text(encoding="utf-8").splitlines()
    [problem] = [p for p in report.problems if p.check == "parameters"]
    assert problem.file is not None and problem.file.endswith("care_o_bot3.ttl")
    assert problem.line is not None and '"hold_of"' in lines[problem.line - 1]
    assert "did you mean 'hold_off'" in problem.message


# --- a plugin package -----------------------------------------------------------------------

PLUGIN = '''
"""A plugin: the force's magnitude off its tare, as an unsigned slip signal."""
import math

from slipkb.detectors.algorithms.events import EventGate, STATE_NAMES, state_of
from slipkb.detectors.algorithms.frames import SlipOutput, WrenchSample
from slipkb.ontology.algorithms import Algorithm, ParameterSpec


class ForceMagnitude:
    name = "force_magnitude"
    output_type = "unsigned_slip_signal"
    inputs = frozenset({"wrench"})

    def __init__(self, parameters, inputs):
        self.threshold = parameters["threshold"]
        self.tare = parameters["tare_samples"]
        self.gate = EventGate(parameters["hold_off"])
        self.reset()

    def reset(self):
        self.n, self.sum, self.last = 0, [0.0, 0.0, 0.0], -math.inf
        self.gate.reset()

    def available(self, now):
        return self.n > self.tare and now - self.last <= 0.25

    def feed(self, sample):
        if not isinstance(sample, WrenchSample):
            return None
        self.n += 1
        self.last = sample.t
        if self.n <= self.tare:
            self.sum = [s + float(f) for s, f in zip(self.sum, sample.force)]
            return SlipOutput(sample.t, 0.0, "none", None, False)
        mean = [s / max(self.tare, 1) for s in self.sum] if self.tare else [0.0] * 3
        value = math.dist([float(f) for f in sample.force], mean)
        state = state_of(value, self.threshold, signed=False)
        return SlipOutput(sample.t, value, STATE_NAMES[state],
                          self.gate.update(sample.t, state, value), True)


FORCE_MAGNITUDE = Algorithm(
    name="force_magnitude",
    doc="|f - tare|: how far the force moved from the tared weight, any direction",
    inputs=("wrench",),
    output="unsigned_slip_signal",
    parameters=(ParameterSpec("tare_samples", "integer", "samples tared", unit="samples",
                              default=10, minimum=0),),
    output_parameters=(
        ParameterSpec("threshold", "number", "a slip", unit="N", minimum=0.0, exclusive=True),
        ParameterSpec("hold_off", "number", "between events", unit="s", default=0.25,
                      minimum=0.0),
    ),
    build=ForceMagnitude,
)
'''

PLUGIN_PROJECT = """
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "slipkb-force-magnitude"
version = "0.1.0"

[project.entry-points."slipkb.algorithms"]
force_magnitude = "slipkb_force_magnitude:FORCE_MAGNITUDE"
"""

MAGNITUDE_DETECTOR = """
cob:force_magnitude_component a slip:ProcessingComponent ;
    slip:algorithm "force_magnitude" ;
    slip:hasPort cob:force_magnitude_in , cob:force_magnitude_out .
cob:force_magnitude_in a slip:InPort ; slip:dataType slip:wrench .
cob:force_magnitude_out a slip:OutPort ; slip:dataType slip:unsigned_slip_signal .

cob:force_magnitude_detector a slip:SlipDetector ;
    slip:hasComponent cob:wrench_sensor , cob:force_magnitude_component ;
    slip:hasConnection [
        a slip:Connection ;
        slip:fromComponent cob:wrench_sensor ; slip:fromPort cob:wrench_sensor_out ;
        slip:toComponent cob:force_magnitude_component ; slip:toPort cob:force_magnitude_in
    ] ;
    slip:hasOutput [
        a slip:GraphOutput ;
        slip:outputComponent cob:force_magnitude_component ;
        slip:outputPort cob:force_magnitude_out
    ] ;
    slip:hasParameter [ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 1.0 ] .
"""


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The plugin package, pip-installed into a folder put on ``sys.path``."""
    source = tmp_path / "plugin"
    (source / "slipkb_force_magnitude").mkdir(parents=True)
    (source / "pyproject.toml").write_text(PLUGIN_PROJECT, encoding="utf-8")
    (source / "slipkb_force_magnitude" / "__init__.py").write_text(PLUGIN, encoding="utf-8")
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(source)],
        check=True, capture_output=True,
    )
    monkeypatch.syspath_prepend(str(target))
    algorithms.load_catalog.cache_clear()
    yield target
    algorithms.load_catalog.cache_clear()
    sys.modules.pop("slipkb_force_magnitude", None)


def test_a_plugin_package_adds_an_algorithm_a_detector_runs(plugin: Path, tmp_path: Path) -> None:
    catalog = load_catalog()
    assert "force_magnitude" in catalog.algorithms and catalog.problems == ()
    root = copy_kb(tmp_path)
    cob = root / "ontology" / "care_o_bot3.ttl"
    cob.write_text(cob.read_text(encoding="utf-8") + MAGNITUDE_DETECTOR, encoding="utf-8")
    report = check_kb(root)
    assert [p for p in report.problems if p.check in ("algorithm", "parameters")] == []
    assert report.kb is not None
    detector = compose(report.kb.detector("force_magnitude_detector"), report.kb)
    assert detector.parameters == {"hold_off": 0.25, "tare_samples": 10, "threshold": 1.0}
    outs = [o for o in map(detector.feed, samples(recording())) if o is not None]
    assert [o.event.kind for o in outs if o.event] and detector.threshold == 1.0
    peak = max(o.value for o in outs)
    assert 2.5 < peak < 4.0  # the +-3 N push of the recording, off the tared 5 N weight


def test_without_the_plugin_the_detector_is_refused_at_its_component(tmp_path: Path) -> None:
    root = copy_kb(tmp_path)
    cob = root / "ontology" / "care_o_bot3.ttl"
    cob.write_text(cob.read_text(encoding="utf-8") + MAGNITUDE_DETECTOR, encoding="utf-8")
    report = check_kb(root)
    [problem] = [p for p in report.problems if p.check in ("algorithm", "parameters")]
    assert problem.check == "algorithm"
    assert "no algorithm 'force_magnitude' is installed" in problem.message
    line = cob.read_text(encoding="utf-8").splitlines()[problem.line - 1]  # type: ignore[operator]
    assert line.startswith("cob:force_magnitude_component")


def test_a_broken_plugin_is_reported_not_dropped() -> None:
    class Entry:
        name = "broken"
        group = "slipkb.algorithms"

        def load(self) -> object:
            raise ImportError("no module named numpyy")

    catalog = algorithms.catalog_of([Entry()], [])
    assert catalog.algorithms == {}
    assert catalog.problems == (
        "entry point 'broken' of slipkb.algorithms: cannot be loaded "
        "(ImportError: no module named numpyy)",
    )


def test_values_are_resolved_once_with_the_defaults(kb: KnowledgeBase) -> None:
    values = algorithms.detector_parameters(kb.detector("force_slip_detector"), kb)
    assert values["hold_off"] == 0.25 and values["threshold"] == 1.5
    assert np.allclose(values["direction"], (1.0, 0.0, 0.0))  # type: ignore[arg-type]
