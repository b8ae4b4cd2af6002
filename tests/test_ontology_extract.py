"""The shipped ontology read into the KnowledgeBase model, and located errors for bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
from kb_fixtures import append, copy_kb, edit
from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.ontology.model import KnowledgeBase
from slipkb.service.kb.extract import extract
from slipkb.service.kb.loader import load_graph
from slipkb.service.kb.paths import kb_paths

TABLE1_SOURCE = "Sanchez et al., Context-Based Adaptation of In-Hand Slip Detection"


@pytest.fixture(scope="module")
def kb() -> KnowledgeBase:
    return extract(load_graph(kb_paths(None).ontology_dir))


def _problems(ontology_dir: Path) -> tuple[Problem, ...]:
    with pytest.raises(KnowledgeBaseError) as caught:
        extract(load_graph(ontology_dir))
    return caught.value.problems


def _line_of(path: Path, text: str) -> int:
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if text in line:
            return number
    raise AssertionError(f"{text!r} not in {path}")


def test_detectors_have_graphs_outputs_and_sensors(kb: KnowledgeBase) -> None:
    assert [d.name for d in kb.detectors] == [
        "combined_slip_detector",
        "force_slip_detector",
        "tactile_slip_detector",
    ]
    force = kb.detector("force_slip_detector")
    assert (force.output_type, force.sensors) == ("signed_slip_signal", {"wrench_sensor"})
    tactile = kb.detector("tactile_slip_detector")
    assert (tactile.output_type, tactile.sensors) == ("unsigned_slip_signal", {"tactile_sensor"})
    combined = kb.detector("combined_slip_detector")
    assert combined.output_type == "directional_slip_event"
    assert combined.sensors == {"wrench_sensor", "tactile_sensor"}
    assert len(combined.connections) == 4
    assert {c.target for c in combined.connections} == {
        "force_projection",
        "tactile_flow",
        "slip_fusion",
    }
    for detector in kb.detectors:
        assert detector.output_component in detector.components
        for edge in detector.connections:
            source = next(c for c in kb.components if c.name == edge.source)
            target = next(c for c in kb.components if c.name == edge.target)
            assert source.port(edge.source_port) is not None
            assert target.port(edge.target_port) is not None


def test_detector_parameters_come_from_the_ontology(kb: KnowledgeBase) -> None:
    force = kb.detector("force_slip_detector").parameters
    assert force["threshold"] == 1.5
    assert force["direction"] == (1.0, 0.0, 0.0)
    assert force["grasp_rotation"] == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert isinstance(force["tare_samples"], int)
    tactile = kb.detector("tactile_slip_detector").parameters
    assert "paper_threshold" not in tactile  # no algorithm reads it: a comment now
    assert tactile["full_scale"] == 4095.0
    assert tactile["max_gap_seconds"] == 2.0
    assert isinstance(tactile["threshold"], float) and tactile["threshold"] > 0
    combined = kb.detector("combined_slip_detector").parameters
    assert set(combined) == {
        "force_threshold",
        "tactile_threshold",
        "direction",
        "grasp_rotation",
        "tare_samples",
        "full_scale",
        "max_gap_seconds",
    }
    assert combined["force_threshold"] == 1.5


def test_data_type_hierarchy_and_direction(kb: KnowledgeBase) -> None:
    signed = kb.data_type("signed_slip_signal")
    assert set(signed.parents) == {"continuous_slip_signal", "directional_slip_signal"}
    directional = {t.name for t in kb.data_types if t.directional}
    assert directional == {
        "signed_slip_signal",
        "directional_slip_signal",
        "directional_slip_event",
    }


def test_controllers_consume_the_signal_types_of_the_design(kb: KnowledgeBase) -> None:
    consumes = {c.name: c.input_type for c in kb.controllers}
    assert consumes == {
        "tighten_on_slip_controller": "continuous_slip_signal",
        "force_minimising_controller": "continuous_slip_signal",
        "hand_over_controller": "directional_slip_signal",
        "place_controller": "directional_slip_signal",
    }
    for controller in kb.controllers:
        grip = controller.parameters
        assert 0.0 <= grip["min_grip"] <= grip["max_grip"] <= 1.0  # type: ignore[operator]


def test_sensors_rates_and_pads(kb: KnowledgeBase) -> None:
    assert kb.sensor("wrench_sensor").rate_hz == 50.0
    assert kb.sensor("wrench_sensor").data_type == "wrench"
    tactile = kb.sensor("tactile_sensor")
    assert (tactile.rate_hz, tactile.data_type) == (30.0, "pressure_matrix")
    assert [(p.index, p.name, p.rows, p.cols) for p in tactile.pads] == [
        (0, "thumb_proximal", 14, 6),
        (1, "thumb_distal", 13, 6),
        (2, "finger1_proximal", 14, 6),
        (3, "finger1_distal", 13, 6),
        (4, "finger2_proximal", 14, 6),
        (5, "finger2_distal", 13, 6),
    ]
    assert kb.sensor("joint_state_sensor").data_type == "joint_state"
    assert [r.name for r in kb.robots] == ["care_o_bot_3"]
    assert set(kb.robots[0].sensors) == {"wrench_sensor", "tactile_sensor", "joint_state_sensor"}


def test_contexts_and_costs(kb: KnowledgeBase) -> None:
    assert {m.name for m in kb.motion_contexts} == {
        "grasp",
        "release",
        "move_base",
        "move_arm",
        "hold",
    }
    costs = {t.name: (t.miss_cost, t.false_alarm_cost) for t in kb.task_contexts}
    assert costs == {"pick": (5, 1), "carry": (10, 1), "hand_over": (2, 10), "place": (3, 5)}


def test_detector_rankings_follow_tables_1_and_2(kb: KnowledgeBase) -> None:
    order: dict[str, list[str]] = {}
    for r in sorted(kb.detector_rankings, key=lambda r: (r.context, r.rank)):
        order.setdefault(r.context, []).append(r.subject)
    assert order == {
        "grasp": ["combined_slip_detector", "force_slip_detector", "tactile_slip_detector"],
        "move_base": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
        "release": ["force_slip_detector", "combined_slip_detector", "tactile_slip_detector"],
        "hold": ["combined_slip_detector", "force_slip_detector", "tactile_slip_detector"],
        "move_arm": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
    }
    counts = {
        (r.subject, r.context): (r.false_positives, r.negative_trials) for r in kb.detector_rankings
    }
    assert counts[("tactile_slip_detector", "grasp")] == (60, 60)
    assert counts[("force_slip_detector", "move_base")] == (51, 60)
    assert counts[("combined_slip_detector", "release")] == (1, 60)
    assert counts[("combined_slip_detector", "hold")] == (5, 120)  # rotate ccw 1 + cw 4
    assert counts[("tactile_slip_detector", "hold")] == (89, 120)
    assert counts[("combined_slip_detector", "move_arm")] == (None, None)
    true_positives = {
        r.subject: (r.true_positives, r.positive_trials)
        for r in kb.detector_rankings
        if r.context == "grasp"
    }
    assert true_positives == {
        "tactile_slip_detector": (103, 120),
        "force_slip_detector": (120, 120),
        "combined_slip_detector": (96, 120),
    }
    for ranking in kb.detector_rankings:
        if ranking.context == "move_arm":
            assert "assumed" in ranking.source
        else:
            assert TABLE1_SOURCE in ranking.source and "Care-O-bot 3" in ranking.source


def test_controller_rankings_per_task(kb: KnowledgeBase) -> None:
    order: dict[str, list[str]] = {}
    for r in sorted(kb.controller_rankings, key=lambda r: (r.context, r.rank)):
        order.setdefault(r.context, []).append(r.subject)
    assert order == {
        "pick": ["tighten_on_slip_controller", "force_minimising_controller"],
        "carry": ["tighten_on_slip_controller", "force_minimising_controller"],
        "hand_over": ["hand_over_controller", "tighten_on_slip_controller"],
        "place": ["place_controller", "tighten_on_slip_controller"],
    }


def test_conceptual_space_of_the_motion_monitor(kb: KnowledgeBase) -> None:
    space = kb.conceptual_space
    assert space is not None
    assert [d.name for d in space.domains] == ["arm", "base", "hand"]
    assert all(d.weight == 1.0 for d in space.domains)
    assert len(space.dimensions) == 17
    assert space.dimensions[:3] == ("arm_1_joint", "arm_2_joint", "arm_3_joint")
    assert space.dimensions[7:10] == ("base_x", "base_y", "base_theta")
    assert space.dimensions[10] == "sdh_knuckle_joint"
    concepts = {p.name: p.concept for p in space.prototypes}
    assert concepts == {
        "hold": "hold",
        "grasp": "grasp",
        "release": "release",
        "move_base_forward": "move_base",
        "move_base_backward": "move_base",
        "move_base_turn": "move_base",
        "move_arm_reach": "move_arm",
        "move_arm_retract": "move_arm",
    }
    grasp = next(p for p in space.prototypes if p.name == "grasp")
    release = next(p for p in space.prototypes if p.name == "release")
    assert grasp.values and all(v > 0 for v in grasp.values.values())
    assert {k: -v for k, v in release.values.items()} == dict(grasp.values)
    assert not next(p for p in space.prototypes if p.name == "hold").values


def test_extract_is_deterministic() -> None:
    folder = kb_paths(None).ontology_dir
    assert extract(load_graph(folder)) == extract(load_graph(folder))


def test_malformed_statements_are_all_reported_with_location(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    cob = ontology / "care_o_bot3.ttl"
    edit(
        cob,
        "cob:tactile_flow_in a slip:InPort ; slip:dataType slip:pressure_matrix .",
        "cob:tactile_flow_in a slip:InPort .",
    )
    edit(
        cob,
        'cob:place_controller a slip:GraspController ;\n    rdfs:label "place controller" ;',
        "cob:place_controller a slip:GraspController ;\n"
        '    rdfs:label "place controller" ;\n'
        "    slip:inputPort cob:hand_over_controller_in ;",
    )
    edit(
        cob,
        'slip:parameterName "tare_samples" ; slip:value 25 ]',
        'slip:parameterName "tare_samples" ; slip:value ( "a" "b" ) ]',
    )
    edit(
        cob,
        'cob:pick a slip:TaskContext ; rdfs:label "pick" ; slip:missCost 5 ;',
        'cob:pick a slip:TaskContext ; rdfs:label "pick" ; slip:missCost 5.5 ;',
    )
    problems = _problems(ontology)
    port_line = _line_of(cob, "cob:tactile_flow_in a slip:InPort .")
    assert any(
        p.line == port_line and p.message == "tactile_flow_in has no slip:dataType"
        for p in problems
    )
    messages = "\n".join(str(p) for p in problems)
    assert "tactile_flow_in has no slip:dataType" in messages
    assert "grasp controller place_controller needs exactly one slip:inputPort" in messages
    assert "parameter 'tare_samples' must be a literal, a list of numbers" in messages
    assert "pick: slip:missCost must be an integer, found '5.5'" in messages
    # A broken port is reported once, not again at each connection that uses it.
    assert "is not a port of tactile_flow" not in messages
    for problem in problems:
        assert problem.file == str(cob) and problem.line is not None and problem.subject


def test_contradicting_direction_and_unknown_dimension(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    edit(
        ontology / "slipkb.ttl",
        "    slip:specialises slip:continuous_slip_signal ;\n    slip:directional false .",
        "    slip:specialises slip:continuous_slip_signal , slip:directional_slip_signal ;\n"
        "    slip:directional false .",
    )
    edit(
        ontology / "motion_space.ttl",
        "[ slip:dimension ms:base_x ; slip:value 0.2 ]",
        "[ slip:dimension ms:base_z ; slip:value 0.2 ]",
    )
    problems = _problems(ontology)
    messages = [str(p) for p in problems]
    assert any(
        "unsigned_slip_signal says slip:directional false but specialises" in m for m in messages
    )
    assert any(
        "move_base_forward: base_z is not a dimension of motion_space" in m for m in messages
    )
    space_file = ontology / "motion_space.ttl"
    assert any(
        p.file == str(space_file) and p.line == _line_of(space_file, "ms:move_base_forward a")
        for p in problems
    )


def test_ranking_for_unknown_context_is_passed_on_for_the_asp_check(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    append(
        ontology / "care_o_bot3.ttl",
        "\ncob:ranking_extra a slip:ContextRanking ;\n"
        "    slip:rankedComponent cob:force_slip_detector ;\n"
        "    slip:forContext cob:fly ; slip:rank 4 ;\n"
        '    dcterms:source "test" .\n',
    )
    kb = extract(load_graph(ontology))
    assert any(r.context == "fly" and r.rank == 4 for r in kb.detector_rankings)


def test_two_conceptual_spaces_are_refused(tmp_path: Path) -> None:
    ontology = copy_kb(tmp_path) / "ontology"
    append(
        ontology / "motion_space.ttl",
        "\nms:other_space a slip:ConceptualSpace ; slip:hasDomain ms:arm .\n",
    )
    problems = _problems(ontology)
    assert any(
        "one slip:ConceptualSpace" in p.message and p.subject and p.subject.endswith("other_space")
        for p in problems
    )
