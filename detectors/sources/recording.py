"""A recording replayed as a worker's source: ``bag:PATH`` or ``csv:PATH`` (open loop).

Frames come out in time order, wrench before tactile at equal times, as the combined detector
needs them, and the recording's motion commands (``Recording.commands``: a bag's command topics)
among them, each before the samples of its time; the grip the controller commands goes nowhere.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from slipkb.detectors.algorithms.frames import Frame, JointFrame, TactileFrame, WrenchSample
from slipkb.detectors.algorithms.streams import Recording


class RecordingSource:
    """A recording replayed in time order (open loop: the grip command goes nowhere)."""

    closed_loop = False

    def __init__(self, recording: Recording, spec: str = "bag") -> None:
        self.spec = spec
        self.recording = recording
        # A command before the samples of its time: it was sent before they were measured.
        frames: list[tuple[float, int, Frame]] = [(c.t, -1, c) for c in recording.commands]
        if recording.wrench is not None:
            w = recording.wrench
            for i in range(len(w)):
                frames.append(
                    (float(w.t[i]), 0, WrenchSample(float(w.t[i]), int(w.seq[i]), w.force[i]))
                )
        if recording.tactile is not None:
            tac = recording.tactile
            for i in range(len(tac)):
                pads = tuple(p[i] for p in tac.pads)
                frames.append(
                    (float(tac.t[i]), 1, TactileFrame(float(tac.t[i]), int(tac.seq[i]), pads))
                )
        if recording.joints is not None:
            j = recording.joints
            for i in range(len(j)):
                frames.append(
                    (
                        float(j.t[i]),
                        2,
                        JointFrame(float(j.t[i]), j.position[i], j.velocity[i], j.names),
                    )
                )
        # Wrench before tactile at equal times (the combined detector holds the wrench).
        frames.sort(key=lambda f: (f[0], f[1]))
        self._frames = [f[2] for f in frames]
        self._next = 0
        self.sensors = tuple(
            name
            for name, stream in (
                ("tactile_sensor", recording.tactile),
                ("wrench_sensor", recording.wrench),
            )
            if stream is not None and len(stream) > 0
        )
        self.end = frames[-1][0] if frames else 0.0

    def frames(self, until: float) -> Iterator[Frame]:
        while self._next < len(self._frames) and self._frames[self._next].t <= until:
            self._next += 1
            yield self._frames[self._next - 1]

    @property
    def done(self) -> bool:
        return self._next >= len(self._frames)

    def set_grip(self, grip: float) -> None:
        """Open loop: a recording cannot react to the grip."""

    def set_task(self, task: str | None) -> None:
        """A recording does not follow the planner."""

    @property
    def waiting_for(self) -> str | None:
        return None


def open_bag(path: str | Path, **options: Any) -> RecordingSource:
    """A ROS 1 or ROS 2 bag replayed (``options`` go to the bag reader: topics, ...)."""
    from slipkb.detectors.io.recordings import read_recording

    return RecordingSource(read_recording(path, **options), spec=f"bag:{path}")


def open_csv(path: str | Path) -> RecordingSource:
    """A CSV recording (one window) replayed."""
    from slipkb.detectors.io.recordings import read_recording

    return RecordingSource(read_recording(f"csv:{path}"), spec=f"csv:{path}")
