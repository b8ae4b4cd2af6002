"""What streaming detectors and the motion monitor eat and give back, one sample at a time.

A worker merges the sensor streams in time order (wrench before tactile at equal times) and
feeds each sample to the active detector's ``feed``; the detector answers with a
:class:`SlipOutput` for every sample at which it produces output, and None otherwise (samples
of streams it does not read; the combined detector holds wrench samples and answers at tactile
frames). Batch runs return a :class:`SlipTrace` with the same numbers for a whole recording.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.events import GapMarks, SlipEvent, StateArray
from slipkb.detectors.algorithms.streams import FloatArray


@dataclass(frozen=True, slots=True)
class WrenchSample:
    """One wrench sample: time (s), header seq, force (N) in the sensor frame, shape (3,)."""

    t: float
    seq: int
    force: Sequence[float] | FloatArray


@dataclass(frozen=True, slots=True)
class TactileFrame:
    """One tactile message: time (s), header seq, one raw matrix per pad (stream order)."""

    t: float
    seq: int
    pads: Sequence[FloatArray]


@dataclass(frozen=True, slots=True)
class JointFrame:
    """One joint-state sample: time (s), positions and velocities ``(n_joints,)``, their names."""

    t: float
    position: FloatArray
    velocity: FloatArray
    names: tuple[str, ...]


#: What a detector is fed.
Sample = WrenchSample | TactileFrame
#: What a worker's source yields: detector samples; for the motion monitor, joint states; and
#: the motions its controllers were commanded (a base velocity command, a hand or arm
#: trajectory goal), which the worker's arbiter fuses with the monitor's context.
Frame = WrenchSample | TactileFrame | JointFrame | MotionCommand


@dataclass(frozen=True, slots=True)
class SlipOutput:
    """A detector's answer to one sample.

    Attributes:
        t: the sample's time.
        value: the detector's continuous signal (force: signed N along the slip axis; tactile:
            unsigned slip_tactile; combined: the tactile signal).
        state: ``none``, ``slip``, ``slip_up`` or ``slip_down`` for this sample.
        event: the slip event this sample starts (rising edge after the hold-off), if any.
        available: False when a stream the detector needs is missing or stale.
        across_gap: this sample's value compares frames on either side of a gap (dropped
            frames or a pause); ``gap_seconds`` and ``gap_frames`` are its length.
    """

    t: float
    value: float
    state: str
    event: SlipEvent | None = None
    available: bool = True
    across_gap: bool = False
    gap_seconds: float = 0.0
    gap_frames: int = 0


@dataclass(frozen=True)
class SlipTrace:
    """A batch run over a recording.

    Attributes:
        detector: the registry name of the detector.
        t: ``(n,)`` output times (wrench times for force, tactile times otherwise).
        value: ``(n,)`` the continuous signal (as in :class:`SlipOutput`).
        states: ``(n,)`` state codes (``events.STATE_NAMES``).
        events: the slip events.
        available: ``(n,)`` False where a needed stream was missing or stale.
        signals: the detector's other per-sample signals by name, e.g. ``force`` (aligned
            to ``t``) for the combined detector.
        stats: counts a user should see (gaps, dropped frames, stale resets, ...).
        gaps: per sample, the gap its value was compared across (tactile and combined; None
            for detectors that compare no frames).
    """

    detector: str
    t: FloatArray
    value: FloatArray
    states: StateArray
    events: list[SlipEvent]
    available: np.ndarray
    signals: dict[str, FloatArray] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)
    gaps: GapMarks | None = None


@runtime_checkable
class SlipDetector(Protocol):
    """What every streaming slip detector, and every node of a composed one, offers.

    A node is fed every sample in time order and answers the samples of the streams it reads;
    a node that consumes other nodes (the slip fusion) feeds them in turn.
    """

    name: str
    output_type: str  # the ontology data type of its output port
    inputs: frozenset[str]  # data types of the sensor streams it reads

    def reset(self) -> None:
        """Activation: forget history (flow, tare, events)."""

    def feed(self, sample: Sample) -> SlipOutput | None:
        """One sample in time order; None when the sample produces no output."""

    def available(self, now: float) -> bool:
        """False when a stream it needs is missing or older than its ``stale_after``."""
