"""HermiT through owlready2: the shipped ontology is consistent and classifies the detectors."""

from __future__ import annotations

from pathlib import Path

import owlready2
import pytest
from kb_fixtures import copy_kb, edit
from slipkb.service.kb.loader import load_graph
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.reasoner import ReasonerResult, classify

pytestmark = pytest.mark.reasoner


@pytest.fixture(scope="module")
def shipped() -> ReasonerResult:
    return classify(load_graph(kb_paths(None).ontology_dir))


def test_shipped_ontology_is_consistent(shipped: ReasonerResult) -> None:
    assert shipped.problems == ()
    assert shipped.consistent is True
    assert shipped.seconds > 0


def test_directional_detectors_are_inferred(shipped: ReasonerResult) -> None:
    directional = {
        name for name, classes in shipped.inferred.items() if "DirectionalSlipDetector" in classes
    }
    assert directional == {"force_slip_detector", "combined_slip_detector"}
    continuous = {
        name for name, classes in shipped.inferred.items() if "ContinuousSlipDetector" in classes
    }
    assert continuous == {"force_slip_detector", "tactile_slip_detector"}
    assert "WrenchBasedDetector" in shipped.inferred["combined_slip_detector"]
    assert "PressureBasedDetector" in shipped.inferred["combined_slip_detector"]
    assert "WrenchBasedDetector" not in shipped.classes["tactile_slip_detector"]


def test_controllers_and_data_types_are_classified(shipped: ReasonerResult) -> None:
    needs_direction = {
        name for name, classes in shipped.classes.items() if "DirectionalController" in classes
    }
    assert needs_direction == {"hand_over_controller", "place_controller"}
    assert "ContinuousController" in shipped.inferred["tighten_on_slip_controller"]
    directional_types = {
        name for name, classes in shipped.classes.items() if "DirectionalType" in classes
    }
    # directional_slip_event is directional because it specialises a directional type.
    assert directional_types == {
        "signed_slip_signal",
        "directional_slip_signal",
        "directional_slip_event",
    }
    assert shipped.classes["unsigned_slip_signal"] == {"DataType", "ContinuousType"}


def test_ambiguous_local_names_are_keyed_by_iri(shipped: ReasonerResult) -> None:
    assert "MotionContext" in shipped.classes["https://slipkb.org/cob3#hold"]
    assert "Prototype" in shipped.classes["https://slipkb.org/motion#hold"]


def test_a_port_in_two_disjoint_classes_is_inconsistent(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    edit(
        ontology / "care_o_bot3.ttl",
        "cob:tactile_flow_in a slip:InPort ;",
        "cob:tactile_flow_in a slip:InPort , slip:OutPort ;",
    )
    result = classify(load_graph(ontology))
    assert result.consistent is False
    assert [p.check for p in result.problems] == ["owl"]
    assert "inconsistent" in result.problems[0].message


def test_subtype_of_directional_type_declared_undirected_is_inconsistent(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    edit(
        ontology / "slipkb.ttl",
        "    slip:specialises slip:directional_slip_signal ;\n    slip:directional true .",
        "    slip:specialises slip:directional_slip_signal ;\n    slip:directional false .",
    )
    assert classify(load_graph(ontology)).consistent is False


def test_missing_java_is_a_clear_problem(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(owlready2, "JAVA_EXE", "no-such-java-for-slipkb")
    result = classify(load_graph(kb_paths(None).ontology_dir))
    assert result.consistent is None
    assert "Java not found" in result.problems[0].message


def test_runs_leave_owlready2_default_world_alone(shipped: ReasonerResult) -> None:
    assert owlready2.default_world["https://slipkb.org/cob3#force_slip_detector"] is None


def test_hermit_is_stopped_at_the_time_limit() -> None:
    result = classify(load_graph(kb_paths(None).ontology_dir), timeout_s=0.01)
    assert result.consistent is None
    assert "did not finish within 0.01 s" in result.problems[0].message
    assert "timeout" not in owlready2.reasoning._subprocess_kargs
