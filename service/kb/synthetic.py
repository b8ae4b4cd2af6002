"""Knowledge bases built directly as values, without Turtle: the paper's and generated ones.

* :func:`paper_kb` is the paper's robot, detectors, controllers, contexts and rankings (Tables
  1-2), written out by hand, so the rules and the engine can be tested apart from the Turtle
  files (and a test checks that both say the same);
* :func:`generate` builds a knowledge base of any size for benchmarks and property tests.
  The robot has N detector sensors (by default the paper's two, wrench and tactile; more are
  further wrench and tactile sensors, :func:`generated_sensors`); each detector is a graph the
  registered algorithms run, on a random choice of one wrench sensor (force projection: a
  signed signal), one tactile sensor (tactile flow: unsigned) or one of each (both, fused: a
  directional event), so a generated knowledge base validates like a hand-written one and its
  detectors could run; every detector is ranked in every motion
  context (a random permutation with random FP/TP counts); controllers consume continuous or
  directional signals and each task ranks three of them. Seeded, so the same arguments build
  the same knowledge base; its decision table has motions x tasks x 2^N scenarios.

Both share the paper's data types and sensors (:data:`DATA_TYPES`, :data:`SENSOR_PORTS`).
:mod:`slipkb.service.kb.writer` writes either as a knowledge-base folder of Turtle files.
"""

from __future__ import annotations

import random
from itertools import combinations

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
    frozen_mapping,
)

#: The port data types of the vocabulary (``ontology/slipkb.ttl``), with their super types.
DATA_TYPES = (
    DataType("wrench"),
    DataType("pressure_matrix"),
    DataType("joint_state"),
    DataType("slip_signal"),
    DataType("continuous_slip_signal", ("slip_signal",)),
    DataType("directional_slip_signal", ("slip_signal",), directional=True),
    DataType(
        "signed_slip_signal",
        ("continuous_slip_signal", "directional_slip_signal"),
        directional=True,
    ),
    DataType("unsigned_slip_signal", ("continuous_slip_signal",)),
    DataType("directional_slip_event", ("directional_slip_signal",), directional=True),
)
#: The detector sensors: name -> (out port, data type).
SENSOR_PORTS = {
    "wrench_sensor": ("wrench_out", "wrench"),
    "tactile_sensor": ("pressure_out", "pressure_matrix"),
}
#: The most detector sensors one generated detector uses (the paper's combined detector: 2).
MAX_DETECTOR_SENSORS = 2
#: What a generated controller may consume.
CONTROLLER_INPUTS = ("continuous_slip_signal", "directional_slip_signal")

#: Table 1 of the paper: false positives out of 60 non-slip trials, per action.
PAPER_FP = {
    "grasp": {"tactile_slip_detector": 60, "force_slip_detector": 10, "combined_slip_detector": 0},
    "move_base": {
        "tactile_slip_detector": 1,
        "force_slip_detector": 51,
        "combined_slip_detector": 0,
    },
    "release": {"tactile_slip_detector": 50, "force_slip_detector": 1, "combined_slip_detector": 1},
}
#: Table 2 of the paper: true positives out of 120 slip trials.
PAPER_TP = {"tactile_slip_detector": 103, "force_slip_detector": 120, "combined_slip_detector": 96}
#: The detector rankings per motion context, best first (as ``ontology/detector_rankings.ttl``).
PAPER_RANKS = {
    "grasp": ["combined_slip_detector", "force_slip_detector", "tactile_slip_detector"],
    "move_base": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
    "release": ["force_slip_detector", "combined_slip_detector", "tactile_slip_detector"],
    "move_arm": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
    "hold": ["combined_slip_detector", "tactile_slip_detector", "force_slip_detector"],
}


def generated_sensors(count: int) -> dict[str, tuple[str, str]]:
    """The detector sensors of a generated robot: name -> (out port, data type).

    The first two are the paper's (:data:`SENSOR_PORTS`), so ``count=2`` is the paper's robot;
    ``sensor_2``, ``sensor_3``, ... alternate between a further wrench and a further tactile
    sensor (a second wrist, more tactile pads), the only raw types a slip detector reads.

    Args:
        count: How many (at least 1).

    Raises:
        ValueError: ``count`` is below 1 (a detector needs a sensor).
    """
    if count < 1:
        raise ValueError(f"a generated robot needs at least 1 detector sensor, not {count}")
    sensors = dict(list(SENSOR_PORTS.items())[:count])
    for i in range(len(sensors), count):
        sensors[f"sensor_{i}"] = (f"sensor_{i}_out", "wrench" if i % 2 == 0 else "pressure_matrix")
    return sensors


def _sensor_components(sensors: dict[str, tuple[str, str]] = SENSOR_PORTS) -> list[Component]:
    return [
        Component(name, "sensor", (Port(port, "out", dtype),))
        for name, (port, dtype) in sensors.items()
    ]


def paper_kb() -> KnowledgeBase:
    """The paper's detectors, controllers, contexts and rankings, built by hand."""
    components = (
        *_sensor_components(),
        Component(
            "force_slip",
            "processing",
            (Port("wrench_in", "in", "wrench"), Port("slip_out", "out", "signed_slip_signal")),
            algorithm="force_projection",
        ),
        Component(
            "tactile_slip",
            "processing",
            (
                Port("pressure_in", "in", "pressure_matrix"),
                Port("slip_out", "out", "unsigned_slip_signal"),
            ),
            algorithm="tactile_flow",
        ),
        Component(
            "combined_slip",
            "processing",
            (
                Port("force_in", "in", "signed_slip_signal"),
                Port("tactile_in", "in", "unsigned_slip_signal"),
                Port("event_out", "out", "directional_slip_event"),
            ),
            algorithm="slip_fusion",
        ),
    )
    sensors = (
        Sensor("wrench_sensor", "wrench", 50.0),
        Sensor("tactile_sensor", "pressure_matrix", 30.0),
        Sensor("joint_state_sensor", "joint_state", 100.0),
    )
    force_edge = Connection("wrench_sensor", "wrench_out", "force_slip", "wrench_in")
    tactile_edge = Connection("tactile_sensor", "pressure_out", "tactile_slip", "pressure_in")
    detectors = (
        Detector(
            "force_slip_detector",
            ("wrench_sensor", "force_slip"),
            (force_edge,),
            "force_slip",
            "slip_out",
            "signed_slip_signal",
            frozenset({"wrench_sensor"}),
            frozen_mapping({"threshold": 1.5}),
        ),
        Detector(
            "tactile_slip_detector",
            ("tactile_sensor", "tactile_slip"),
            (tactile_edge,),
            "tactile_slip",
            "slip_out",
            "unsigned_slip_signal",
            frozenset({"tactile_sensor"}),
            frozen_mapping({"threshold": 0.001}),
        ),
        Detector(
            "combined_slip_detector",
            ("wrench_sensor", "tactile_sensor", "force_slip", "tactile_slip", "combined_slip"),
            (
                force_edge,
                tactile_edge,
                Connection("force_slip", "slip_out", "combined_slip", "force_in"),
                Connection("tactile_slip", "slip_out", "combined_slip", "tactile_in"),
            ),
            "combined_slip",
            "event_out",
            "directional_slip_event",
            frozenset({"wrench_sensor", "tactile_sensor"}),
            frozen_mapping({"force_threshold": 1.5, "tactile_threshold": 0.001}),
        ),
    )
    controllers = (
        _controller("tighten_on_slip_controller", "continuous_slip_signal"),
        _controller("hand_over_controller", "directional_slip_signal"),
        _controller("place_controller", "directional_slip_signal"),
        Controller(
            "force_minimising_controller", "slip_in", "continuous_slip_signal",
            algorithm="force_minimising",
        ),
    )
    rankings: list[Ranking] = []
    for motion, order in PAPER_RANKS.items():
        for rank, name in enumerate(order, start=1):
            fp = PAPER_FP.get(motion, {}).get(name)
            measured = fp is not None
            rankings.append(
                Ranking(
                    name,
                    motion,
                    rank,
                    false_positives=fp,
                    negative_trials=60 if measured else None,
                    true_positives=PAPER_TP[name] if measured else None,
                    positive_trials=120 if measured else None,
                    source="paper",
                )
            )
    controller_rankings = (
        Ranking("tighten_on_slip_controller", "pick", 1),
        Ranking("force_minimising_controller", "pick", 2),
        Ranking("tighten_on_slip_controller", "carry", 1),
        Ranking("force_minimising_controller", "carry", 2),
        Ranking("hand_over_controller", "hand_over", 1),
        Ranking("place_controller", "place", 1),
    )
    return KnowledgeBase(
        data_types=DATA_TYPES,
        components=components,
        sensors=sensors,
        detectors=detectors,
        controllers=controllers,
        motion_contexts=tuple(MotionContext(m) for m in PAPER_RANKS),
        task_contexts=(
            TaskContext("pick", 10, 1),
            TaskContext("place", 5, 2),
            TaskContext("carry", 10, 1),
            TaskContext("hand_over", 3, 5),
        ),
        detector_rankings=tuple(rankings),
        controller_rankings=controller_rankings,
        conceptual_space=None,
        robots=(Robot("care_o_bot_3", ("wrench_sensor", "tactile_sensor", "joint_state_sensor")),),
    )


def generate(
    detectors: int = 200,
    motions: int = 40,
    tasks: int = 20,
    controllers: int = 10,
    seed: int = 7,
    optional_sensors: int = 2,
) -> KnowledgeBase:
    """A knowledge base with the given numbers of detectors, contexts, controllers and sensors.

    With two sensors the subsets to choose from are the paper's three, (wrench,), (tactile,),
    (wrench, tactile), in that order.

    Args:
        detectors: detectors, each ranked in every motion context.
        motions: motion contexts (``motion_0``, ...).
        tasks: task contexts (``task_0``, ...), each ranking three controllers.
        controllers: controllers (at least 3).
        seed: the random generator's seed.
        optional_sensors: the robot's detector sensors (:func:`generated_sensors`), each of
            which a scenario may lack: the decision table has motions x tasks x
            2^optional_sensors scenarios.

    Raises:
        ValueError: fewer than 3 controllers for the tasks to rank, or fewer than 1 sensor.
    """
    if tasks and controllers < 3:
        raise ValueError(f"every task ranks three controllers: need at least 3, not {controllers}")
    sensor_ports = generated_sensors(optional_sensors)
    # Smallest first, in sensor order: for the paper's two sensors, the order of the choice
    # this replaced, (wrench,), (tactile,), (wrench, tactile).
    # Only the graphs the registered algorithms can run: one wrench sensor (force projection),
    # one tactile sensor (tactile flow) or one of each (both, fused).
    subsets = [
        used
        for size in range(1, min(MAX_DETECTOR_SENSORS, len(sensor_ports)) + 1)
        for used in combinations(sensor_ports, size)
        if _runnable([sensor_ports[s][1] for s in used])
    ]
    rng = random.Random(seed)
    components = _sensor_components(sensor_ports)
    dets = []
    for i in range(detectors):
        used = rng.choice(subsets)
        parts, detector = _generated_detector(i, used, sensor_ports)
        components.extend(parts)
        dets.append(detector)
    ctls = [_controller(f"controller_{i}", CONTROLLER_INPUTS[i % 2]) for i in range(controllers)]
    motion_names = [f"motion_{i}" for i in range(motions)]
    task_names = [f"task_{i}" for i in range(tasks)]
    rankings: list[Ranking] = []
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
    controller_rankings: list[Ranking] = []
    for task in task_names:
        chosen = rng.sample(range(controllers), 3)
        controller_rankings.extend(
            Ranking(f"controller_{c}", task, r) for r, c in enumerate(chosen, start=1)
        )
    return KnowledgeBase(
        data_types=tuple(t for t in DATA_TYPES if t.name != "joint_state"),
        components=tuple(components),
        sensors=tuple(Sensor(name, dtype, 50.0) for name, (_port, dtype) in sensor_ports.items()),
        detectors=tuple(dets),
        controllers=tuple(ctls),
        # no conceptual space is generated: the motions are given from outside (commanded)
        motion_contexts=tuple(MotionContext(m, commanded=True) for m in motion_names),
        task_contexts=tuple(
            TaskContext(t, rng.randint(1, 10), rng.randint(1, 10)) for t in task_names
        ),
        detector_rankings=tuple(rankings),
        controller_rankings=tuple(controller_rankings),
        conceptual_space=None,
        robots=(Robot("generated_robot", tuple(sensor_ports)),),
    )


#: The registered controller algorithm that consumes each generated controller's input type.
_CONTROLLER_ALGORITHMS = {
    "continuous_slip_signal": "tighten_on_slip",
    "directional_slip_signal": "release_on_slip_up",
}
#: The registered algorithm that reads each raw type, its output and its threshold.
_READERS = {
    "wrench": ("force_projection", "signed_slip_signal", "force_threshold", 1.5),
    "pressure_matrix": ("tactile_flow", "unsigned_slip_signal", "tactile_threshold", 0.001),
}


def _controller(name: str, input_type: str) -> Controller:
    return Controller(name, "slip_in", input_type, algorithm=_CONTROLLER_ALGORITHMS[input_type])


def _runnable(types: list[str]) -> bool:
    """One sensor of a raw type, or one wrench and one tactile sensor (fused)."""
    return sorted(types) in (["wrench"], ["pressure_matrix"], ["pressure_matrix", "wrench"])


def _generated_detector(
    i: int, used: tuple[str, ...], sensor_ports: dict[str, tuple[str, str]]
) -> tuple[list[Component], Detector]:
    """Detector ``i`` on ``used``: a reader per sensor and, for two, their fusion."""
    components: list[Component] = []
    edges: list[Connection] = []
    parameters: dict[str, float] = {}
    readers = []
    for sensor in used:
        port, raw = sensor_ports[sensor]
        algorithm, out_type, fused_name, threshold = _READERS[raw]
        name = f"{algorithm}_{i}_{sensor}"
        components.append(
            Component(
                name, "processing",
                (Port(f"{name}_in", "in", raw), Port(f"{name}_out", "out", out_type)),
                algorithm=algorithm,
            )
        )
        edges.append(Connection(sensor, port, name, f"{name}_in"))
        readers.append((name, out_type))
        parameters[fused_name if len(used) > 1 else "threshold"] = threshold
    if len(readers) == 1:
        output, out_type = readers[0]
    else:
        output, out_type = f"slip_fusion_{i}", "directional_slip_event"
        ins = [Port(f"{output}_{t}", "in", t) for _, t in readers]
        components.append(
            Component(
                output, "processing", (*ins, Port(f"{output}_out", "out", out_type)),
                algorithm="slip_fusion",
            )
        )
        edges += [Connection(r, f"{r}_out", output, f"{output}_{t}") for r, t in readers]
    members = (*used, *(c.name for c in components))
    detector = Detector(
        f"detector_{i}", members, tuple(edges), output, f"{output}_out", out_type,
        frozenset(used), frozen_mapping(parameters),
    )
    return components, detector
