"""``slipkb prototypes learn``: mean joint velocity per label, as Turtle the KB reads."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from kb_fixtures import copy_kb
from rdflib import Graph, Namespace
from rdflib.namespace import RDF
from slipkb.clients.cli import main
from slipkb.detectors.algorithms.streams import JointStream, Labels, Recording
from slipkb.detectors.io.recordings import write_bag
from slipkb.service.kb.extract import extract
from slipkb.service.kb.loader import load_graph
from slipkb.service.kb.paths import kb_paths

SLIP = Namespace("https://slipkb.org/ns#")
MS = Namespace("https://slipkb.org/motion#")
COB = Namespace("https://slipkb.org/cob3#")

DIMS = kb_paths(None)  # resolved once; the packaged knowledge base
HAND = ("sdh_thumb_2_joint", "sdh_thumb_3_joint", "sdh_finger_12_joint", "sdh_finger_13_joint",
        "sdh_finger_22_joint", "sdh_finger_23_joint")

# (label, seconds, velocity per joint while the label lasts)
SCRIPT: tuple[tuple[str, float, dict[str, float]], ...] = (
    ("hold", 1.0, {}),
    ("grasp", 1.0, dict.fromkeys(HAND, 0.4)),
    ("move_base", 2.0, {"base_x": 0.25}),
    ("release", 1.0, dict.fromkeys(HAND, -0.4)),
    ("hold", 1.0, {}),
)


@functools.cache
def _dimensions() -> tuple[str, ...]:
    """The shipped conceptual space's dimensions (read once)."""
    kb = extract(load_graph(DIMS.ontology_dir))
    assert kb.conceptual_space is not None
    return kb.conceptual_space.dimensions


def labelled_bag(path: Path, *, extra_label: str | None = None) -> Path:
    """Joint states at 100 Hz following SCRIPT (plus 0.01 rad/s noise) and /label messages."""
    rng = np.random.default_rng(3)
    dims = _dimensions()
    rows, times, label_t, label_names = [], [], [], []
    t = 0.0
    script = list(SCRIPT) + ([(extra_label, 0.5, {})] if extra_label else [])
    for name, seconds, velocity in script:
        label_t.append(t)
        label_names.append(name)
        for _ in range(round(seconds * 100)):
            times.append(t)
            rows.append([velocity.get(d, 0.0) for d in dims])
            t = round(t + 0.01, 9)
    vel = np.asarray(rows) + rng.normal(0, 0.01, (len(rows), len(dims)))
    joints = JointStream(np.asarray(times), dims, np.cumsum(vel, axis=0) * 0.01, vel)
    labels = Labels(np.asarray(label_t), tuple(label_names))
    return write_bag(path, Recording(start_ns=10**18, joints=joints, labels=labels))


def _values(graph: Graph, proto: str) -> dict[str, float]:
    out = {}
    for coord in graph.objects(MS[proto], SLIP.coordinate):
        dim = graph.value(coord, SLIP.dimension)
        out[str(dim).rsplit("#", 1)[1]] = float(graph.value(coord, SLIP.value))  # type: ignore[arg-type]
    return out


def test_learned_prototypes_parse_and_have_the_mean_velocities(tmp_path: Path) -> None:
    bag = labelled_bag(tmp_path / "labelled.bag")
    out = tmp_path / "learned.ttl"
    assert main(["prototypes", "learn", "--bag", str(bag), "--out", str(out)]) == 0
    graph = Graph().parse(out, format="turtle")
    protos = {str(p).rsplit("#", 1)[1] for p in graph.subjects(RDF.type, SLIP.Prototype)}
    assert protos == {"hold", "grasp", "move_base", "release"}
    for name in protos:
        assert graph.value(MS[name], SLIP.prototypeOf) == COB[name]
    grasp = _values(graph, "grasp")
    assert set(grasp) >= set(HAND)
    for joint in HAND:
        assert grasp[joint] == pytest.approx(0.4, abs=0.005)
        assert _values(graph, "release")[joint] == pytest.approx(-0.4, abs=0.005)
    assert _values(graph, "move_base")["base_x"] == pytest.approx(0.25, abs=0.005)
    # Noise averages out: no hold coordinate is larger than a few mrad/s.
    assert all(abs(v) < 0.005 for v in _values(graph, "hold").values())
    # hold appears twice in the script: one prototype from both segments.
    label = str(graph.value(MS.hold, Namespace("http://www.w3.org/2000/01/rdf-schema#").label))
    assert "200 samples in 2 segments" in label


def test_learned_file_replaces_the_shipped_motion_space(tmp_path: Path) -> None:
    """The output is in the ontology's form: the knowledge base loads it in place of
    motion_space.ttl, with the same domains and the learned prototypes."""
    kb_dir = copy_kb(tmp_path)
    bag = labelled_bag(tmp_path / "labelled.bag")
    target = kb_dir / "ontology" / "motion_space.ttl"
    assert main(["prototypes", "learn", "--bag", str(bag), "--kb", str(kb_dir),
                 "--out", str(target)]) == 0
    kb = extract(load_graph(kb_dir / "ontology"))
    space = kb.conceptual_space
    assert space is not None
    assert space.dimensions == _dimensions()
    assert {p.name: p.concept for p in space.prototypes} == {
        "hold": "hold", "grasp": "grasp", "move_base": "move_base", "release": "release"
    }
    move_base = next(p for p in space.prototypes if p.name == "move_base")
    assert move_base.values["base_x"] == pytest.approx(0.25, abs=0.005)


def test_label_that_is_no_motion_context_needs_a_mapping(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = labelled_bag(tmp_path / "labelled.bag", extra_label="slip_downwards")
    assert main(["prototypes", "learn", "--bag", str(bag)]) == 2
    err = capsys.readouterr().err
    assert "slip_downwards" in err and "valid: grasp, hold, move_arm, move_base, release" in err
    assert "--map" in err
    out = tmp_path / "mapped.ttl"
    assert main(["prototypes", "learn", "--bag", str(bag), "--map", "slip_downwards=hold",
                 "--out", str(out)]) == 0
    graph = Graph().parse(out, format="turtle")
    assert graph.value(MS.slip_downwards, SLIP.prototypeOf) == COB.hold
    out2 = tmp_path / "ignored.ttl"
    assert main(["prototypes", "learn", "--bag", str(bag), "--ignore", "slip_downwards",
                 "--out", str(out2)]) == 0
    assert (MS.slip_downwards, RDF.type, SLIP.Prototype) not in Graph().parse(out2)


def test_trim_skips_the_start_of_each_label(tmp_path: Path) -> None:
    bag = labelled_bag(tmp_path / "labelled.bag")
    out = tmp_path / "trim.ttl"
    assert main(["prototypes", "learn", "--bag", str(bag), "--trim", "0.5", "--out",
                 str(out)]) == 0
    graph = Graph().parse(out, format="turtle")
    label = str(graph.value(MS.grasp, Namespace("http://www.w3.org/2000/01/rdf-schema#").label))
    assert "50 samples" in label  # 1 s at 100 Hz, first 0.5 s skipped


def test_a_bag_without_labels_is_a_located_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dims = _dimensions()
    joints = JointStream(np.arange(10) * 0.01, dims, np.zeros((10, len(dims))),
                         np.zeros((10, len(dims))))
    bag = write_bag(tmp_path / "nolabels.bag", Recording(start_ns=10**18, joints=joints))
    assert main(["prototypes", "learn", "--bag", str(bag)]) == 2
    err = capsys.readouterr().err
    assert "/label" in err and "/joint_states" in err
