"""The HTTP API in-process: the real app, the real knowledge base, every endpoint and error."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from kb_fixtures import copy_kb
from slipkb.ontology.errors import UnknownNamesError
from slipkb.ontology.protocol import Hello
from slipkb.service.fleet.hub import Hub
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings

PROBLEM = "application/problem+json"


@pytest.fixture
def client(snapshot: Any) -> Iterator[TestClient]:
    app = create_app(Settings(max_body_bytes=2048), loader=lambda _: snapshot)
    with TestClient(app) as c:
        yield c


def names(items: Any) -> list[str]:
    return sorted(item.name for item in items)


def assert_problem(response: Any, status: int) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    body = response.json()
    assert {"type", "title", "status", "detail"} <= set(body)
    assert body["status"] == status
    return dict(body)


def test_health_and_ready_after_lifespan_loaded_the_packaged_kb() -> None:
    # No loader given: the lifespan loads and compiles the packaged knowledge base itself.
    with TestClient(create_app(Settings())) as c:
        assert c.get("/v1/health").json() == {"status": "ok"}
        ready = c.get("/v1/ready").json()
    assert ready["status"] == "ready"
    assert "ranked" in ready["strategies"]
    assert ready["strategy"] == "ranked"


def test_listings_state_what_the_ontology_states(client: TestClient, snapshot: Any) -> None:
    kb = snapshot.kb
    motion = client.get("/v1/motion-contexts").json()["motion_contexts"]
    assert sorted(m["name"] for m in motion) == names(kb.motion_contexts)
    tasks = client.get("/v1/task-contexts").json()["task_contexts"]
    assert sorted(t["name"] for t in tasks) == names(kb.task_contexts)
    hand_over = next(t for t in tasks if t["name"] == "hand_over")
    assert (
        hand_over["miss_cost"]
        == next(t for t in kb.task_contexts if t.name == "hand_over").miss_cost
    )
    detectors = {d["name"]: d for d in client.get("/v1/detectors").json()["detectors"]}
    assert sorted(detectors) == names(kb.detectors)
    force = detectors["force_slip_detector"]
    assert force["output_type"] == "signed_slip_signal"
    assert force["sensors"] == ["wrench_sensor"]
    assert force["parameters"]["threshold"] == pytest.approx(1.5)
    assert any(c["ports"] for c in force["components"])  # ports of the graph's components
    ranked_contexts = {r["context"] for r in force["rankings"]}
    assert ranked_contexts == {
        r.context for r in kb.detector_rankings if r.subject == "force_slip_detector"
    }
    controllers = {c["name"]: c for c in client.get("/v1/controllers").json()["controllers"]}
    assert sorted(controllers) == names(kb.controllers)
    assert controllers["hand_over_controller"]["input"]["data_type"] == "directional_slip_signal"
    strategies = client.get("/v1/strategies").json()
    assert {"ranked", "expected_cost", "fixed"} <= set(strategies["strategies"])
    assert strategies["current"] == strategies["default"] == "ranked"


def test_decide_answers_what_the_engine_decides_for_every_context(
    client: TestClient, snapshot: Any
) -> None:
    for m in snapshot.kb.motion_contexts:
        for t in snapshot.kb.task_contexts:
            response = client.post("/v1/decide", json={"motion": m.name, "task": t.name})
            assert response.status_code == 200, response.text
            expected = {**snapshot.decide(m.name, t.name).to_json(), "kb_revision": None}
            assert response.json() == expected
            # The answer comes from a cache the second time; it must be the same.
            assert client.post("/v1/decide", json={"motion": m.name, "task": t.name}).json() == (
                response.json()
            )


def test_decide_with_sensors_and_strategy(client: TestClient, snapshot: Any) -> None:
    body = {"motion": "move_base", "task": "carry", "sensors": ["tactile_sensor"]}
    answer = client.post("/v1/decide", json=body).json()
    assert answer == {
        **snapshot.decide("move_base", "carry", ["tactile_sensor"]).to_json(), "kb_revision": None
    }
    assert (
        answer["detector"] is None
        or "wrench_sensor"
        not in {d.name: d for d in snapshot.kb.detectors}[answer["detector"]].sensors
    )
    fixed = client.post(
        "/v1/decide", json={"motion": "grasp", "task": "pick", "strategy": "fixed"}
    ).json()
    assert fixed["strategy"] == "fixed"
    expected = snapshot.decide("grasp", "pick", None, "fixed").to_json()
    assert fixed == {**expected, "kb_revision": None}


@pytest.mark.parametrize(
    ("body", "field", "valid_attr"),
    [
        ({"motion": "fly", "task": "pick"}, "motion", "motion_contexts"),
        ({"motion": "hold", "task": "juggle"}, "task", "task_contexts"),
        ({"motion": "hold", "task": "pick", "sensors": ["sonar"]}, "sensors.0", "sensors"),
    ],
)
def test_decide_unknown_name_lists_the_valid_ones(
    client: TestClient, snapshot: Any, body: dict[str, Any], field: str, valid_attr: str
) -> None:
    problem = assert_problem(client.post("/v1/decide", json=body), 422)
    (error,) = problem["errors"]
    assert error["field"] == field
    assert error["valid"] == names(getattr(snapshot.kb, valid_attr))


def test_decide_reports_every_bad_field_of_one_request_at_once(
    client: TestClient, snapshot: Any
) -> None:
    body = {"motion": "fly", "task": "juggle", "sensors": ["sonar", "wrench_sensor", "x", "sonar"]}
    problem = assert_problem(client.post("/v1/decide", json=body), 422)
    motions, tasks = names(snapshot.kb.motion_contexts), names(snapshot.kb.task_contexts)
    sensors = names(snapshot.kb.sensors)
    assert problem == {
        "type": "https://slipkb.org/problems/unknown-name",
        "title": "Unknown name",
        "status": 422,
        "detail": "unknown motion context 'fly'; unknown task context 'juggle'; "
        "unknown sensor 'sonar'; unknown sensor 'x'; unknown sensor 'sonar'",
        "instance": "/v1/decide",
        "errors": [
            {"field": "motion", "message": "unknown motion context 'fly'", "valid": motions},
            {"field": "task", "message": "unknown task context 'juggle'", "valid": tasks},
            {"field": "sensors.0", "message": "unknown sensor 'sonar'", "valid": sensors},
            {"field": "sensors.2", "message": "unknown sensor 'x'", "valid": sensors},
            {"field": "sensors.3", "message": "unknown sensor 'sonar'", "valid": sensors},
        ],
    }
    # The request's own names are reported before a bad strategy.
    body = {"motion": "fly", "task": "pick", "strategy": "coin_flip"}
    problem = assert_problem(client.post("/v1/decide", json=body), 422)
    assert [e["field"] for e in problem["errors"]] == ["motion"]


@pytest.mark.parametrize("task_known", [True, False], ids=["decided", "not-yet-decidable"])
def test_hub_route_and_snapshot_locate_the_same_bad_names(
    client: TestClient, snapshot: Any, task_known: bool
) -> None:
    # One name check, the snapshot's: a planner's what-if, a worker's hello and a direct
    # decide hear the same about the same names (an unknown motion and an unknown sensor).
    sensors = ["wrench_sensor", "sonar"]
    with pytest.raises(UnknownNamesError) as direct:
        snapshot.decide("fly", "pick", sensors)
    hub = Hub(snapshot)
    if task_known:
        hub.set_task("cob3", "pick")  # the hello is decided; else its names are only checked
    with pytest.raises(UnknownNamesError) as hello:
        hub.attach_worker("cob3", Hello(motion="fly", sensors=sensors), register=True)
    body = {"motion": "fly", "task": "pick", "sensors": sensors}
    problem = assert_problem(client.post("/v1/decide", json=body), 422)

    def located(exc: UnknownNamesError) -> list[dict[str, Any]]:
        return [{"field": b.field, "message": b.message, "valid": list(b.valid)} for b in exc.names]

    motions, known_sensors = names(snapshot.kb.motion_contexts), names(snapshot.kb.sensors)
    expected = [
        {"field": "motion", "message": "unknown motion context 'fly'", "valid": motions},
        {"field": "sensors.1", "message": "unknown sensor 'sonar'", "valid": known_sensors},
    ]
    assert located(direct.value) == located(hello.value) == problem["errors"] == expected
    assert str(hello.value) == str(direct.value)
    # The failed hello changed nothing: no worker attached, no robot created.
    assert hub.connected_workers() == 0
    assert hub.robot_names() == (["cob3"] if task_known else [])


def test_decide_unknown_strategy_lists_the_strategies(client: TestClient, snapshot: Any) -> None:
    response = client.post("/v1/decide", json={"motion": "hold", "task": "pick", "strategy": "x"})
    problem = assert_problem(response, 422)
    assert problem["errors"][0]["field"] == "strategy"
    assert set(snapshot.strategies) <= set(problem["errors"][0]["valid"])


def test_malformed_json_is_a_400_problem(client: TestClient) -> None:
    response = client.post(
        "/v1/decide", content=b'{"motion": "hold",', headers={"content-type": "application/json"}
    )
    problem = assert_problem(response, 400)
    assert problem["title"] == "Malformed JSON"
    assert "EOF" in problem["detail"]  # says what is wrong with it


def test_wrong_types_missing_and_extra_fields_name_the_field(client: TestClient) -> None:
    problem = assert_problem(client.post("/v1/decide", json={"motion": 3, "task": "pick"}), 422)
    assert [e["field"] for e in problem["errors"]] == ["motion"]
    problem = assert_problem(client.post("/v1/decide", json={"motion": "hold"}), 422)
    assert [e["field"] for e in problem["errors"]] == ["task"]
    problem = assert_problem(
        client.post("/v1/decide", json={"motion": "hold", "task": "pick", "colour": "red"}), 422
    )
    assert [e["field"] for e in problem["errors"]] == ["colour"]
    problem = assert_problem(client.post("/v1/decide", json=["hold", "pick"]), 422)
    assert problem["errors"][0]["field"] == "body"


def test_oversized_bodies_get_413_before_parsing(client: TestClient) -> None:
    big = b'{"motion": "' + b"x" * 4000 + b'", "task": "pick"}'
    response = client.post("/v1/decide", content=big, headers={"content-type": "application/json"})
    assert "2048" in assert_problem(response, 413)["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
        yield b'{"motion": "'
        for _ in range(10):
            yield b"y" * 500
        yield b'", "task": "pick"}'

    response = client.post(
        "/v1/decide", content=chunks(), headers={"content-type": "application/json"}
    )
    assert_problem(response, 413)
    small = client.post(
        "/v1/decide",
        content=iter([b'{"motion": "hold", ', b'"task": "pick"}']),
        headers={"content-type": "application/json"},
    )
    assert small.status_code == 200, small.text


def test_unknown_route_and_method_are_problems(client: TestClient) -> None:
    assert_problem(client.get("/v1/nothing-here"), 404)
    assert_problem(client.delete("/v1/decide"), 405)


def test_robot_task_state_and_list(client: TestClient, snapshot: Any) -> None:
    problem = assert_problem(client.get("/v1/robots/cob3"), 404)
    assert problem["errors"][0]["field"] == "robot"
    state = client.put("/v1/robots/cob3/task", json={"task": "carry"}).json()
    assert state["robot"] == "cob3"
    assert state["task"] == "carry"
    assert state["decision"] is None  # no worker has reported a motion context yet
    assert state["worker_connected"] is False
    assert client.get("/v1/robots/cob3").json() == state
    client.put("/v1/robots/r2/task", json={"task": "pick"})
    listed = client.get("/v1/robots").json()["robots"]
    assert [r["robot"] for r in listed] == ["cob3", "r2"]
    # The unknown robot's problem names no other robot, nor how many there are.
    problem = assert_problem(client.get("/v1/robots/nobody"), 404)
    assert problem["errors"][0]["valid"] == []
    assert "cob3" not in json.dumps(problem) and "r2" not in json.dumps(problem)


def test_unknown_task_changes_nothing(client: TestClient, snapshot: Any) -> None:
    problem = assert_problem(client.put("/v1/robots/new1/task", json={"task": "dance"}), 422)
    assert problem["errors"][0]["field"] == "task"
    assert problem["errors"][0]["valid"] == names(snapshot.kb.task_contexts)
    assert_problem(client.get("/v1/robots/new1"), 404)  # the robot was not created
    assert_problem(client.put("/v1/robots/bad id!/task", json={"task": "pick"}), 422)


def _differing_context(snapshot: Any, a: str, b: str) -> tuple[str, str] | None:
    for m in snapshot.kb.motion_contexts:
        for t in snapshot.kb.task_contexts:
            da, db = (
                snapshot.decide(m.name, t.name, None, a),
                snapshot.decide(m.name, t.name, None, b),
            )
            if (da.detector, da.controller) != (db.detector, db.controller):
                return m.name, t.name
    return None


def test_strategy_swap_changes_decisions_and_records_the_strategy(
    client: TestClient, snapshot: Any
) -> None:
    context = _differing_context(snapshot, "ranked", "fixed:force_slip_detector")
    assert context is not None, "fixed:force_slip_detector equals ranked everywhere"
    motion, task = context
    before = client.post("/v1/decide", json={"motion": motion, "task": task}).json()
    change = client.put("/v1/strategy", json={"strategy": "fixed:force_slip_detector"}).json()
    assert change["previous"] == "ranked"
    assert change["strategy"] == "fixed:force_slip_detector"
    after = client.post("/v1/decide", json={"motion": motion, "task": task}).json()
    assert after["strategy"] == "fixed:force_slip_detector"
    assert after["detector"] == "force_slip_detector" != before["detector"]
    assert client.get("/v1/strategies").json()["current"] == "fixed:force_slip_detector"
    client.put("/v1/robots/cob3/task", json={"task": task})
    assert client.get("/v1/robots/cob3").json()["strategy"] == "fixed:force_slip_detector"


def test_unknown_strategy_leaves_the_strategy_alone(client: TestClient, snapshot: Any) -> None:
    problem = assert_problem(client.put("/v1/strategy", json={"strategy": "coin_flip"}), 422)
    assert problem["errors"][0]["field"] == "strategy"
    assert set(snapshot.strategies) <= set(problem["errors"][0]["valid"])
    assert client.get("/v1/strategies").json()["current"] == "ranked"


def test_metrics_are_exposed(client: TestClient) -> None:
    client.post("/v1/decide", json={"motion": "hold", "task": "pick"})
    client.post("/v1/decide", json={"motion": "hold", "task": "pick"})
    text = client.get("/metrics").text
    assert 'slipkb_decisions_total{source="query"} 2.0' in text
    assert "slipkb_pushes_total 0.0" in text
    assert "slipkb_connected_workers 0.0" in text
    assert "slipkb_push_latency_seconds_bucket" in text


def test_openapi_documents_the_routes_with_examples(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path in (
        "/v1/decide",
        "/v1/strategy",
        "/v1/robots/{robot}/task",
        "/v1/robots/{robot}",
        "/v1/robots/{robot}/events",
        "/v1/events",
    ):
        assert path in spec["paths"]
    body = spec["paths"]["/v1/decide"]["post"]["requestBody"]["content"]["application/json"]
    assert body["schema"] == {"$ref": "#/components/schemas/DecideRequest"}
    assert set(spec["components"]["schemas"]["DecideRequest"]["required"]) == {"motion", "task"}
    examples = [e["value"] for e in body["examples"].values()]
    assert {"motion": "move_base", "task": "carry"} in examples
    task_body = spec["components"]["schemas"]["TaskRequest"]
    assert task_body["examples"] == [{"task": "pick"}]


FORCE_THRESHOLD = '[ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 1.5 ]'


def test_kb_reload_swaps_an_edited_kb_and_refuses_a_broken_one(tmp_path: Path) -> None:
    kb_dir = copy_kb(tmp_path)
    robot_ttl = kb_dir / "ontology" / "care_o_bot3.ttl"
    with TestClient(create_app(Settings(kb_dir=kb_dir, owl_check=False))) as c:
        before = c.get("/v1/ready").json()["kb_hash"]
        text = robot_ttl.read_text()
        robot_ttl.write_text(text.replace(FORCE_THRESHOLD, FORCE_THRESHOLD.replace("1.5", "2.5")))
        reload = c.post("/v1/kb/reload").json()
        assert reload["previous_kb_hash"] == before != reload["kb_hash"]
        force = next(
            d
            for d in c.get("/v1/detectors").json()["detectors"]
            if d["name"] == "force_slip_detector"
        )
        assert force["parameters"]["threshold"] == 2.5
        decided = c.post("/v1/decide", json={"motion": "hold", "task": "pick"}).json()
        assert decided["kb_hash"] == reload["kb_hash"]

        robot_ttl.write_text(text + "\nthis is not turtle .\n")
        problem = assert_problem(c.post("/v1/kb/reload"), 422)
        assert any("care_o_bot3.ttl" in e["field"] for e in problem["errors"])
        assert c.get("/v1/ready").json()["kb_hash"] == reload["kb_hash"]  # still live


def test_rules_over_their_budget_are_refused_and_the_old_kb_stays_live(tmp_path: Path) -> None:
    kb_dir = copy_kb(tmp_path)
    settings = Settings(kb_dir=kb_dir, rules_timeout=0.2, owl_check=False)
    with TestClient(create_app(settings)) as c:
        before = c.get("/v1/ready").json()["kb_hash"]
        asked = c.post("/v1/decide", json={"motion": "hold", "task": "pick"}).json()
        # A rule whose grounding takes about half a second, over the 0.2 s budget.
        with (kb_dir / "rules" / "ranked.lp").open("a", encoding="utf-8") as rules:
            rules.write("\nslow(X,Y) :- X = 1..700, Y = 1..700.\n")
        problem = assert_problem(c.post("/v1/kb/reload"), 422)
        message = " ".join(e["message"] for e in problem["errors"]) or problem["detail"]
        assert "strategy ranked: 80 scenario(s) took longer than the rules' time budget of " \
               "0.2 s" in message
        assert "--rules-timeout" in message
        assert c.get("/v1/ready").json()["kb_hash"] == before  # the old one answers on
        again = c.post("/v1/decide", json={"motion": "hold", "task": "pick"}).json()
        assert again == asked
