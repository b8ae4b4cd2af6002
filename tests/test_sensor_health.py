"""Sensor health: every sick-sensor kind, on simulated streams and on both real recordings, is
reported with its reason; the batch check and the streaming one agree at every sample; the
worker reports a sick sensor unavailable (with the reason) and available again; ``slipkb detect``
and ``calibrate`` on a dead-wrench bag exit 3 and say why."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from slipkb.clients.cli import main
from slipkb.clients.cli.detect import EXIT_SICK_SENSOR, load_kb
from slipkb.detectors.algorithms.frames import Frame, TactileFrame, WrenchSample
from slipkb.detectors.algorithms.health import (
    STATE_NAMES,
    HealthLimits,
    HealthTrace,
    SensorHealth,
    check_recording,
    check_stream,
    limits_for,
    stream_values,
)
from slipkb.detectors.io.recordings import read_recording, write_bag
from slipkb.detectors.runtime.worker import Worker
from slipkb.detectors.sim.world import World
from slipkb.detectors.sources import open_source
from slipkb.ontology.model import KnowledgeBase
from slipkb.ontology.protocol import SensorsChange, parse_worker_message

KINDS = ("all_zero", "frozen", "nan", "low_rate")
REASON_WORDS = {
    "all_zero": "every value is 0.0",
    "frozen": "the same values",
    "nan": "non-finite values",
    "low_rate": "messages/s",
    "no_data": "no message",
}


@pytest.fixture(scope="module")
def kb() -> KnowledgeBase:
    return load_kb(None)


def streamed(sensor: str, t: np.ndarray, values: np.ndarray, limits: HealthLimits) -> list[str]:
    """The streaming check's state after each sample."""
    watch = SensorHealth(sensor, limits)
    return [watch.feed(float(ti), vi).state for ti, vi in zip(t, values, strict=True)]


def assert_equal_forms(trace: HealthTrace, t: np.ndarray, values: np.ndarray,
                       limits: HealthLimits) -> None:
    batch = [STATE_NAMES[int(code)] for code in trace.states]
    assert streamed(trace.sensor, t, values, limits) == batch


def make_sick(kind: str, t: np.ndarray, values: np.ndarray, start: int, stop: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """The stream with samples ``start:stop`` made sick in the way ``kind`` says."""
    t, values = t.copy(), values.copy()
    if kind == "all_zero":
        values[start:stop] = 0.0
    elif kind == "frozen":
        values[start:stop] = values[start]
    elif kind == "nan":
        values[start:stop] = np.nan
    elif kind == "low_rate":
        keep = np.ones(len(t), dtype=bool)
        keep[start:stop] = False
        keep[start:stop:8] = True  # one sample in eight: far below the declared rate
        return t[keep], values[keep]
    return t, values


# --- simulated streams ----------------------------------------------------------------------------


def noisy_wrench(seconds: float = 6.0, rate: float = 50.0, seed: int = 3
                 ) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    return np.arange(n) / rate, np.array([0.0, 0.0, -15.0]) + rng.normal(0, 0.15, (n, 3))


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_on_a_simulated_wrench_is_reported_with_its_reason_and_clears(
    kind: str, kb: KnowledgeBase
) -> None:
    limits = limits_for("wrench_sensor", kb)
    assert limits.rate_hz == 50.0 and limits.frozen_samples == 25  # 0.5 s at the declared rate
    t, values = make_sick(kind, *noisy_wrench(), 100, 200)  # 2 s to 4 s
    trace = check_stream("wrench_sensor", t, values, limits)
    assert [e.state for e in trace.episodes] == [kind]
    episode = trace.episodes[0]
    assert episode.reason.startswith("wrench_sensor: ")
    assert REASON_WORDS[kind] in episode.reason
    # The rate is counted over the last second: it is seen late, and clears late, by up to it.
    assert 1.9 <= episode.start <= 3.0 and episode.end <= (5.0 if kind == "low_rate" else 4.0)
    assert STATE_NAMES[int(trace.states[-1])] == "healthy"  # recovered
    assert_equal_forms(trace, t, values, limits)


def test_a_healthy_stream_is_healthy_and_a_missing_one_has_no_data(kb: KnowledgeBase) -> None:
    t, values = noisy_wrench()
    limits = limits_for("wrench_sensor", kb)
    trace = check_stream("wrench_sensor", t, values, limits)
    assert trace.healthy and trace.reasons == []
    assert_equal_forms(trace, t, values, limits)
    empty = check_stream("wrench_sensor", np.zeros(0), np.zeros((0, 3)), limits)
    assert [e.state for e in empty.episodes] == ["no_data"]
    assert empty.reasons == [
        "wrench_sensor: no message in the recording (not publishing, or the wrong topic?)"
    ]


def test_a_whole_dead_stream_says_how_many_messages() -> None:
    t = np.arange(412) / 50.0
    trace = check_stream("wrench_sensor", t, np.zeros((412, 3)), HealthLimits(rate_hz=50.0))
    assert trace.reasons == [
        "wrench_sensor: every value is 0.0 in 412 messages (dead or unplugged?)"
    ]


def test_streaming_silence_is_no_data_and_the_stream_restarts_after_it() -> None:
    watch = SensorHealth("wrench_sensor", HealthLimits(rate_hz=50.0, silence=0.5))
    assert watch.check(0.0).state == "no_data"  # nothing yet
    for k in range(60):
        watch.feed(k / 50.0, [0.1 * (k % 7), 0.0, 1.0])
    assert watch.check(1.3).state == "healthy"
    silent = watch.check(2.0)
    assert silent.state == "no_data" and "no message for" in silent.reason
    # Back after the silence: not called slow while its rate window fills again.
    assert watch.feed(3.0, [0.3, 0.0, 1.0]).state == "healthy"


def test_a_tactile_pad_out_of_contact_reading_zero_is_not_dead(kb: KnowledgeBase) -> None:
    # The DSA's dead band reads exactly 0 without contact (pads 1 and 2 of the real SDH-2
    # recording read 0 throughout), so an all-zero tactile array is "no contact", not sick.
    limits = limits_for("tactile_sensor", kb)
    assert not limits.zero_is_dead and limits.frozen_samples == 15  # 0.5 s at 30 Hz
    t = np.arange(90) / 30.0
    trace = check_stream("tactile_sensor", t, np.zeros((90, 500)), limits)
    assert trace.healthy
    assert_equal_forms(trace, t, np.zeros((90, 500)), limits)


@pytest.mark.parametrize(
    ("spec", "sensor", "kind"),
    [
        ("carry?dead=wrench_sensor@3-5", "wrench_sensor", "all_zero"),
        ("carry?frozen=wrench_sensor@3-5", "wrench_sensor", "frozen"),
        ("hold?frozen=tactile_sensor@3-5", "tactile_sensor", "frozen"),
    ],
)
def test_the_simulated_world_makes_dead_and_frozen_streams(
    spec: str, sensor: str, kind: str, kb: KnowledgeBase
) -> None:
    world = World(spec, seed=2)
    watch = SensorHealth(sensor, limits_for(sensor, kb))
    seen: dict[str, tuple[float, str]] = {}
    t = 0.0
    while t < 6.0 and not world.done:
        t += 0.01
        if world.waiting_for:
            world.set_task(world.waiting_for)
        world.set_grip(0.6)
        for frame in world.advance(t):
            if isinstance(frame, WrenchSample) and sensor == "wrench_sensor":
                health = watch.feed(frame.t, frame.force)
            elif isinstance(frame, TactileFrame) and sensor == "tactile_sensor":
                health = watch.feed(frame.t, frame.pads)
            else:
                continue
            if not health.healthy:
                seen.setdefault(health.state, (frame.t, health.reason))
    assert list(seen) == [kind]
    at, reason = seen[kind]
    assert 3.0 < at < 3.6  # within 0.5 s of the fault (and not before it)
    assert REASON_WORDS[kind] in reason
    assert watch.health.healthy  # recovered at 5 s


def test_the_healthy_simulated_scripts_are_healthy(kb: KnowledgeBase) -> None:
    world = World("carry", seed=1)
    watches = {s: SensorHealth(s, limits_for(s, kb)) for s in ("wrench_sensor", "tactile_sensor")}
    t = 0.0
    while not world.done and t < 20.0:
        t += 0.01
        if world.waiting_for:
            world.set_task(world.waiting_for)
        world.set_grip(0.6)
        for frame in world.advance(t):
            if isinstance(frame, WrenchSample):
                assert watches["wrench_sensor"].feed(frame.t, frame.force).healthy
            elif isinstance(frame, TactileFrame):
                assert watches["tactile_sensor"].feed(frame.t, frame.pads).healthy


# --- the real recordings ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_streams(request: pytest.FixtureRequest) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``sensor -> (t, values)`` of the SDH-2 tactile and the Baxter wrench recordings."""
    sdh2 = read_recording(request.getfixturevalue("sdh2_bag"))
    baxter = read_recording(request.getfixturevalue("baxter_bag"))
    tactile = stream_values(sdh2, "tactile_sensor")
    wrench = stream_values(baxter, "wrench_sensor")
    assert tactile is not None and wrench is not None
    return {"tactile_sensor": tactile, "wrench_sensor": wrench}


@pytest.mark.real_data
def test_the_real_recordings_are_healthy_and_say_what_they_lack(
    sdh2_bag: Path, baxter_bag: Path, kb: KnowledgeBase
) -> None:
    both = ("tactile_sensor", "wrench_sensor")
    sdh2 = check_recording(read_recording(sdh2_bag), both, kb)
    assert sdh2["tactile_sensor"].healthy  # pads 1 and 2 read 0 throughout: no contact
    assert [e.state for e in sdh2["wrench_sensor"].episodes] == ["no_data"]
    baxter = check_recording(read_recording(baxter_bag), both, kb)
    assert baxter["wrench_sensor"].healthy  # ~90 Hz against the declared 50
    assert baxter["tactile_sensor"].reasons == [
        "tactile_sensor: no message in the recording (not publishing, or the wrong topic?)"
    ]


@pytest.mark.real_data
@pytest.mark.parametrize("sensor", ["tactile_sensor", "wrench_sensor"])
@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_on_the_real_recordings_is_reported_with_its_reason(
    sensor: str, kind: str, real_streams: dict[str, tuple[np.ndarray, np.ndarray]],
    kb: KnowledgeBase,
) -> None:
    t, values = real_streams[sensor]
    limits = limits_for(sensor, kb)
    if kind == "all_zero" and sensor == "tactile_sensor":
        # Zero is no contact for a pad by default; a robot whose pads never read 0 in
        # contact-free use can say so.
        limits = replace(limits, zero_is_dead=True)
    n = len(t)
    start, stop = n // 3, n // 3 + max(limits.frozen_samples * 3, n // 4)
    t2, v2 = make_sick(kind, t, values, start, stop)
    trace = check_stream(sensor, t2, v2, limits)
    assert [e.state for e in trace.episodes] == [kind], trace.reasons
    reason = trace.episodes[0].reason
    assert reason.startswith(f"{sensor}: ") and REASON_WORDS[kind] in reason
    assert reason.endswith("?)")  # a guess at why
    assert_equal_forms(trace, t2, v2, limits)


def dead_wrench_bag(baxter_bag: Path, path: Path) -> Path:
    """A copy of the real Baxter recording whose wrench reads 0 in every message."""
    recording = read_recording(baxter_bag)
    w = recording.wrench
    assert w is not None
    dead = replace(w, force=np.zeros_like(w.force), torque=np.zeros_like(w.torque))
    return write_bag(path, replace(recording, wrench=dead))


def frozen_tactile_bag(sdh2_bag: Path, path: Path) -> Path:
    """A copy of the real SDH-2 recording whose pads repeat one message from 3 s on."""
    recording = read_recording(sdh2_bag)
    s = recording.tactile
    assert s is not None
    k = int(np.searchsorted(s.t, 3.0))
    pads = tuple(np.concatenate([p[:k], np.repeat(p[k : k + 1], len(p) - k, axis=0)])
                 for p in s.pads)
    return write_bag(path, replace(recording, tactile=replace(s, pads=pads)))


@pytest.mark.real_data
def test_detect_on_a_dead_wrench_bag_exits_3_and_says_why_first(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = dead_wrench_bag(baxter_bag, tmp_path / "dead.bag")
    assert main(["detect", "--bag", str(bag), "--detector", "force"]) == EXIT_SICK_SENSOR == 3
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "sensor not healthy: wrench_sensor: every value is 0.0 in 2841 messages "
        "(dead or unplugged?)"
    )
    assert main(["detect", "--bag", str(bag), "--detector", "force", "--json"]) == 3
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["health"]["wrench_sensor"]["healthy"] is False
    assert out["health"]["wrench_sensor"]["episodes"][0]["state"] == "all_zero"
    assert "every value is 0.0" in captured.err
    # --ignore-health says it and goes on.
    assert main(["detect", "--bag", str(bag), "--detector", "force", "--ignore-health"]) == 0
    assert "sensor not healthy" in capsys.readouterr().out


@pytest.mark.real_data
def test_calibrate_on_a_dead_wrench_says_the_sensor_not_the_tare(
    baxter_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = dead_wrench_bag(baxter_bag, tmp_path / "dead.bag")
    assert main(["calibrate", "--bag", str(bag), "--detector", "force"]) == 3
    text = capsys.readouterr().out
    assert "every value is 0.0 in 2841 messages (dead or unplugged?)" in text
    assert "not calibrated" in text and "tare" not in text
    assert main(["calibrate", "--bag", str(bag), "--detector", "force", "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["recommended"] is None


@pytest.mark.real_data
def test_detect_on_a_frozen_tactile_bag_exits_3(
    sdh2_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = frozen_tactile_bag(sdh2_bag, tmp_path / "frozen.bag")
    assert main(["detect", "--bag", str(bag), "--detector", "tactile"]) == 3
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("sensor not healthy: tactile_sensor: the same values")
    assert "(a hung driver re-sending its last message?)" in first
    # The real recording itself: exit 0, nothing said.
    assert main(["detect", "--bag", str(sdh2_bag), "--detector", "tactile"]) == 0
    assert "not healthy" not in capsys.readouterr().out


# --- the worker -----------------------------------------------------------------------------------


class Spoiled:
    """A worker source whose wrench frames ``spoil`` rewrites (feeding modified frames)."""

    def __init__(self, inner: Any, spoil: Callable[[WrenchSample], WrenchSample]) -> None:
        self.inner, self.spoil = inner, spoil
        self.spec, self.sensors, self.closed_loop = inner.spec, inner.sensors, inner.closed_loop

    def frames(self, until: float) -> Iterator[Frame]:
        for frame in self.inner.frames(until):
            yield self.spoil(frame) if isinstance(frame, WrenchSample) else frame

    @property
    def done(self) -> bool:
        return bool(self.inner.done)

    def set_grip(self, grip: float) -> None:
        self.inner.set_grip(grip)

    def set_task(self, task: str | None) -> None:
        self.inner.set_task(task)

    @property
    def waiting_for(self) -> str | None:
        return self.inner.waiting_for  # type: ignore[no-any-return]


def sensor_changes(worker: Worker, until: float) -> list[SensorsChange]:
    changes = []
    while worker.t < until:
        worker.step()
        changes += [m for m in worker.drain() if isinstance(m, SensorsChange)]
    return changes


def test_a_worker_reports_a_dead_wrench_unavailable_with_the_reason_and_back(
    kb: KnowledgeBase,
) -> None:
    worker = Worker("r1", open_source("sim:hold?dead=wrench_sensor@2-3", kb=kb), kb)
    worker.setup()
    changes = sensor_changes(worker, 4.0)
    assert [c.sensors for c in changes] == [["tactile_sensor"], ["tactile_sensor", "wrench_sensor"]]
    lost, back = changes
    assert lost.t is not None and 2.45 <= lost.t <= 2.6  # 25 zeros at 50 Hz
    assert lost.unhealthy is not None
    assert "every value is 0.0 in 25 messages" in lost.unhealthy["wrench_sensor"]
    assert back.unhealthy is None and back.t is not None and 3.0 <= back.t <= 3.05
    hello = worker.hello()
    assert hello.unhealthy is None and hello.sensors == ["tactile_sensor", "wrench_sensor"]


def test_a_worker_fed_nan_frames_reports_them_and_keeps_running(kb: KnowledgeBase) -> None:
    def spoil(frame: WrenchSample) -> WrenchSample:
        if 2.0 <= frame.t < 2.5:
            return WrenchSample(frame.t, frame.seq, np.array([np.nan, 0.0, 1.0]))
        return frame

    source = Spoiled(open_source("sim:hold", kb=kb), spoil)
    worker = Worker("r1", source, kb)
    worker.setup()
    worker.activate("force_slip_detector")  # a NaN would raise in it: the worker holds it back
    changes = sensor_changes(worker, 3.0)
    lost, back = changes
    assert lost.sensors == ["tactile_sensor"] and lost.unhealthy is not None
    assert "non-finite values" in lost.unhealthy["wrench_sensor"]
    assert worker.unhealthy == {} and back.sensors == ["tactile_sensor", "wrench_sensor"]


# --- the wire -------------------------------------------------------------------------------------


def test_the_sensors_message_carries_bounded_checked_reasons() -> None:
    ok = parse_worker_message(
        '{"type": "sensors", "sensors": ["tactile_sensor"], '
        '"unhealthy": {"wrench_sensor": "wrench_sensor: dead"}}'
    )
    assert isinstance(ok, SensorsChange)
    assert ok.unhealthy == {"wrench_sensor": "wrench_sensor: dead"}
    bad = [
        '{"type": "sensors", "sensors": ["wrench_sensor"], "unhealthy": {"wrench_sensor": "x"}}',
        '{"type": "sensors", "sensors": [], "unhealthy": {"wrench sensor": "x"}}',
        '{"type": "sensors", "sensors": [], "unhealthy": {"w": "line\\nbreak"}}',
        '{"type": "sensors", "sensors": [], "unhealthy": {"w": "' + "x" * 257 + '"}}',
        '{"type": "hello", "sensors": ["w"], "unhealthy": {"w": "x"}}',
    ]
    for text in bad:
        with pytest.raises(ValidationError):
            parse_worker_message(text)


def test_the_service_keeps_the_reasons_as_sensor_health_and_refuses_unknown_names(
    snapshot: Any,
) -> None:
    from fastapi.testclient import TestClient
    from slipkb.ontology.protocol import Hello
    from slipkb.service.http.app import create_app
    from slipkb.service.http.settings import Settings
    from starlette.websockets import WebSocketDisconnect

    reason = "wrench_sensor: every value is 0.0 in 25 messages in a row (dead or unplugged?)"
    with TestClient(create_app(Settings(), loader=lambda _: snapshot)) as client:
        client.put("/v1/robots/cob3/task", json={"task": "pick"})
        with client.websocket_connect("/v1/robots/cob3/worker") as ws:
            ws.send_json(Hello(motion="hold", sensors=["tactile_sensor", "wrench_sensor"])
                         .model_dump(mode="json"))
            assert ws.receive_json()["detector"]["name"] == "force_slip_detector"
            change = SensorsChange(sensors=["tactile_sensor"], t=3.0,
                                   unhealthy={"wrench_sensor": reason})
            ws.send_json(change.model_dump(mode="json"))
            pushed = ws.receive_json()
            assert pushed["detector"]["name"] == "tactile_slip_detector"
            state = client.get("/v1/robots/cob3").json()
            assert state["sensors"] == ["tactile_sensor"]
            assert state["sensor_health"] == {"wrench_sensor": reason}
            ws.send_json(SensorsChange(sensors=["tactile_sensor", "wrench_sensor"], t=4.0)
                         .model_dump(mode="json"))
            assert ws.receive_json()["detector"]["name"] == "force_slip_detector"
            assert client.get("/v1/robots/cob3").json()["sensor_health"] == {}
            ws.send_json({"type": "sensors", "sensors": [], "unhealthy": {"sonar": "x"}})
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
        assert closed.value.code == 1008
        assert "unhealthy.sonar" in closed.value.reason
        assert client.get("/v1/robots/cob3").json()["sensor_health"] == {}
