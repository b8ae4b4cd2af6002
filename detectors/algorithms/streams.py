"""Sensor streams as arrays: what recordings hold and what the detectors read.

These are the contract between ``recordings`` (ROS bags in and out), ``simulator`` (makes
them), the detectors, the motion monitor and the evaluation. Times are seconds from the start of
the recording (``Recording.start_ns`` is the absolute start); ``seq`` are the header sequence
numbers as recorded (gaps mean dropped frames). Tactile readings stay raw (SDH-2: 0..4095);
normalisation is the tactile detector's job, with the ``full_scale`` parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from slipkb.detectors.algorithms.arbiter import MotionCommand

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class TactileStream:
    """Pressure matrices of every pad. ``pads[i]`` has shape ``(n_frames, rows_i, cols_i)``."""

    t: FloatArray  # (n_frames,)
    seq: IntArray  # (n_frames,)
    pads: tuple[FloatArray, ...]
    pad_names: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class WrenchStream:
    """Force (N) and torque (Nm) in the sensor frame, each ``(n_samples, 3)``."""

    t: FloatArray
    seq: IntArray
    force: FloatArray
    torque: FloatArray
    frame_id: str = ""

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class JointStream:
    """Joint positions and velocities, each ``(n_samples, n_joints)``; columns are ``names``."""

    t: FloatArray
    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class Labels:
    """Ground truth: action ``names[i]`` starts at ``t[i]`` and lasts until the next label."""

    t: FloatArray
    names: tuple[str, ...]

    def at(self, t: float) -> str | None:
        """The action in progress at time ``t`` (None before the first label)."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return self.names[i] if i >= 0 else None


@dataclass(frozen=True)
class Recording:
    """One recording; any stream may be absent (None)."""

    start_ns: int = 0
    tactile: TactileStream | None = None
    wrench: WrenchStream | None = None
    joints: JointStream | None = None
    labels: Labels | None = None
    source: str = ""  # file the recording was read from, for messages
    #: Motions announced by whoever commanded the robot (planner, base, hand), in time order.
    commands: tuple[MotionCommand, ...] = ()
    meta: dict[str, str] = field(default_factory=dict)
