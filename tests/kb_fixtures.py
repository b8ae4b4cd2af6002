"""Knowledge-base fixtures for the engine tests.

* :func:`paper_kb` builds the paper's knowledge base by hand as :class:`KnowledgeBase` values,
  so rules and engine can be tested apart from the Turtle files;
* :func:`copy_kb` copies the shipped ``ontology/`` and ``rules/`` to a temporary folder and
  :func:`edit` changes one file's text there, for the broken-knowledge-base tests.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from slipkb.ontology.model import (
    Component,
    Connection,
    Controller,
    DataType,
    Detector,
    KnowledgeBase,
    MotionContext,
    Port,
    Ranking,
    Robot,
    Sensor,
    TaskContext,
)
from slipkb.service.kb.paths import kb_paths

PAPER_FP = {  # Table 1: false positives out of 60 non-slip trials
    "grasp": {"tactile_slip_detector": 60, "force_slip_detector": 10, "combined_slip_detector": 0},
    "move_base": {"tactile_slip_detector": 1, "force_slip_detector": 51,
                  "combined_slip_detector": 0},
    "release": {"tactile_slip_detector": 50, "force_slip_detector": 1,
                "combined_slip_detector": 1},
}
PAPER_TP = {"tactile_slip_detector": 103, "force_slip_detector": 120, "combined_slip_detector": 96}
RANKS = {
    "grasp": ["combined_slip_detector", "force_slip_detector", "tactile_slip_detector"],
    "move_base": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
    "release": ["force_slip_detector", "combined_slip_detector", "tactile_slip_detector"],
    "move_arm": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
    "hold": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
}


def paper_kb() -> KnowledgeBase:
    """The paper's detectors, controllers, contexts and rankings, built by hand."""
    types = (
        DataType("wrench"),
        DataType("pressure_matrix"),
        DataType("joint_state"),
        DataType("slip_signal"),
        DataType("continuous_slip_signal", ("slip_signal",)),
        DataType("directional_slip_signal", ("slip_signal",), directional=True),
        DataType("signed_slip_signal", ("continuous_slip_signal", "directional_slip_signal"),
                 directional=True),
        DataType("unsigned_slip_signal", ("continuous_slip_signal",)),
        DataType("directional_slip_event", ("directional_slip_signal",), directional=True),
    )
    components = (
        Component("wrench_sensor", "sensor", (Port("wrench_out", "out", "wrench"),)),
        Component("tactile_sensor", "sensor", (Port("pressure_out", "out", "pressure_matrix"),)),
        Component("force_slip", "processing", (Port("wrench_in", "in", "wrench"),
                                               Port("slip_out", "out", "signed_slip_signal"))),
        Component("tactile_slip", "processing", (Port("pressure_in", "in", "pressure_matrix"),
                                                 Port("slip_out", "out", "unsigned_slip_signal"))),
        Component("combined_slip", "processing", (
            Port("force_in", "in", "signed_slip_signal"),
            Port("tactile_in", "in", "unsigned_slip_signal"),
            Port("event_out", "out", "directional_slip_event"))),
    )
    sensors = (
        Sensor("wrench_sensor", "wrench", 50.0),
        Sensor("tactile_sensor", "pressure_matrix", 30.0),
        Sensor("joint_state_sensor", "joint_state", 100.0),
    )
    force_edge = Connection("wrench_sensor", "wrench_out", "force_slip", "wrench_in")
    tactile_edge = Connection("tactile_sensor", "pressure_out", "tactile_slip", "pressure_in")
    detectors = (
        Detector("force_slip_detector", ("wrench_sensor", "force_slip"), (force_edge,),
                 "force_slip", "slip_out", "signed_slip_signal", frozenset({"wrench_sensor"})),
        Detector("tactile_slip_detector", ("tactile_sensor", "tactile_slip"), (tactile_edge,),
                 "tactile_slip", "slip_out", "unsigned_slip_signal",
                 frozenset({"tactile_sensor"})),
        Detector(
            "combined_slip_detector",
            ("wrench_sensor", "tactile_sensor", "force_slip", "tactile_slip", "combined_slip"),
            (force_edge, tactile_edge,
             Connection("force_slip", "slip_out", "combined_slip", "force_in"),
             Connection("tactile_slip", "slip_out", "combined_slip", "tactile_in")),
            "combined_slip", "event_out", "directional_slip_event",
            frozenset({"wrench_sensor", "tactile_sensor"}),
        ),
    )
    controllers = (
        Controller("tighten_on_slip_controller", "slip_in", "continuous_slip_signal"),
        Controller("hand_over_controller", "slip_in", "directional_slip_signal"),
        Controller("place_controller", "slip_in", "directional_slip_signal"),
        Controller("force_minimising_controller", "slip_in", "continuous_slip_signal"),
    )
    rankings = []
    for motion, order in RANKS.items():
        for rank, name in enumerate(order, start=1):
            fp = PAPER_FP.get(motion, {}).get(name)
            rankings.append(Ranking(
                name, motion, rank,
                false_positives=fp, negative_trials=60 if fp is not None else None,
                true_positives=PAPER_TP[name] if fp is not None else None,
                positive_trials=120 if fp is not None else None, source="paper"))
    controller_rankings = (
        Ranking("tighten_on_slip_controller", "pick", 1),
        Ranking("force_minimising_controller", "pick", 2),
        Ranking("tighten_on_slip_controller", "carry", 1),
        Ranking("force_minimising_controller", "carry", 2),
        Ranking("hand_over_controller", "hand_over", 1),
        Ranking("place_controller", "place", 1),
    )
    return KnowledgeBase(
        data_types=types,
        components=components,
        sensors=sensors,
        detectors=detectors,
        controllers=controllers,
        motion_contexts=tuple(MotionContext(m) for m in RANKS),
        task_contexts=(TaskContext("pick", 10, 1), TaskContext("place", 5, 2),
                       TaskContext("carry", 10, 1), TaskContext("hand_over", 3, 5)),
        detector_rankings=tuple(rankings),
        controller_rankings=controller_rankings,
        conceptual_space=None,
        robots=(Robot("care_o_bot_3", ("wrench_sensor", "tactile_sensor", "joint_state_sensor")),),
    )


def copy_kb(tmp_path: Path) -> Path:
    """Copy the shipped knowledge base (``ontology/`` and ``rules/``) into ``tmp_path/kb``."""
    shipped = kb_paths(None)
    root = tmp_path / "kb"
    for source, name in ((shipped.ontology_dir, "ontology"), (shipped.rules_dir, "rules")):
        shutil.copytree(source, root / name, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    return root


def edit(path: Path, old: str, new: str, *, count: int = 1) -> None:
    """Replace ``old`` by ``new`` in a file of a copied knowledge base (``old`` must occur)."""
    text = path.read_text(encoding="utf-8")
    if old not in text:
        raise AssertionError(f"{old!r} not found in {path}; the fixture is out of date")
    path.write_text(text.replace(old, new, count), encoding="utf-8")


def append(path: Path, text: str) -> None:
    """Append ``text`` to a file of a copied knowledge base."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(text)
