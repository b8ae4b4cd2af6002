"""End to end on loopback: a ranking change over HTTP makes a running ``slipkb worker`` switch
detector, the rollback switches it back, and the fleet's event stream announces both
revisions (real processes, real sockets, the real knowledge base in a git history)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import httpx
import pytest
from kb_fixtures import copy_kb
from processes import SlipkbProcess, serving, wait_for
from slipkb.clients.planner import PlannerClient

pytestmark = pytest.mark.e2e

ROBOT = "edited_robot"
HOLD_TACTILE = [
    {"op": "set_detector_rank", "detector": "tactile_slip_detector", "motion": "hold",
     "rank": 1},
    {"op": "set_detector_rank", "detector": "combined_slip_detector", "motion": "hold",
     "rank": 3},
]


def acknowledged(client: PlannerClient, detector: str) -> bool:
    state = client.robot(ROBOT)
    ack = state.acknowledged
    return (state.worker_connected and state.motion == "hold" and state.decision is not None
            and state.decision.detector == detector and ack is not None
            and ack.decision_seq == state.decision_seq and ack.detector == detector)


def test_a_worker_switches_detector_after_a_ranking_change_and_back_after_the_rollback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SLIPKB_OWL_CHECK", "false")  # HermiT is tested on its own
    kb_dir = copy_kb(tmp_path)
    with serving(tmp_path / "serve.log", "--kb", str(kb_dir)) as service, PlannerClient(
        service.url, timeout=10.0
    ) as client, httpx.Client(base_url=service.url, timeout=30) as http:
        revisions: list[dict[str, Any]] = []
        motions: list[str] = []  # of the robot's decisions, in order
        listening = threading.Event()

        def follow() -> None:
            with PlannerClient(service.url, timeout=30.0) as stream:
                for event in stream.fleet_events(limit=500):
                    listening.set()
                    if event.type == "decision" and event.data["robot"] == ROBOT:
                        motions.append(event.data["motion"])
                    if event.type == "revision":
                        revisions.append(event.data)
                        if len(revisions) == 2:
                            return

        def holding_after_the_pick() -> bool:
            # sim:hold waits (hold), grasps, lifts, then holds for good: the ranking changed
            # is hold's, so the robot must be in that last phase.
            return (any(m != "hold" for m in motions) and motions[-1] == "hold"
                    and acknowledged(client, "force_slip_detector"))

        follower = threading.Thread(target=follow, daemon=True)
        follower.start()
        worker = SlipkbProcess(
            ["worker", "--robot", ROBOT, "--source", "sim:hold", "--service", service.url,
             "--realtime", "--duration", "90"], tmp_path / "worker.log")
        with worker:
            worker.start()
            listening.wait(10)
            client.set_task(ROBOT, "carry")
            wait_for("force on hold/carry after the pick", holding_after_the_pick)

            tag = http.get("/v1/kb").headers["etag"]
            applied = http.post("/v1/kb/changes", json={"changes": HOLD_TACTILE},
                                params={"message": "tactile first when holding"},
                                headers={"If-Match": tag, "X-Slipkb-Author": "ana"})
            assert applied.status_code == 200, applied.text
            assert applied.json()["pushed"] == [ROBOT]
            wait_for("the worker to run tactile",
                     lambda: acknowledged(client, "tactile_slip_detector"))
            assert client.robot(ROBOT).raw["kb_revision"] == 2

            back = http.post("/v1/kb/rollback", json={"kb_revision": 1},
                             headers={"If-Match": applied.headers["etag"]})
            assert back.status_code == 200, back.text
            wait_for("the worker to run force again",
                     lambda: acknowledged(client, "force_slip_detector"))
            assert worker.alive(), worker.output()
        follower.join(timeout=20)
        assert [r["kb_revision"] for r in revisions] == [2, 3]
        assert revisions[0]["revision"]["author"] == "ana"
        assert revisions[0]["impact"]["robots"][0]["robot"] == ROBOT
        log = http.get("/v1/kb/revisions").json()["revisions"]
        assert [(r["kb_revision"], r["message"]) for r in log][:2] == [
            (3, "rollback to revision 1"), (2, "tactile first when holding")]
