"""Structured knowledge-base edits (``slipkb.service.kb.changes``) on a copy of the shipped KB.

Each edit is applied, the returned contents are written into the copy and the knowledge base
is loaded again through the real gate (``load_snapshot``), so a test states what the robot
would run afterwards, not which triples were written.
"""

from __future__ import annotations

import difflib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from kb_fixtures import copy_kb, edit
from pydantic import ValidationError
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.engine.cases import load_cases, run_cases
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.kb.changes import DEFAULT_SOURCE, ChangeList, apply_changes

ABOX = "ontology/care_o_bot3.ttl"
RANKINGS = "ontology/detector_rankings.ttl"  # the detector rankings per motion context
SPACE = "ontology/motion_space.ttl"
CASES = "rules/cases.toml"


def changes(*items: dict[str, Any]) -> ChangeList:
    return ChangeList.model_validate({"changes": list(items)})


def applied(kb: Path, *items: dict[str, Any]) -> dict[str, bytes | None]:
    """Apply the edits to ``kb``, write what changed into it, and return what changed."""
    out = apply_changes(kb, changes(*items).changes)
    for key, content in out.items():
        assert content is not None
        (kb / key).write_bytes(content)
    return out


def reloaded(kb: Path, *items: dict[str, Any]) -> Snapshot:
    applied(kb, *items)
    return load_snapshot(kb, cache=False)


def problems_of(kb: Path, *items: dict[str, Any]) -> list[tuple[str | None, str, str]]:
    with pytest.raises(KnowledgeBaseError) as caught:
        apply_changes(kb, changes(*items).changes)
    return [(p.location(), p.check, p.message) for p in caught.value.problems]


@pytest.fixture
def kb(tmp_path: Path) -> Path:
    return copy_kb(tmp_path)


def rank(detector: str, motion: str, value: int, **extra: Any) -> dict[str, Any]:
    return {
        "op": "set_detector_rank",
        "detector": detector,
        "motion": motion,
        "rank": value,
        **extra,
    }


# --- rankings ----------------------------------------------------------------------------------


def test_swapping_move_base_ranks_makes_hand_over_run_tactile_and_tighten(kb: Path) -> None:
    before = load_snapshot(kb, cache=False).decide("move_base", "hand_over")
    assert (before.detector, before.controller) == (
        "combined_slip_detector",
        "hand_over_controller",
    )
    out = applied(
        kb,
        rank("tactile_slip_detector", "move_base", 1),
        rank("combined_slip_detector", "move_base", 2),
    )
    assert list(out) == [RANKINGS]
    snapshot = load_snapshot(kb, cache=False)
    after = snapshot.decide("move_base", "hand_over")
    # tactile's unsigned signal cannot feed the hand-over controller (it needs the direction),
    # so the task's second controller takes over.
    assert (after.detector, after.controller) == (
        "tactile_slip_detector",
        "tighten_on_slip_controller",
    )
    tactile = next(
        r
        for r in snapshot.kb.detector_rankings
        if (r.subject, r.context) == ("tactile_slip_detector", "move_base")
    )
    # Only the rank was given: the counts and the source stay as they were.
    assert (tactile.rank, tactile.false_positives, tactile.negative_trials) == (1, 1, 60)
    assert tactile.source.startswith("Sanchez et al.")


def test_a_ranking_given_counts_null_and_a_source_keeps_only_what_was_said(kb: Path) -> None:
    snapshot = reloaded(
        kb,
        rank(
            "force_slip_detector",
            "hold",
            2,
            false_positives=3,
            negative_trials=100,
            true_positives=None,
            positive_trials=None,
            source="bench, 2027-01-04",
        ),
    )
    ranking = next(
        r
        for r in snapshot.kb.detector_rankings
        if (r.subject, r.context) == ("force_slip_detector", "hold")
    )
    assert (ranking.false_positives, ranking.negative_trials) == (3, 100)
    assert (ranking.true_positives, ranking.positive_trials) == (None, None)
    # The old provenance, robot and date described the old measurement: all replaced.
    assert ranking.source == "bench, 2027-01-04"


def test_a_removed_ranking_is_gone_and_the_next_detector_takes_over(kb: Path) -> None:
    snapshot = reloaded(
        kb, {"op": "remove_detector_rank", "detector": "force_slip_detector", "motion": "release"}
    )
    assert ("force_slip_detector", "release") not in {
        (r.subject, r.context) for r in snapshot.kb.detector_rankings
    }
    assert snapshot.decide("release", "place").detector == "combined_slip_detector"


def test_a_new_ranking_goes_beside_the_detectors_others_with_the_default_source(
    kb: Path,
) -> None:
    out = applied(
        kb,
        {"op": "remove_detector_rank", "detector": "force_slip_detector", "motion": "move_arm"},
        rank("force_slip_detector", "move_arm", 3, false_positives=2, negative_trials=40),
    )
    assert list(out) == [RANKINGS]
    assert b"cob:ranking_force_slip_detector_move_arm a slip:ContextRanking" in out[RANKINGS]
    ranking = next(
        r
        for r in load_snapshot(kb, cache=False).kb.detector_rankings
        if (r.subject, r.context) == ("force_slip_detector", "move_arm")
    )
    assert (ranking.rank, ranking.false_positives, ranking.negative_trials) == (3, 2, 40)
    assert ranking.source == DEFAULT_SOURCE


def test_a_ranking_of_a_detector_ranked_nowhere_goes_where_the_detector_rankings_are(
    kb: Path,
) -> None:
    """Not beside the detector's definition: the rankings file is the one a robot's measured
    rankings replace, so every detector ranking is in it."""
    motions = ("grasp", "hold", "move_arm", "move_base", "release")
    applied(kb, *[{"op": "remove_detector_rank", "detector": "force_slip_detector",
                   "motion": motion} for motion in motions])
    out = applied(kb, rank("force_slip_detector", "hold", 4, source="bench"))
    assert list(out) == [RANKINGS]
    assert b"cob:ranking_force_slip_detector_hold a slip:ContextRanking" in out[RANKINGS]
    assert ("force_slip_detector", "hold", 4) in {
        (r.subject, r.context, r.rank) for r in load_snapshot(kb, cache=False).kb.detector_rankings
    }


def test_swapping_pick_controller_ranks_makes_grasp_pick_minimise_force(kb: Path) -> None:
    snapshot = reloaded(
        kb,
        {
            "op": "set_controller_rank",
            "controller": "tighten_on_slip_controller",
            "task": "pick",
            "rank": 2,
        },
        {
            "op": "set_controller_rank",
            "controller": "force_minimising_controller",
            "task": "pick",
            "rank": 1,
        },
    )
    decision = snapshot.decide("grasp", "pick")
    assert (decision.detector, decision.controller) == (
        "force_slip_detector",
        "force_minimising_controller",
    )


def test_a_removed_controller_ranking_is_gone(kb: Path) -> None:
    snapshot = reloaded(
        kb,
        {
            "op": "remove_controller_rank",
            "controller": "tighten_on_slip_controller",
            "task": "place",
        },
    )
    assert ("tighten_on_slip_controller", "place") not in {
        (r.subject, r.context) for r in snapshot.kb.controller_rankings
    }
    assert snapshot.decide("release", "place").controller == "place_controller"


# --- parameters --------------------------------------------------------------------------------


def test_parameters_are_set_keeping_their_kind(kb: Path) -> None:
    snapshot = reloaded(
        kb,
        # An integer given for a number parameter is written as a number (2.0).
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "threshold",
            "value": 2,
        },
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "tare_samples",
            "value": 30,
        },
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "direction",
            "value": [0, 1, 0],
        },
        {
            "op": "set_parameter",
            "component": "combined_slip_detector",
            "name": "grasp_rotation",
            "value": [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
        },
        {"op": "set_parameter", "component": "hand_over_controller", "name": "gain", "value": 1e-7},
    )
    detectors = {d.name: d.parameters for d in snapshot.kb.detectors}
    force = detectors["force_slip_detector"]
    assert force["threshold"] == 2.0 and isinstance(force["threshold"], float)
    assert force["tare_samples"] == 30 and isinstance(force["tare_samples"], int)
    assert force["direction"] == (0.0, 1.0, 0.0)
    assert detectors["combined_slip_detector"]["grasp_rotation"] == (
        (0.0, -1.0, 0.0),
        (1.0, 0.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    controllers = {c.name: c.parameters for c in snapshot.kb.controllers}
    assert controllers["hand_over_controller"]["gain"] == 1e-7
    assert snapshot.decide("move_base", "carry").detector == "tactile_slip_detector"


def test_setting_a_parameter_to_its_value_changes_no_file(kb: Path) -> None:
    out = apply_changes(
        kb,
        changes(
            {
                "op": "set_parameter",
                "component": "force_slip_detector",
                "name": "threshold",
                "value": 1.5,
            }
        ).changes,
    )
    assert out == {}


# --- conceptual space, task contexts, cases ----------------------------------------------------


def test_prototypes_are_added_and_removed_in_the_space_file(kb: Path) -> None:
    out = applied(
        kb,
        {
            "op": "add_motion_prototype",
            "motion": "move_base",
            "name": "move_base_sideways",
            "label": "the base drives sideways",
            "values": {"base_y": 0.2},
        },
        {"op": "remove_motion_prototype", "motion": "move_base", "name": "move_base_turn"},
    )
    assert list(out) == [SPACE]
    space = load_snapshot(kb, cache=False).kb.conceptual_space
    assert space is not None
    prototypes = {p.name: p for p in space.prototypes}
    assert "move_base_turn" not in prototypes
    assert prototypes["move_base_sideways"].concept == "move_base"
    assert dict(prototypes["move_base_sideways"].values) == {"base_y": 0.2}


def test_a_new_task_context_is_ranked_and_tested_by_a_new_case(kb: Path) -> None:
    original = (kb / CASES).read_text(encoding="utf-8")
    out = applied(
        kb,
        {
            "op": "add_task_context",
            "name": "wipe",
            "label": "wipe a table",
            "miss_cost": 4,
            "false_alarm_cost": 2,
        },
        # Later edits see what earlier ones added.
        {
            "op": "set_controller_rank",
            "controller": "tighten_on_slip_controller",
            "task": "wipe",
            "rank": 1,
            "source": "slipkb design",
        },
        {
            "op": "add_case",
            "name": "grasp_wipe_picks_force",
            "motion": "grasp",
            "task": "wipe",
            "sensors": ["wrench_sensor", "tactile_sensor"],
            "detector": "force_slip_detector",
            "controller": "tighten_on_slip_controller",
        },
    )
    assert list(out) == [ABOX, CASES]
    text = (kb / CASES).read_text(encoding="utf-8")
    assert text.startswith(original)  # comments and cases kept as they were
    assert text.endswith(
        '\n[[case]]\nname = "grasp_wipe_picks_force"\nmotion = "grasp"\ntask = "wipe"\n'
        'sensors = ["wrench_sensor", "tactile_sensor"]\ndetector = "force_slip_detector"\n'
        'controller = "tighten_on_slip_controller"\n'
    )
    snapshot = load_snapshot(kb, cache=False)
    wipe = next(t for t in snapshot.kb.task_contexts if t.name == "wipe")
    assert (wipe.label, wipe.miss_cost, wipe.false_alarm_cost) == ("wipe a table", 4, 2)
    results = run_cases(snapshot, load_cases(kb / CASES))
    new = [r for r in results if r.case.name == "grasp_wipe_picks_force"]
    assert len(new) == 1 and new[0].passed, new[0].message


# --- determinism -------------------------------------------------------------------------------


def test_the_same_edits_give_the_same_bytes(kb: Path) -> None:
    edits = changes(
        rank("tactile_slip_detector", "move_base", 1),
        {
            "op": "set_parameter",
            "component": "tactile_slip_detector",
            "name": "threshold",
            "value": 0.002,
        },
        {"op": "add_motion_prototype", "motion": "hold", "name": "hold_still", "values": {}},
    ).changes
    first, second = apply_changes(kb, edits), apply_changes(kb, edits)
    assert first == second and set(first) == {ABOX, RANKINGS, SPACE}
    # Written, read back and edited again the same way: nothing new (the text is canonical).
    for key, content in first.items():
        assert content is not None
        (kb / key).write_bytes(content)
    assert apply_changes(kb, edits[:2]) == {}


def test_another_process_writes_the_same_bytes(kb: Path) -> None:
    """rdflib's blank-node ids and Python's string hashes differ per process; the text not."""
    edits = [
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "direction",
            "value": [0, 1, 0],
        },
        {
            "op": "add_motion_prototype",
            "motion": "hold",
            "name": "hold_drift",
            "values": {"base_x": 0.01, "base_y": 0.02},
        },
    ]
    here = apply_changes(kb, changes(*edits).changes)
    script = (
        "import json, sys\n"
        "from pathlib import Path\n"
        "from slipkb.service.kb.changes import ChangeList, apply_changes\n"
        "edits = ChangeList.model_validate_json(sys.argv[2]).changes\n"
        "out = apply_changes(Path(sys.argv[1]), edits)\n"
        "print(json.dumps({k: v.decode() for k, v in out.items()}))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", script, str(kb), json.dumps({"changes": edits})],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        env={**os.environ, "PYTHONHASHSEED": "12345"},
    )
    there = {k: v.encode() for k, v in json.loads(run.stdout).items()}
    assert there == here and set(here) == {ABOX, SPACE}


# --- the file's own text is kept -----------------------------------------------------------------


def diff(kb: Path, *items: dict[str, Any], key: str = ABOX) -> tuple[list[str], list[str]]:
    """Apply the edits and write them; the lines of ``key`` removed and added (difflib)."""
    old = (kb / key).read_text(encoding="utf-8").splitlines()
    out = applied(kb, *items)
    assert key in out
    new = (kb / key).read_text(encoding="utf-8").splitlines()
    # Without autojunk: in a file of over 200 lines difflib takes a line that recurs often for
    # junk, and the rankings file repeats its source lines block after block, so the diff it
    # finds would not be the smallest one.
    opcodes = difflib.SequenceMatcher(None, old, new, autojunk=False).get_opcodes()
    return [x for tag, i, j, _, _ in opcodes if tag in ("replace", "delete") for x in old[i:j]], [
        x for tag, _, _, i, j in opcodes if tag in ("replace", "insert") for x in new[i:j]
    ]


def test_a_rank_change_changes_one_line_and_keeps_the_comments(kb: Path) -> None:
    comments = [x for x in (kb / RANKINGS).read_text().splitlines() if x.startswith("#")]
    removed, added = diff(kb, rank("tactile_slip_detector", "move_base", 4), key=RANKINGS)
    assert (removed, added) == (["    slip:rank 2 ;"], ["    slip:rank 4 ;"])
    assert [x for x in (kb / RANKINGS).read_text().splitlines() if x.startswith("#")] == comments
    tactile = next(
        r
        for r in load_snapshot(kb, cache=False).kb.detector_rankings
        if (r.subject, r.context) == ("tactile_slip_detector", "move_base")
    )
    assert (tactile.rank, tactile.false_positives) == (4, 1)


def test_a_parameter_in_a_blank_node_changes_one_line(kb: Path) -> None:
    removed, added = diff(
        kb,
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "threshold",
            "value": 2.5,
        },
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "direction",
            "value": [0, 1, 0],
        },
    )
    assert removed == [
        '        [ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 1.5 ] ,',
        '        [ a slip:Parameter ; slip:parameterName "direction" ; '
        "slip:value ( 1.0 0.0 0.0 ) ] ,",
    ]
    assert added == [
        '        [ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 2.5 ] ,',
        '        [ a slip:Parameter ; slip:parameterName "direction" ; '
        "slip:value ( 0.0 1.0 0.0 ) ] ,",
    ]
    force = next(
        d for d in load_snapshot(kb, cache=False).kb.detectors if d.name == "force_slip_detector"
    )
    assert (force.parameters["threshold"], force.parameters["direction"]) == (2.5, (0.0, 1.0, 0.0))


def test_a_new_source_and_counts_change_only_the_ranking_s_lines(kb: Path) -> None:
    removed, added = diff(
        kb,
        rank(
            "tactile_slip_detector",
            "move_arm",
            2,
            true_positives=7,
            positive_trials=9,
            source="bench",
        ),
        key=RANKINGS,
    )
    assert removed == [
        '    dcterms:source "assumed (no measurement in Sanchez et al., Tables 1-2)" ;',
        '    dcterms:created "2026-12-13"^^xsd:date ;',
        '    slip:provenance "assumed like move_base: no measurement for arm motion in the '
        'paper" .',
    ]
    assert added == [
        '    dcterms:source "bench" ;',
        "    slip:positiveTrials 9 ;",
        "    slip:truePositives 7 .",
    ]
    ranking = next(
        r
        for r in load_snapshot(kb, cache=False).kb.detector_rankings
        if (r.subject, r.context) == ("tactile_slip_detector", "move_arm")
    )
    assert (ranking.source, ranking.true_positives, ranking.rank) == ("bench", 7, 2)


def test_a_new_ranking_is_a_new_block_after_the_component_s_others(kb: Path) -> None:
    old = (kb / ABOX).read_text()
    change = {
        "op": "set_controller_rank",
        "controller": "hand_over_controller",
        "task": "pick",
        "rank": 3,
        "source": "bench",
    }
    removed, added = diff(kb, change)
    assert removed == []
    assert added == [
        "cob:ranking_hand_over_controller_pick a slip:ContextRanking ;",
        "    slip:rankedComponent cob:hand_over_controller ;",
        "    slip:forContext cob:pick ;",
        "    slip:rank 3 ;",
        '    dcterms:source "bench" .',
        "",
    ]
    # Right after the hand-over controller's only ranking.
    after = 'releases on slip_up; tighten-on-slip is the safe fallback that never releases" .\n'
    at = old.index(after) + len(after)
    assert (kb / ABOX).read_text() == old[:at] + "\n" + "\n".join(added[:-1]) + "\n" + old[at:]
    assert ("hand_over_controller", "pick", 3) in {
        (r.subject, r.context, r.rank)
        for r in load_snapshot(kb, cache=False).kb.controller_rankings
    }


def test_a_removed_ranking_takes_only_its_block_s_lines(kb: Path) -> None:
    old = (kb / RANKINGS).read_text().splitlines()
    start = old.index("cob:ranking_force_slip_detector_release a slip:ContextRanking ;")
    removed, added = diff(
        kb,
        {"op": "remove_detector_rank", "detector": "force_slip_detector", "motion": "release"},
        key=RANKINGS,
    )
    assert added == []
    assert removed == old[start : start + 13]
    assert old[start - 1].startswith("# release:")  # the comment above the block is kept
    assert ("force_slip_detector", "release") not in {
        (r.subject, r.context) for r in load_snapshot(kb, cache=False).kb.detector_rankings
    }


def test_a_new_prototype_and_task_context_keep_every_old_line(kb: Path) -> None:
    removed, added = diff(
        kb,
        {
            "op": "add_motion_prototype",
            "motion": "move_base",
            "name": "move_base_sideways",
            "label": "the base drives sideways",
            "values": {"base_y": 0.2, "base_x": 0.1},
        },
        key=SPACE,
    )
    assert removed == []
    assert added == [
        'ms:move_base_sideways a slip:Prototype ; rdfs:label "the base drives sideways" ;',
        "    slip:prototypeOf cob:move_base ;",
        "    slip:coordinate",
        "        [ slip:dimension ms:base_x ; slip:value 0.1 ] ,",
        "        [ slip:dimension ms:base_y ; slip:value 0.2 ] .",
        "",
    ]
    removed, added = diff(
        kb,
        {
            "op": "add_task_context",
            "name": "wipe",
            "label": "wipe a table",
            "miss_cost": 4,
            "false_alarm_cost": 2,
        },
        {
            "op": "set_controller_rank",
            "controller": "tighten_on_slip_controller",
            "task": "wipe",
            "rank": 1,
            "source": "bench",
        },
    )
    assert removed == []
    # One to a line, right after the other task contexts, as they are written.
    wipe_line = (
        'cob:wipe a slip:TaskContext ; rdfs:label "wipe a table" ; slip:missCost 4 ; '
        "slip:falseAlarmCost 2 ."
    )
    assert added[0] == wipe_line
    lines = (kb / ABOX).read_text().splitlines()
    assert lines[lines.index(wipe_line) - 1].startswith("cob:place a slip:TaskContext")
    assert "cob:ranking_tighten_on_slip_controller_wipe a slip:ContextRanking ;" in added
    snapshot = load_snapshot(kb, cache=False)
    assert snapshot.kb.conceptual_space is not None
    sideways = next(
        p for p in snapshot.kb.conceptual_space.prototypes if p.name == "move_base_sideways"
    )
    assert dict(sideways.values) == {"base_x": 0.1, "base_y": 0.2}
    wipe = next(t for t in snapshot.kb.task_contexts if t.name == "wipe")
    assert (wipe.miss_cost, wipe.false_alarm_cost) == (4, 2)


def test_a_removed_prototype_takes_its_lines(kb: Path) -> None:
    removed, added = diff(
        kb,
        {"op": "remove_motion_prototype", "motion": "move_base", "name": "move_base_turn"},
        key=SPACE,
    )
    assert added == []
    assert removed == [
        'ms:move_base_turn a slip:Prototype ; rdfs:label "the base turns on the spot" ;',
        "    slip:prototypeOf cob:move_base ;",
        "    slip:coordinate",
        "        [ slip:dimension ms:base_theta ; slip:value 0.3 ] .",
        "",
    ]


def test_what_cannot_be_patched_is_written_whole_and_still_right(kb: Path) -> None:
    # Two statements on one line: cutting one of them out is not done by guessing.
    edit(
        kb / RANKINGS,
        'arm motion in the paper" .\n\ncob:ranking_tactile_slip_detector_move_arm',
        'arm motion in the paper" . cob:ranking_tactile_slip_detector_move_arm',
    )
    out = applied(
        kb,
        {"op": "remove_detector_rank", "detector": "combined_slip_detector", "motion": "move_arm"},
    )
    assert list(out) == [RANKINGS]
    assert b"# " not in out[RANKINGS]  # the fallback: rdflib's serializer, without the comments
    rankings = {(r.subject, r.context) for r in load_snapshot(kb, cache=False).kb.detector_rankings}
    assert ("combined_slip_detector", "move_arm") not in rankings
    assert ("tactile_slip_detector", "move_arm") in rankings
    assert len(rankings) == 14


# --- what cannot be applied --------------------------------------------------------------------

_DETECTORS = "combined_slip_detector, force_slip_detector, tactile_slip_detector"

_REFUSED = [
    pytest.param(
        rank("nope", "move_base", 1),
        "changes.1.detector",
        "unknown_name",
        f"unknown detector 'nope'; valid: {_DETECTORS}",
        id="unknown-detector",
    ),
    pytest.param(
        rank("force_slip_detector", "pick", 1),
        "changes.1.motion",
        "unknown_name",
        "unknown motion context 'pick'; valid: grasp, hold, move_arm, move_base, release",
        id="task-as-motion",
    ),
    pytest.param(
        {
            "op": "set_controller_rank",
            "controller": "force_slip_detector",
            "task": "pick",
            "rank": 1,
        },
        "changes.1.controller",
        "unknown_name",
        "unknown controller 'force_slip_detector'; valid: force_minimising_controller, "
        "hand_over_controller, place_controller, tighten_on_slip_controller",
        id="detector-as-controller",
    ),
    pytest.param(
        {"op": "remove_controller_rank", "controller": "hand_over_controller", "task": "pick"},
        "changes.1.task",
        "no_ranking",
        "hand_over_controller has no ranking for task context 'pick' to remove; it is ranked "
        "for: hand_over",
        id="remove-missing-rank",
    ),
    pytest.param(
        {"op": "set_parameter", "component": "slip_fusion", "name": "gain", "value": 1.0},
        "changes.1.component",
        "unknown_name",
        "unknown detector or controller 'slip_fusion'; valid: combined_slip_detector, "
        "force_minimising_controller, force_slip_detector",
        id="unknown-component",
    ),
    pytest.param(
        {
            "op": "set_parameter",
            "component": "place_controller",
            "name": "relax_rate",
            "value": 0.1,
        },
        "changes.1.name",
        "unknown_name",
        "place_controller has no parameter 'relax_rate'; valid: gain, max_grip, min_grip, "
        "release_grip",
        id="unknown-parameter",
    ),
    pytest.param(
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "tare_samples",
            "value": 2.5,
        },
        "changes.1.value",
        "value_type",
        "force_slip_detector's parameter 'tare_samples' holds an integer; got a number: 2.5",
        id="number-for-integer",
    ),
    pytest.param(
        {
            "op": "set_parameter",
            "component": "force_slip_detector",
            "name": "direction",
            "value": "up",
        },
        "changes.1.value",
        "value_type",
        "force_slip_detector's parameter 'direction' holds a list of numbers; got a string",
        id="string-for-list",
    ),
    pytest.param(
        {
            "op": "add_motion_prototype",
            "motion": "hold",
            "name": "hold_wobble",
            "values": {"base_z": 0.1},
        },
        "changes.1.values.base_z",
        "unknown_name",
        "unknown dimension 'base_z'; valid: arm_1_joint, arm_2_joint",
        id="unknown-dimension",
    ),
    pytest.param(
        {"op": "add_motion_prototype", "motion": "grasp", "name": "grasp", "values": {}},
        "changes.1.name",
        "name_taken",
        "a prototype 'grasp' exists already",
        id="prototype-exists",
    ),
    pytest.param(
        {"op": "remove_motion_prototype", "motion": "grasp", "name": "move_base_turn"},
        "changes.1.name",
        "unknown_name",
        "grasp has no prototype 'move_base_turn'; that is a prototype of move_base",
        id="prototype-of-another-motion",
    ),
    pytest.param(
        {"op": "add_task_context", "name": "pick", "miss_cost": 1, "false_alarm_cost": 1},
        "changes.1.name",
        "name_taken",
        "'pick' names a task context already",
        id="task-exists",
    ),
    pytest.param(
        {"op": "add_task_context", "name": "tactile_flow", "miss_cost": 1, "false_alarm_cost": 1},
        "changes.1.name",
        "name_taken",
        "'tactile_flow' names a component already",
        id="task-named-like-a-component",
    ),
    pytest.param(
        {
            "op": "add_case",
            "name": "release_place_picks_force",
            "motion": "release",
            "task": "place",
            "detector": "force_slip_detector",
            "controller": "place_controller",
        },
        "changes.1.name",
        "name_taken",
        "a case 'release_place_picks_force' is in rules/cases.toml already",
        id="case-exists",
    ),
    pytest.param(
        {
            "op": "add_case",
            "name": "grasp_pick_with_laser",
            "motion": "grasp",
            "task": "pick",
            "sensors": ["wrench_sensor", "laser"],
            "detector": "none",
            "controller": "none",
        },
        "changes.1.sensors.1",
        "unknown_name",
        "unknown sensor 'laser'; valid: joint_state_sensor, tactile_sensor, wrench_sensor",
        id="case-unknown-sensor",
    ),
]


@pytest.mark.parametrize(("edit", "field", "check", "message"), _REFUSED)
def test_an_edit_that_cannot_be_made_is_located_and_says_what_is_valid(
    kb: Path, edit: dict[str, Any], field: str, check: str, message: str
) -> None:
    before = {p: p.read_bytes() for p in kb.rglob("*") if p.is_file()}
    # A good edit first: the bad one is located by its own index, and nothing is written.
    found = problems_of(kb, rank("force_slip_detector", "hold", 2), edit)
    assert len(found) == 1, found
    assert found[0][:2] == (field, check)
    assert found[0][2].startswith(message), found[0][2]
    assert {p: p.read_bytes() for p in kb.rglob("*") if p.is_file()} == before


def test_every_refused_edit_is_reported_at_once(kb: Path) -> None:
    found = problems_of(
        kb,
        rank("nope", "nowhere", 1),
        {"op": "remove_detector_rank", "detector": "force_slip_detector", "motion": "nowhere"},
    )
    assert [f[0] for f in found] == ["changes.0.detector", "changes.0.motion", "changes.1.motion"]


def test_a_long_list_of_valid_names_is_cut_at_twenty(kb: Path) -> None:
    tasks = [
        {"op": "add_task_context", "name": f"task_{i:02d}", "miss_cost": 1, "false_alarm_cost": 1}
        for i in range(17)
    ]
    found = problems_of(
        kb,
        *tasks,
        {"op": "set_controller_rank", "controller": "place_controller", "task": "wash", "rank": 1},
    )
    assert found == [
        (
            "changes.17.task",
            "unknown_name",
            "unknown task context 'wash'; valid: carry, hand_over, pick, place, task_00, "
            + ", ".join(f"task_{i:02d}" for i in range(1, 16))
            + ", ... (1 more)",
        ),
    ]


# --- what the model refuses --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        pytest.param({"op": "rename_detector", "detector": "x"}, "changes.0", id="unknown-op"),
        pytest.param({"detector": "x", "motion": "y", "rank": 1}, "changes.0", id="no-op"),
        pytest.param(
            {"op": "remove_detector_rank", "detector": "a", "motion": "b", "rank": 1},
            "changes.0.remove_detector_rank.rank",
            id="extra-field",
        ),
        pytest.param(
            rank("a b", "move_base", 1),
            "changes.0.set_detector_rank.detector",
            id="name-not-an-identifier",
        ),
        pytest.param(
            rank("a" * 129, "move_base", 1),
            "changes.0.set_detector_rank.detector",
            id="name-too-long",
        ),
        pytest.param(rank("a", "b", 0), "changes.0.set_detector_rank.rank", id="rank-zero"),
        pytest.param(rank("a", "b", "1"), "changes.0.set_detector_rank.rank", id="rank-string"),
        pytest.param(
            rank("a", "b", 1, false_positives=True),
            "changes.0.set_detector_rank.false_positives",
            id="count-bool",
        ),
        pytest.param(
            rank("a", "b", 1, negative_trials=-1),
            "changes.0.set_detector_rank.negative_trials",
            id="count-negative",
        ),
        pytest.param(
            {"op": "add_task_context", "name": "t", "miss_cost": 1},
            "changes.0.add_task_context.false_alarm_cost",
            id="missing-cost",
        ),
    ],
)
def test_the_model_refuses_malformed_edits(edit: dict[str, Any], where: str) -> None:
    with pytest.raises(ValidationError) as caught:
        changes(edit)
    locations = {".".join(str(p) for p in e["loc"]) for e in caught.value.errors()}
    assert any(loc.startswith(where) for loc in locations), locations


@pytest.mark.parametrize("count", [0, 101])
def test_a_change_list_has_one_to_a_hundred_edits(count: int) -> None:
    with pytest.raises(ValidationError):
        changes(*[rank("a", "b", 1)] * count)


def test_the_model_reads_json_with_null_counts() -> None:
    parsed = ChangeList.model_validate_json(
        '{"changes": [{"op": "set_detector_rank", "detector": "a", "motion": "b", "rank": 1,'
        ' "true_positives": null}]}'
    )
    (edit,) = parsed.changes
    assert "true_positives" in edit.model_fields_set and "false_positives" not in (
        edit.model_fields_set
    )
