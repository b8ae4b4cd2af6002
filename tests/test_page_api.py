"""What the operator's page stands on: the page's files and headers, who-am-I, anonymous
reading, same-origin writes behind the Host guard, and the signal the timeline draws."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from slipkb.detectors.runtime.signal import SignalSampler
from slipkb.ontology.protocol import (
    MAX_SIGNAL_POINTS,
    Hello,
    SignalMessage,
    SlipMessage,
    parse_worker_message,
)
from slipkb.service.access import new_token, write_tokens
from slipkb.service.fleet.hub import Hub
from slipkb.service.http.app import create_app
from slipkb.service.http.routes_page import CONTENT_SECURITY_POLICY
from slipkb.service.http.server import guard_hosts
from slipkb.service.http.settings import Settings

SENSORS = ["tactile_sensor", "wrench_sensor"]


@pytest.fixture(scope="module")
def local() -> Iterator[TestClient]:
    with TestClient(create_app(Settings())) as client:
        yield client


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    path = tmp_path_factory.mktemp("tokens") / "tokens.json"
    reader, read_secret = new_token("ops-viewer", ["read"])
    planner, plan_secret = new_token("planner", ["plan"], ["cob3"])
    write_tokens(path, [reader, planner])
    return {"path": path, "read": read_secret, "plan": plan_secret}


def _with_tokens(secrets: dict[str, Any], **settings: Any) -> TestClient:
    return TestClient(create_app(Settings(tokens_file=secrets["path"], **settings)))


def _bearer(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


# --- the page's files ----------------------------------------------------------------------


def test_the_page_and_its_files_are_served_with_a_policy_that_allows_this_service_only(
    local: TestClient,
) -> None:
    page = local.get("/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert page.headers["content-security-policy"] == CONTENT_SECURITY_POLICY
    assert "connect-src 'self'" in CONTENT_SECURITY_POLICY
    assert page.headers["x-content-type-options"] == "nosniff"
    assert 'src="/ui/app.js"' in page.text
    script = local.get("/ui/app.js")
    assert script.status_code == 200
    assert script.headers["content-type"].startswith("text/javascript")
    assert local.get("/ui/style.css").headers["content-type"].startswith("text/css")
    # The page loads nothing from elsewhere: every script, style and image is its own.
    for name in ("index.html",):
        text = (Path(__file__).parents[1] / "service/http/page" / name).read_text()
        assert "http://" not in text and "https://" not in text.replace(
            "https://www.w3.org", "")


@pytest.mark.parametrize("name", ["nothing.js", "app.py", "..%2Fapp.py", ".hidden.js"])
def test_a_file_the_page_does_not_have_is_a_clear_404_or_422(local: TestClient,
                                                              name: str) -> None:
    answer = local.get(f"/ui/{name}")
    assert answer.status_code in (404, 422)
    assert answer.headers["content-type"] == "application/problem+json"
    detail = answer.json()["detail"]
    # Which files there are, that the route exists not, or which names are valid.
    assert any(text in detail for text in ("the page has no file", "no route", "pattern"))


# --- who am I, anonymous reading ---------------------------------------------------------


def test_whoami_without_tokens_is_local_with_every_role(local: TestClient) -> None:
    me = local.get("/v1/whoami").json()
    assert me["local"] is True and me["tokens_required"] is False
    assert set(me["roles"]) >= {"read", "plan", "edit", "admin"}


def test_whoami_names_the_token_and_every_role_it_grants(secrets: dict[str, Any]) -> None:
    with _with_tokens(secrets) as client:
        me = client.get("/v1/whoami", headers=_bearer(secrets["plan"])).json()
        assert me["authenticated"] and me["subject"] == "planner"
        assert me["roles"] == ["read", "plan"]  # plan implies read
        assert me["robots"] == ["cob3"] and me["local"] is False
        nobody = client.get("/v1/whoami").json()
        assert nobody["authenticated"] is False and nobody["roles"] == []
        assert nobody["tokens_required"] is True and nobody["anonymous_read"] is False
        wrong = client.get("/v1/whoami", headers=_bearer("slipkb_dead_" + "x" * 40))
        assert wrong.status_code == 401


def test_anonymous_reading_reads_and_does_nothing_else(secrets: dict[str, Any]) -> None:
    with _with_tokens(secrets, anonymous_read=True) as client:
        assert client.get("/v1/whoami").json()["roles"] == ["read"]
        assert client.get("/v1/robots").status_code == 200
        assert client.get("/v1/detectors").status_code == 200
        task = client.put("/v1/robots/cob3/task", json={"task": "pick"})
        assert task.status_code == 401  # sign in to do more: not a 403 to nobody
        assert "needs a token with role plan" in task.json()["detail"]
        assert client.get("/v1/tokens").status_code == 401
    with _with_tokens(secrets) as closed:
        assert closed.get("/v1/robots").status_code == 401


# --- same-origin writes and the Host guard ---------------------------------------------------


def test_the_pages_own_origin_may_write_and_another_may_not(local: TestClient) -> None:
    own = local.put("/v1/robots/cob3/task", json={"task": "pick"},
                    headers={"Origin": "http://testserver"})
    assert own.status_code == 200
    other = local.put("/v1/robots/cob3/task", json={"task": "pick"},
                      headers={"Origin": "http://evil.example"})
    assert other.status_code == 403 and "may not write" in other.json()["detail"]


def test_without_tokens_serve_answers_only_to_loopback_names() -> None:
    guarded = guard_hosts(Settings())
    assert guarded.allowed_hosts is not None
    assert {"127.0.0.1", "localhost", "::1"} <= set(guarded.allowed_hosts)
    assert guard_hosts(Settings(tokens_file=Path("t.json"))).allowed_hosts is None
    with TestClient(create_app(guarded), base_url="http://127.0.0.1:8000") as client:
        assert client.get("/v1/robots").status_code == 200
        # A page of evil.example whose name now resolves to 127.0.0.1 (DNS rebinding).
        rebound = client.get("/v1/robots", headers={"Host": "evil.example:8000"})
        assert rebound.status_code == 403
        assert "not Host 'evil.example'" in rebound.json()["detail"]
        write = client.put("/v1/robots/cob3/task", json={"task": "pick"},
                           headers={"Host": "evil.example:8000",
                                    "Origin": "http://evil.example:8000"})
        assert write.status_code == 403
        assert client.get("/v1/health", headers={"Host": "[::1]:8000"}).status_code == 200


# --- the signal the timeline draws -------------------------------------------------------------


def test_the_sampler_keeps_each_bins_peak_and_sends_twice_a_second() -> None:
    sampler = SignalSampler(bin_seconds=0.05, every_seconds=0.5)
    out: list[SignalMessage] = []
    for i in range(1000):  # 1 s at 1 kHz, a spike at 0.3217 s
        t = i / 1000
        value = 9.0 if i == 321 else math.sin(t)
        message = sampler.add(t, "force_slip_detector", value, 1.5)
        if message is not None:
            out.append(message)
    assert len(out) == 1  # the second half-second is still gathering
    first = out[0]
    assert first.threshold == 1.5 and first.detector == "force_slip_detector"
    assert len(first.points) == 11  # bins of 0.05 s: 0.00 ... 0.50
    assert max(v for _, v in first.points) == 9.0  # a peak is never averaged away
    rest = sampler.flush()
    assert rest is not None and rest.points[0][0] > first.t


def test_a_new_detector_or_threshold_starts_a_new_message() -> None:
    sampler = SignalSampler()
    assert sampler.add(0.0, "force_slip_detector", 0.1, 1.5) is None
    switched = sampler.add(0.01, "tactile_slip_detector", 0.001, 0.002)
    assert switched is not None and switched.detector == "force_slip_detector"
    assert sampler.add(0.02, "tactile_slip_detector", math.nan, 0.002) is None  # not drawn
    rest = sampler.flush()
    assert rest is not None and rest.points == [(0.01, 0.001)]


@pytest.mark.parametrize(("points", "why"), [
    ([[1.0, 0.1], [0.5, 0.2]], "time order"),
    ([], "at least 1"),
    ([[0.0, 0.0]] * (MAX_SIGNAL_POINTS + 1), f"at most {MAX_SIGNAL_POINTS}"),
    ([[0.0, 1e12]], "less than or equal"),
])
def test_a_bad_signal_message_is_refused_with_the_field(points: list[Any], why: str) -> None:
    text = json.dumps({"type": "signal", "detector": "force_slip_detector", "threshold": 1.0,
                       "points": points, "t": 1.0})
    with pytest.raises(ValidationError, match=why):
        parse_worker_message(text)


def test_signal_goes_to_the_robots_stream_only_and_slips_become_last_slip(
    snapshot: Any,
) -> None:
    hub = Hub(snapshot)
    hub.set_task("cob3", "carry")
    session = hub.attach_worker("cob3", Hello(motion="hold", sensors=SENSORS))
    fleet = hub.subscribe_all()
    signal = SignalMessage(detector="force_slip_detector", threshold=1.5,
                           points=[(1.0, 0.2), (1.05, 0.4)], t=1.05)
    hub.on_signal(session, signal)  # nobody follows the robot itself: not even built
    robot = hub.subscribe("cob3")
    hub.on_signal(session, signal)
    hub.on_slip(session, SlipMessage(detector="force_slip_detector", kind="slip_down",
                                     value=-2.0, t=1.1))
    assert [e.type for e in _queued(fleet)] == ["slip"]
    events = _queued(robot)
    assert [e.type for e in events] == ["signal", "slip"]
    assert events[0].data["points"] == [(1.0, 0.2), (1.05, 0.4)]
    assert events[0].data["received"] > 1e9  # the service's clock, for the page's axis
    last = hub.robot("cob3").to_json()["last_slip"]
    assert last["kind"] == "slip_down" and last["t"] == 1.1 and last["received"] > 1e9
    assert hub.robot("cob3").to_json()["motion_source"] == "monitor"


def _queued(sub: Any) -> list[Any]:
    out = []
    while not sub.queue.empty():
        out.append(sub.queue.get_nowait())
    return out


def test_a_slip_seen_across_a_gap_says_so_on_the_robots_stream(snapshot: Any) -> None:
    hub = Hub(snapshot)
    hub.set_task("cob3", "carry")
    session = hub.attach_worker("cob3", Hello(motion="hold", sensors=SENSORS))
    robot = hub.subscribe("cob3")
    message = parse_worker_message(json.dumps({
        "type": "slip", "detector": "tactile_slip_detector", "kind": "slip", "value": 0.02,
        "t": 4.2, "across_gap": True, "gap_seconds": 0.466, "gap_frames": 13}))
    assert isinstance(message, SlipMessage)
    hub.on_slip(session, message)
    data = _queued(robot)[-1].data
    assert (data["across_gap"], data["gap_frames"], data["gap_seconds"]) == (True, 13, 0.466)
    with pytest.raises(ValidationError, match="gap_frames"):
        parse_worker_message(json.dumps({
            "type": "slip", "detector": "tactile_slip_detector", "kind": "slip", "value": 0.02,
            "t": 4.2, "across_gap": True, "gap_seconds": 0.5, "gap_frames": -1}))
