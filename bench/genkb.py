"""A generated knowledge base for the compile benchmark, built directly as KnowledgeBase values.

The generator skips Turtle on purpose: it measures the rule engine (facts export, clingo,
reading the table back), not rdflib. Detectors use the paper's two detector sensors (wrench,
tactile) alone or together, one processing component each, and output one of the paper's slip
signal types; every detector is ranked in every motion context (a random permutation, with
random FP/TP counts); controllers consume continuous or directional signals, each task ranks
three of them. Seeded, so every run builds the same knowledge base.
"""

from __future__ import annotations

import random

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

TYPES = (
    DataType("wrench"),
    DataType("pressure_matrix"),
    DataType("slip_signal"),
    DataType("continuous_slip_signal", ("slip_signal",)),
    DataType("directional_slip_signal", ("slip_signal",), directional=True),
    DataType("signed_slip_signal", ("continuous_slip_signal", "directional_slip_signal"), True),
    DataType("unsigned_slip_signal", ("continuous_slip_signal",)),
    DataType("directional_slip_event", ("directional_slip_signal",), True),
)
OUTPUTS = ("signed_slip_signal", "unsigned_slip_signal", "directional_slip_event")
INPUTS = ("continuous_slip_signal", "directional_slip_signal")
SENSORS = {
    "wrench_sensor": ("wrench_out", "wrench"),
    "tactile_sensor": ("pressure_out", "pressure_matrix"),
}


def generate(
    detectors: int = 200, motions: int = 40, tasks: int = 20, controllers: int = 10, seed: int = 7
) -> KnowledgeBase:
    """A knowledge base with the given numbers of detectors and contexts."""
    rng = random.Random(seed)
    components = [
        Component(name, "sensor", (Port(port, "out", dtype),))
        for name, (port, dtype) in SENSORS.items()
    ]
    dets = []
    for i in range(detectors):
        used = rng.choice(
            (("wrench_sensor",), ("tactile_sensor",), ("wrench_sensor", "tactile_sensor"))
        )
        proc = f"proc_{i}"
        out_type = rng.choice(OUTPUTS)
        ports = [Port(f"in_{s}", "in", SENSORS[s][1]) for s in used]
        components.append(Component(proc, "processing", (*ports, Port("out", "out", out_type))))
        edges = tuple(Connection(s, SENSORS[s][0], proc, f"in_{s}") for s in used)
        dets.append(
            Detector(f"detector_{i}", (*used, proc), edges, proc, "out", out_type, frozenset(used))
        )
    ctls = [Controller(f"controller_{i}", "slip_in", INPUTS[i % 2]) for i in range(controllers)]
    motion_names = [f"motion_{i}" for i in range(motions)]
    task_names = [f"task_{i}" for i in range(tasks)]
    rankings = []
    for motion in motion_names:
        order = list(range(detectors))
        rng.shuffle(order)
        for rank, index in enumerate(order, start=1):
            rankings.append(
                Ranking(
                    f"detector_{index}",
                    motion,
                    rank,
                    false_positives=rng.randint(0, 60),
                    negative_trials=60,
                    true_positives=rng.randint(30, 120),
                    positive_trials=120,
                )
            )
    controller_rankings = []
    for task in task_names:
        chosen = rng.sample(range(controllers), 3)
        controller_rankings.extend(
            Ranking(f"controller_{c}", task, r) for r, c in enumerate(chosen, start=1)
        )
    return KnowledgeBase(
        data_types=TYPES,
        components=tuple(components),
        sensors=tuple(Sensor(name, dtype, 50.0) for name, (_port, dtype) in SENSORS.items()),
        detectors=tuple(dets),
        controllers=tuple(ctls),
        motion_contexts=tuple(MotionContext(m) for m in motion_names),
        task_contexts=tuple(
            TaskContext(t, rng.randint(1, 10), rng.randint(1, 10)) for t in task_names
        ),
        detector_rankings=tuple(rankings),
        controller_rankings=tuple(controller_rankings),
        conceptual_space=None,
        robots=(Robot("generated_robot", tuple(SENSORS)),),
    )
