"""Crash durability of the robot store: ``slipkb serve --state FILE`` killed with SIGKILL
while a planner changes tasks and registers robots.

The reduced form of part 2 of ``bench/bench_fleet_store.py``: a real process, real HTTP, real
SIGKILL at seeded random moments. Each round gives every robot the next task of a cycle, so a
lost change would show as the task before it. Afterwards every acknowledged change is there
(the one request in flight at the kill may or may not be), every acknowledged registration
is, and the state directory holds the database and SQLite's own log only. The first start
imports a JSON task file of the earlier format (``--state robots.json``).
"""

from __future__ import annotations

import json
import random
import signal
import threading
import time
from pathlib import Path

import httpx
import pytest
from processes import Service

KILLS = 5
ROBOTS = [f"crash-{i}" for i in range(8)]
TASKS = ["pick", "place", "carry", "hand_over"]


class Planner(threading.Thread):
    """Sets tasks round after round (and registers a robot now and then) until killed."""

    def __init__(self, url: str, step: int) -> None:
        super().__init__(daemon=True)
        self.url, self.step = url, step
        self.acked: dict[str, str] = {}  # robot -> its last acknowledged task
        self.registered: list[str] = []
        self.in_flight: tuple[str, str] | None = None  # (robot, task) sent, not answered
        self.failures: list[str] = []

    def run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=30.0) as http:
            try:
                while True:
                    robot = ROBOTS[self.step % len(ROBOTS)]
                    task = TASKS[(self.step // len(ROBOTS)) % len(TASKS)]
                    self.in_flight = (robot, task)
                    answer = http.put(f"/v1/robots/{robot}/task", json={"task": task})
                    if answer.status_code != 200:
                        self.failures.append(f"{robot} {task}: {answer.status_code} "
                                             f"{answer.text[:300]}")
                        return
                    self.acked[robot] = task
                    if self.step % 10 == 0:
                        name = f"reg-{self.step}"
                        self.in_flight = (name, "")
                        if http.put(f"/v1/robots/{name}").status_code == 201:
                            self.registered.append(name)
                    self.in_flight = None
                    self.step += 1
            except httpx.TransportError:
                return  # killed


@pytest.mark.e2e
def test_sigkill_during_task_changes_loses_no_acknowledged_change(tmp_path: Path) -> None:
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    legacy = state_dir / "robots.json"
    legacy.write_text(json.dumps({"format": "slipkb-robot-tasks/1", "tasks": {"old": "carry"}}))
    service = Service(tmp_path / "serve.log", "--state", str(legacy))
    rng = random.Random(11)
    allowed: dict[str, set[str | None]] = {}  # robot -> the tasks it may have after a restart
    registered: list[str] = []
    failures: list[str] = []
    step = changed = 0
    with service:
        for life in range(KILLS + 1):
            service.start(timeout=30.0)
            with httpx.Client(base_url=service.url) as http:
                listed: dict[str, str | None] = {}
                after = None
                while True:  # every page
                    page = http.get("/v1/robots", params={"limit": 7, **(
                        {"after": after} if after else {})}).json()
                    listed.update({r["robot"]: r["task"] for r in page["robots"]})
                    if (after := page["next"]) is None:
                        break
            if life == 0:
                assert listed == {"old": "carry"}, "the JSON task file was not imported"
                assert "imported the tasks of 1 robots" in service.output()
            for robot, tasks in allowed.items():
                if listed.get(robot) not in tasks:
                    failures.append(f"after start {life}: {robot} is {listed.get(robot)}, "
                                    f"acknowledged {tasks}")
                elif listed[robot] is not None:
                    allowed[robot] = {listed[robot]}  # no longer in doubt
            failures += [f"after start {life}: registration of {name} lost"
                         for name in registered if name not in listed]
            if life == KILLS:
                break
            planner = Planner(service.url, step)
            planner.start()
            time.sleep(rng.uniform(0.3, 1.0))
            assert service.stop(signal.SIGKILL) == -signal.SIGKILL
            planner.join(30)
            failures += planner.failures
            changed += len(planner.acked)
            allowed.update({robot: {task} for robot, task in planner.acked.items()})
            if planner.in_flight is not None and planner.in_flight[1]:
                # Sent, not answered: committed before the kill or not, either is right.
                robot, task = planner.in_flight
                allowed.setdefault(robot, {None}).add(task)
            registered += planner.registered
            step = planner.step + 1
    assert failures == [], failures
    assert changed >= len(ROBOTS), "too few changes were acknowledged between kills"
    leftovers = {p.name for p in state_dir.iterdir()}
    assert leftovers <= {"robots.json", "robots.sqlite3", "robots.sqlite3-wal"}, leftovers
    assert json.loads(legacy.read_text())["tasks"] == {"old": "carry"}  # left as it was
