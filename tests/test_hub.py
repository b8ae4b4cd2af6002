"""The push hub as domain code: knowledge-base swaps, slow subscribers, atomic changes, the
fleet's subscriptions and its events, and the bound on subscriptions."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
from kb_fixtures import copy_kb
from slipkb.ontology.errors import (
    CapacityError,
    KnowledgeBaseError,
    UnknownNameError,
    UnknownNamesError,
)
from slipkb.ontology.protocol import (
    CLOSE_REMOVED,
    DecisionMessage,
    Hello,
    MotionChange,
    SensorsChange,
)
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.journal import Journal
from slipkb.service.fleet.robot_store import MemoryRobotStore, StoredRobot, load_tasks
from slipkb.service.fleet.robots import FleetFullError, UnknownRobotError

SENSORS = ["tactile_sensor", "wrench_sensor"]
FORCE_THRESHOLD = '[ a slip:Parameter ; slip:parameterName "threshold" ; slip:value 1.5 ]'


@pytest.fixture(scope="module")
def edited_snapshot(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The packaged knowledge base with the force detector's threshold raised to 2.5."""
    root = copy_kb(tmp_path_factory.mktemp("edited"))
    robot_ttl = root / "ontology" / "care_o_bot3.ttl"
    text = robot_ttl.read_text()
    assert text.count(FORCE_THRESHOLD) == 1, "the force threshold is stated differently now"
    robot_ttl.write_text(text.replace(FORCE_THRESHOLD, FORCE_THRESHOLD.replace("1.5", "2.5")))
    return load_snapshot(root)


def drain(session: WorkerSession) -> list[DecisionMessage]:
    out = []
    while not session.outbox.empty():
        item = session.outbox.get_nowait()
        assert item.message is not None
        out.append(item.message)
    return out


def context_for(snapshot: Any, strategy: str, want_force: bool) -> tuple[str, str]:
    for m in snapshot.kb.motion_contexts:
        for t in snapshot.kb.task_contexts:
            d = snapshot.decide(m.name, t.name, SENSORS, strategy)
            if (d.detector == "force_slip_detector") == want_force and d.detector is not None:
                return m.name, t.name
    pytest.skip(f"no context where force_slip_detector is {'' if want_force else 'not '}selected")


def test_swap_snapshot_pushes_only_to_robots_whose_detector_changed(
    snapshot: Any, edited_snapshot: Any
) -> None:
    hub = Hub(snapshot)
    force_motion, force_task = context_for(snapshot, "ranked", True)
    other_motion, other_task = context_for(snapshot, "ranked", False)
    hub.set_task("a", force_task)
    hub.set_task("b", other_task)
    a = hub.attach_worker("a", Hello(motion=force_motion, sensors=SENSORS), register=True)
    b = hub.attach_worker("b", Hello(motion=other_motion, sensors=SENSORS), register=True)
    (first,) = drain(a)
    assert first.detector is not None and first.detector.parameters["threshold"] == 1.5
    drain(b)

    changed = hub.swap_snapshot(edited_snapshot)

    assert changed == ["a"]
    (pushed,) = drain(a)
    assert pushed.detector is not None and pushed.detector.parameters["threshold"] == 2.5
    assert pushed.decision_seq == first.decision_seq + 1
    assert pushed.kb_hash == edited_snapshot.kb_hash != snapshot.kb_hash
    assert hub.snapshot is edited_snapshot
    assert drain(b) == []  # same detector, same parameters: nothing to push
    decision = hub.robot("b").decision
    assert decision is not None and decision.kb_hash == edited_snapshot.kb_hash


class _FailsFor:
    """The edited snapshot, except that one context cannot be decided (a broken edit)."""

    def __init__(self, inner: Any, task: str) -> None:
        self._inner, self._task = inner, task
        self.kb, self.kb_hash = inner.kb, inner.kb_hash
        self.strategies, self.default_strategy = inner.strategies, inner.default_strategy

    def decide(self, motion: str, task: str, sensors: Any = None, strategy: Any = None) -> Any:
        if task == self._task:
            raise UnknownNameError("task context", task, [])
        return self._inner.decide(motion, task, sensors, strategy)


def test_a_failed_swap_changes_nothing(snapshot: Any, edited_snapshot: Any) -> None:
    hub = Hub(snapshot)
    hub.set_task("a", "pick")
    hub.set_task("b", "carry")
    sa = hub.attach_worker("a", Hello(motion="hold", sensors=SENSORS), register=True)
    sb = hub.attach_worker("b", Hello(motion="hold", sensors=SENSORS), register=True)
    drain(sa), drain(sb)
    before = (hub.robot("a"), hub.robot("b"))
    with pytest.raises(UnknownNameError):
        hub.swap_snapshot(_FailsFor(edited_snapshot, "carry"))
    assert hub.snapshot is snapshot
    assert (hub.robot("a"), hub.robot("b")) == before
    assert drain(sa) == [] and drain(sb) == []


def test_a_slow_subscriber_loses_the_oldest_events_and_never_blocks(snapshot: Any) -> None:
    hub = Hub(snapshot, event_queue_size=3)
    motions = [m.name for m in snapshot.kb.motion_contexts]
    hub.set_task("r", "pick")
    session = hub.attach_worker("r", Hello(motion=motions[0], sensors=SENSORS), register=True)
    sub = hub.subscribe("r")
    for i in range(10):  # nobody reads meanwhile
        hub.on_motion(session, MotionChange(motion=motions[(i + 1) % len(motions)], confidence=1))
    # Each change is two events: the motion (with its source and note), then the decision.
    assert sub.queue.qsize() == 3
    assert sub.dropped == hub.stats.events_dropped == 17

    async def read() -> list[Any]:
        return [await sub.get(timeout=1) for _ in range(3)]

    kept = asyncio.run(read())
    assert [e.type for e in kept] == ["decision", "motion", "decision"]
    assert [e.data["motion"] for e in kept] == [motions[(i + 1) % len(motions)] for i in (8, 9, 9)]
    sub.close()
    assert hub.subscribers("r") == 0


def queued(sub: Any) -> list[Any]:
    """What a subscription holds now, without waiting."""
    out = []
    while not sub.queue.empty():
        out.append(sub.queue.get_nowait())
    return out


def test_the_fleet_subscription_gets_every_robots_events_and_announcements(
    snapshot: Any,
) -> None:
    hub = Hub(snapshot)
    fleet, robot = hub.subscribe_all(), hub.subscribe("a")
    hub.set_task("a", "pick")
    hub.set_task("b", "carry")
    hub.announce("revision", {"revision": 2})
    assert [(e.robot, e.type) for e in queued(fleet)] == [
        ("a", "registered"),
        ("a", "task"),
        ("b", "registered"),
        ("b", "task"),
        (None, "revision"),
    ]
    assert [(e.robot, e.type) for e in queued(robot)] == [
        ("a", "registered"), ("a", "task")
    ]  # no announcement
    assert (hub.subscribers(), hub.subscribers("a"), hub.fleet_subscribers()) == (2, 1, 1)
    fleet.close()
    robot.close()
    assert (hub.subscribers(), hub.fleet_subscribers()) == (0, 0)


def test_a_slow_fleet_subscriber_loses_the_oldest_events(snapshot: Any) -> None:
    hub = Hub(snapshot, event_queue_size=2)
    fleet = hub.subscribe_all()
    for i in range(5):
        hub.announce("revision", {"revision": i})
    assert [e.data["revision"] for e in queued(fleet)] == [3, 4]
    assert fleet.dropped == hub.stats.events_dropped == 3


def test_subscribing_to_a_robot_not_seen_yet_creates_nothing(snapshot: Any) -> None:
    hub = Hub(snapshot)
    sub = hub.subscribe("later")
    assert hub.robot_names() == []
    with pytest.raises(UnknownNameError):
        hub.robot("later")
    assert hub.robot_or_blank("later").to_json()["task"] is None
    assert hub.robot_names() == []  # nor did the blank state
    hub.set_task("later", "pick")
    assert [e.type for e in queued(sub)] == ["registered", "task"]
    sub.close()
    sub.close()  # idempotent: counted off once
    assert hub.subscribers() == 0
    assert hub.robot_names() == ["later"]


def test_subscriptions_are_bounded_and_a_closed_one_frees_its_place(snapshot: Any) -> None:
    hub = Hub(snapshot, max_subscribers=2)
    first, _ = hub.subscribe("ghost-1"), hub.subscribe_all()
    with pytest.raises(CapacityError, match="max_event_streams = 2"):
        hub.subscribe("ghost-2")
    with pytest.raises(CapacityError):
        hub.subscribe_all()
    first.close()
    hub.subscribe("ghost-2").close()
    assert hub.subscribers() == 1


def test_after_close_a_subscription_ends_at_once_and_is_not_kept(snapshot: Any) -> None:
    hub = Hub(snapshot, max_subscribers=1)
    hub.close()
    for sub in (hub.subscribe("r"), hub.subscribe_all(), hub.subscribe("r")):  # no bound hit
        with pytest.raises(EOFError):
            asyncio.run(sub.get(timeout=1))
    assert hub.subscribers() == 0


@pytest.mark.parametrize(
    ("kind", "data", "error", "match"),
    [
        ("Revision", {}, ValueError, "lower-case word"),
        ("new revision", {}, ValueError, "lower-case word"),
        ("rev\nevent: decision", {}, ValueError, "lower-case word"),
        ("decision", {}, ValueError, "taken"),
        ("lost", {}, ValueError, "taken"),
        ("revision", {"robot": "a"}, ValueError, "set by the stream"),
        ("revision", {"t": 1.0}, ValueError, "set by the stream"),
        ("revision", {"at": object()}, TypeError, "not JSON"),
        ("revision", {"score": float("nan")}, TypeError, "not JSON"),
    ],
)
def test_a_fleet_event_that_streams_could_not_carry_is_refused(
    snapshot: Any, kind: str, data: dict[str, Any], error: type[Exception], match: str
) -> None:
    hub = Hub(snapshot)
    fleet = hub.subscribe_all()
    with pytest.raises(error, match=match):
        hub.announce(kind, data)
    assert queued(fleet) == []


def test_a_fleet_event_is_a_copy_of_what_was_announced(snapshot: Any) -> None:
    hub = Hub(snapshot)
    fleet = hub.subscribe_all()
    data: dict[str, Any] = {"revision": 1, "files": ["a.ttl"]}
    hub.announce("revision", data)
    data["files"].append("b.ttl")
    (event,) = queued(fleet)
    assert event.data == {"revision": 1, "files": ["a.ttl"]}


def test_unknown_robot_and_names_raise_listing_valid_values(snapshot: Any) -> None:
    hub = Hub(snapshot)
    with pytest.raises(UnknownNameError) as caught:
        hub.robot("ghost")
    assert caught.value.kind == "robot" and caught.value.valid == ()  # robots are not listed
    with pytest.raises(UnknownNameError) as caught:
        hub.attach_worker("r", Hello(motion="hold", sensors=["sonar"]), register=True)
    assert "wrench_sensor" in caught.value.valid
    assert hub.robot_names() == []  # nothing was created by the failed hello


def test_every_change_is_checked_by_the_snapshot_and_located(snapshot: Any) -> None:
    def located(caught: pytest.ExceptionInfo[UnknownNamesError]) -> list[tuple[str, str]]:
        return [(bad.field, bad.name) for bad in caught.value.names]

    hub = Hub(snapshot)
    session = hub.attach_worker("r", Hello(motion="hold", sensors=SENSORS), register=True)
    with pytest.raises(UnknownNamesError) as caught:
        hub.set_task("r", "dance")
    assert located(caught) == [("task", "dance")]
    hub.set_task("r", "pick")
    drain(session)
    before = hub.robot("r")
    with pytest.raises(UnknownNamesError) as caught:
        hub.on_motion(session, MotionChange(motion="fly", confidence=1))
    assert located(caught) == [("motion", "fly")]
    with pytest.raises(UnknownNamesError) as caught:  # located in the worker's own list
        hub.on_sensors(session, SensorsChange(sensors=["wrench_sensor", "sonar", "z"]))
    assert located(caught) == [("sensors.1", "sonar"), ("sensors.2", "z")]
    assert hub.robot("r") == before
    assert drain(session) == []  # nothing changed, nothing pushed


def test_tasks_survive_a_restart_through_the_robot_store(snapshot: Any) -> None:
    store = MemoryRobotStore()
    hub = Hub(snapshot, journal=Journal(store, thread=False))
    hub.set_task("cob3", "carry")
    hub.set_task("r2", "pick")
    hub.register("idle")
    assert {(r.robot, r.task) for r in store.load()} == {
        ("cob3", "carry"), ("r2", "pick"), ("idle", None)
    }

    restarted = Hub(snapshot)
    kept = [*store.load(), StoredRobot("old", 1.0, "juggle")]
    assert restarted.restore(kept) == ["old"]  # its task is gone: it comes back without one
    assert restarted.tasks() == {"cob3": "carry", "r2": "pick"}
    assert restarted.robot_names() == ["cob3", "idle", "old", "r2"]
    session = restarted.attach_worker("cob3", Hello(motion="move_base", sensors=SENSORS))
    (message,) = drain(session)  # the worker converges without the planner saying it again
    assert message.task == "carry"


def test_registration_removal_and_the_fleet_maximum(snapshot: Any) -> None:
    store = MemoryRobotStore()
    hub = Hub(snapshot, journal=Journal(store, thread=False), max_robots=2)
    fleet, own = hub.subscribe_all(), hub.subscribe("a")
    state, created = hub.register("a")
    assert created and state.registered is not None
    assert hub.register("a") == (state, False)  # idempotent
    hub.set_task("b", "pick")  # a first task registers
    with pytest.raises(FleetFullError, match="max_robots = 2"):
        hub.register("c")
    with pytest.raises(FleetFullError):
        hub.set_task("c", "pick")
    with pytest.raises(FleetFullError):
        hub.attach_worker("c", Hello(motion="hold", sensors=SENSORS), register=True)
    assert hub.robot_names() == ["a", "b"]
    session = hub.attach_worker("a", Hello(motion="hold", sensors=SENSORS))
    hub.remove("a")
    assert session.closed and session.outbox.get_nowait().close_code == CLOSE_REMOVED
    # The robot's stream ends (None) after its removal, its events delivered first.
    assert [e and e.type for e in queued(own)] == [
        "registered", "worker", "motion", "removed", None]
    assert own.closed and hub.subscribers("a") == 0
    assert [(e.type, e.robot) for e in queued(fleet) if e.type in {"registered", "removed"}] == [
        ("registered", "a"), ("registered", "b"), ("removed", "a")
    ]
    assert [r.robot for r in store.load()] == ["b"]
    with pytest.raises(UnknownRobotError):
        hub.remove("a")
    hub.register("c")  # the removed one made room


def test_a_hello_registers_only_when_allowed(snapshot: Any) -> None:
    hub = Hub(snapshot)
    with pytest.raises(UnknownRobotError) as caught:
        hub.attach_worker("r", Hello(motion="hold", sensors=SENSORS))
    assert hub.robot_names() == []
    hub.register("other")
    with pytest.raises(UnknownRobotError) as caught:
        hub.robot("ghost")
    assert "other" not in str(caught.value) and caught.value.valid == ()  # no fleet listing
    hub.attach_worker("r", Hello(motion="hold", sensors=SENSORS), register=True)
    assert hub.robot_names() == ["other", "r"]


def test_the_robot_list_comes_in_pages_in_id_order(snapshot: Any) -> None:
    hub = Hub(snapshot)
    for name in ["d", "b", "a", "e", "c"]:
        hub.register(name)
    seen, after = [], None
    while True:
        page, after = hub.robot_page(after, 2)
        seen.append([s.name for s in page])
        if after is None:
            break
    assert seen == [["a", "b"], ["c", "d"], ["e"]]
    assert [s.name for s in hub.robot_page("bb", 10)[0]] == ["c", "d", "e"]  # any position
    hub.remove("c")
    assert [s.name for s in hub.robot_page("b", 10)[0]] == ["d", "e"]


def test_a_broken_state_file_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "robots.json"
    assert load_tasks(path) == {}  # not there yet: no robots
    path.write_text('{"format": "slipkb-robot-tasks/1", "tasks": {"cob3": 3}}')
    with pytest.raises(KnowledgeBaseError) as caught:
        load_tasks(path)
    assert str(path) in str(caught.value)
    path.write_text("{not json")
    with pytest.raises(KnowledgeBaseError) as caught:
        load_tasks(path)
    assert "not JSON" in str(caught.value)
