"""Generated knowledge bases: :func:`generate`'s sizes and sensors, and :func:`write_kb`.

A knowledge base written as Turtle must read back as the value it was written from (the round
trip), and a generated folder must go through the real path as it is: ``slipkb validate``,
``decide`` and ``test --kb DIR``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from cli_runner import slipkb
from slipkb.ontology.model import Component, Connection, KnowledgeBase, Ranking
from slipkb.service.kb.extract import extract
from slipkb.service.kb.loader import load_graph
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.synthetic import MAX_DETECTOR_SENSORS, generate, paper_kb
from slipkb.service.kb.writer import DEFAULT_SOURCE, write_kb


def _plain(value: Any) -> Any:
    """A value as JSON-able data with every set sorted, so its hash is the same in any run."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return [type(value).__name__, fields]
    if isinstance(value, frozenset):
        return sorted(_plain(v) for v in value)
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in sorted(value.items())}
    return value


def _fingerprint(kb: KnowledgeBase) -> str:
    return hashlib.sha256(json.dumps(_plain(kb), sort_keys=True).encode()).hexdigest()


def _name(item: Any) -> str:
    return str(item.name)


def _ranking_key(r: Ranking) -> tuple[str, str, int]:
    return (r.context, r.subject, r.rank)


def _connection_key(c: Connection) -> tuple[str, str, str, str]:
    return (c.source, c.source_port, c.target, c.target_port)


def _canonical(kb: KnowledgeBase) -> KnowledgeBase:
    """``kb`` ordered as extraction orders it, a ranking without a source given write_kb's.

    Data types and sources are left out: the written folder's data types are the vocabulary's
    (with labels, and ``joint_state`` that a generated base leaves out), compared apart.
    """

    def rankings(items: tuple[Ranking, ...]) -> tuple[Ranking, ...]:
        return tuple(
            sorted((replace(r, source=r.source or DEFAULT_SOURCE) for r in items), key=_ranking_key)
        )

    return replace(
        kb,
        data_types=(),
        components=tuple(
            sorted(
                (replace(c, ports=tuple(sorted(c.ports, key=_name))) for c in kb.components),
                key=_name,
            )
        ),
        sensors=tuple(sorted(kb.sensors, key=_name)),
        detectors=tuple(
            sorted(
                (
                    replace(
                        d,
                        components=tuple(sorted(d.components)),
                        connections=tuple(sorted(d.connections, key=_connection_key)),
                    )
                    for d in kb.detectors
                ),
                key=_name,
            )
        ),
        controllers=tuple(sorted(kb.controllers, key=_name)),
        motion_contexts=tuple(sorted(kb.motion_contexts, key=_name)),
        task_contexts=tuple(sorted(kb.task_contexts, key=_name)),
        detector_rankings=rankings(kb.detector_rankings),
        controller_rankings=rankings(kb.controller_rankings),
        robots=tuple(
            sorted((replace(r, sensors=tuple(sorted(r.sensors))) for r in kb.robots), key=_name)
        ),
        sources=(),
    )


def _round_trip(kb: KnowledgeBase, out: Path) -> KnowledgeBase:
    write_kb(kb, out)
    return extract(load_graph(out / "ontology"))


def _assert_types_read_back(kb: KnowledgeBase, back: KnowledgeBase) -> None:
    read = {t.name: (t.parents, t.directional) for t in back.data_types}
    assert {t.name: (t.parents, t.directional) for t in kb.data_types}.items() <= read.items()


# --- generate ------------------------------------------------------------------------------------


def test_generate_with_default_arguments_is_unchanged() -> None:
    """The fingerprints of the benchmarks' knowledge base (bench_kb's figures and the tests that
    use ``generate`` stay comparable). Taken again in issue 9: the motion contexts became
    ``commanded`` (a generated knowledge base has no conceptual space) and every detector a
    graph of registered algorithms (a wrench reader, a tactile reader, or both fused), which
    changed the random draws. In issue 12 a knowledge base gained its motion arbitration (the
    default here): the draws are unchanged."""
    kb = generate()
    assert _fingerprint(kb) == "76a2d40d48ff780e22fb2c0864cbe94771a8e803410c8ab394416d9b6bb39de3"
    assert (len(kb.components), len(kb.detectors), len(kb.detector_rankings)) == (336, 200, 8000)
    assert kb.robots[0].sensors == ("wrench_sensor", "tactile_sensor")
    assert kb.detectors[0].sensors == frozenset({"tactile_sensor"})
    assert (kb.task_contexts[0].miss_cost, kb.task_contexts[0].false_alarm_cost) == (8, 8)
    small = generate(detectors=20, motions=5, tasks=4, controllers=5, seed=3)
    assert _fingerprint(small) == (
        "ef3ee6721a1184a5b104fe6a41210d30055b21f211a8f2d9860d40fe71767009"
    )
    assert generate(optional_sensors=2) == kb


def test_generate_gives_the_robot_n_detector_sensors() -> None:
    kb = generate(detectors=60, motions=2, tasks=2, optional_sensors=5, seed=11)
    names = ("wrench_sensor", "tactile_sensor", "sensor_2", "sensor_3", "sensor_4")
    assert kb.robots[0].sensors == names
    assert [(s.name, s.data_type) for s in kb.sensors] == [
        ("wrench_sensor", "wrench"),
        ("tactile_sensor", "pressure_matrix"),
        ("sensor_2", "wrench"),
        ("sensor_3", "pressure_matrix"),
        ("sensor_4", "wrench"),
    ]
    used = [d.sensors for d in kb.detectors]
    assert all(1 <= len(s) <= MAX_DETECTOR_SENSORS and s <= set(names) for s in used)
    assert {len(s) for s in used} == {1, 2}
    # every detector is a graph the registered algorithms run: one of each raw type at most
    assert all(
        sorted(kb.sensor(n).data_type for n in s) in (["wrench"], ["pressure_matrix"],
                                                    ["pressure_matrix", "wrench"])
        for s in used
    )
    assert set().union(*used) == set(names)
    assert generate(detectors=60, motions=2, tasks=2, optional_sensors=5, seed=11) == kb
    assert generate(detectors=60, motions=2, tasks=2, optional_sensors=5, seed=12) != kb
    assert generate(detectors=5, motions=1, tasks=1, optional_sensors=1).robots[0].sensors == (
        "wrench_sensor",
    )
    with pytest.raises(ValueError, match="at least 1 detector sensor"):
        generate(optional_sensors=0)
    with pytest.raises(ValueError, match="at least 3"):
        generate(controllers=2)


# --- write_kb: the round trip --------------------------------------------------------------------


def test_the_packaged_knowledge_base_reads_back_as_it_was(tmp_path: Path) -> None:
    """Everything the values can say: pads, devices, labels, parameters (vectors, matrices),
    rankings with counts and composed sources, the conceptual space."""
    packaged = extract(load_graph(kb_paths(None).ontology_dir))
    back = _round_trip(packaged, tmp_path / "kb")
    assert replace(back, sources=()) == replace(packaged, sources=())


def test_paper_kb_reads_back_as_it_was(tmp_path: Path) -> None:
    """Up to what a Turtle file cannot leave out: a sensor is a component (with no ports when
    the value has none, as paper_kb's joint_state_sensor)."""
    kb = paper_kb()
    back = _round_trip(kb, tmp_path / "kb")
    _assert_types_read_back(kb, back)
    joint_states = Component("joint_state_sensor", "sensor", ())
    expected = _canonical(replace(kb, components=(*kb.components, joint_states)))
    assert _canonical(back) == expected
    assert {r.source for r in back.detector_rankings} == {"paper"}


@pytest.mark.parametrize(
    ("size", "seed"),
    [
        ({"detectors": 10, "motions": 5, "tasks": 4, "optional_sensors": 3, "controllers": 5}, 1),
        ({"detectors": 25, "motions": 3, "tasks": 6, "optional_sensors": 6}, 2),
        ({"detectors": 4, "motions": 2, "tasks": 2, "optional_sensors": 1, "controllers": 3}, 3),
        ({"detectors": 40, "motions": 8, "tasks": 5}, 7),
    ],
)
def test_generated_knowledge_bases_read_back_as_they_were(
    tmp_path: Path, size: dict[str, int], seed: int
) -> None:
    kb = generate(**size, seed=seed)
    back = _round_trip(kb, tmp_path / "kb")
    _assert_types_read_back(kb, back)
    assert _canonical(back) == _canonical(kb)


def test_write_kb_copies_the_rules_and_refuses_a_folder_in_use(tmp_path: Path) -> None:
    kb = generate(detectors=3, motions=1, tasks=1, controllers=3)
    files = write_kb(kb, tmp_path / "kb")
    rules = sorted(p.name for p in (tmp_path / "kb" / "rules").iterdir())
    packaged = sorted(p.name for p in kb_paths(None).rules_dir.glob("*.lp"))
    assert rules == sorted([*packaged, "cases.toml", "strategies.toml"])
    assert {p.name for p in files} >= {"slipkb.ttl", "shapes.ttl", "robot.ttl", "contexts.ttl"}
    assert not (tmp_path / "kb" / "ontology" / "motion_space.ttl").exists()  # kb has no space
    with pytest.raises(FileExistsError, match="not empty"):
        write_kb(kb, tmp_path / "kb")


def test_write_kb_refuses_a_name_that_is_no_local_name(tmp_path: Path) -> None:
    kb = generate(detectors=3, motions=1, tasks=1, controllers=3)
    bad = replace(kb, motion_contexts=(replace(kb.motion_contexts[0], name="move/base"),))
    with pytest.raises(ValueError, match="'move/base' cannot be written"):
        write_kb(bad, tmp_path / "kb")


# --- a generated folder through the real path ----------------------------------------------------


def test_a_generated_folder_validates_decides_and_tests(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kb = generate(detectors=10, motions=5, tasks=4, optional_sensors=3, controllers=5, seed=1)
    folder = tmp_path / "kb"
    write_kb(kb, folder)
    validate = slipkb(capsys, "validate", "--kb", str(folder), "--no-reasoner")
    assert validate.returncode == 0, validate.stdout + validate.stderr
    # 5 motions x 4 tasks x 2^3 sensor subsets
    assert "10 detectors, 5 controllers, 5 motion x 4 task contexts" in validate.stdout
    assert "ranked (160 decisions)" in validate.stdout
    decide = slipkb(
        capsys, "decide", "--kb", str(folder), "--motion", "motion_0", "--task", "task_0", "--json"
    )
    assert decide.returncode == 0, decide.stderr
    decision = json.loads(decide.stdout)
    assert decision["detector"] in {d.name for d in kb.detectors}
    assert decision["controller"] in {c.name for c in kb.controllers}
    assert decision["sensors"] == ["sensor_2", "tactile_sensor", "wrench_sensor"]
    cases = slipkb(capsys, "test", "--kb", str(folder))
    assert cases.returncode == 0, cases.stdout
    assert "1 passed, 0 failed" in cases.stdout
