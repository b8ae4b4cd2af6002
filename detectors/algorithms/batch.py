"""Run one named detector over a whole recording (``slipkb detect``, ``calibrate``, evaluation).

A thin layer over :mod:`.registry` (names, parameters, thresholds and batch traces, re-exported
here) that adds what the recording commands need: the streams a detector reads, errors located
by file and topic, and time windows.

**Time window and activation.** :func:`clip` cuts a recording to ``[start, end)``; a detector
run on the cut recording is activated at its first sample, so the force detector tares the
weight held at ``start`` (its time base stays the recording's).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from slipkb.detectors.algorithms.frames import SlipTrace
from slipkb.detectors.algorithms.params import CombinedParameters, ForceParameters
from slipkb.detectors.algorithms.registry import (
    Parameters,
    detector_spec,
    resolve_detector_name,
    with_thresholds,
)
from slipkb.detectors.algorithms.streams import (
    JointStream,
    Labels,
    Recording,
    TactileStream,
    WrenchStream,
)
from slipkb.ontology.errors import ParameterError, RecordingError, SignalError
from slipkb.ontology.model import KnowledgeBase

__all__ = [
    "Parameters",
    "clip",
    "fit_tare",
    "label_window",
    "needed_streams",
    "parameters",
    "resolve_detector_name",
    "run",
    "with_thresholds",
]

#: Recording stream that carries each input data type of a detector.
_STREAM_OF_TYPE = {"wrench": "wrench", "pressure_matrix": "tactile"}


def parameters(name: str, kb: KnowledgeBase | None) -> Parameters:
    """The detector's parameters from the knowledge base (None: the registry's defaults)."""
    spec = detector_spec(name)
    if kb is None:
        return spec.parameters()
    return spec.parameters(kb.detector(spec.name), kb)


def needed_streams(name: str) -> tuple[str, ...]:
    """The recording streams the detector reads (``tactile``, ``wrench``)."""
    return tuple(sorted(_STREAM_OF_TYPE[t] for t in detector_spec(name).inputs))


def run(name: str, recording: Recording, params: Parameters) -> SlipTrace:
    """The detector's batch trace over the recording (the registry's trace function).

    Raises:
        RecordingError: the recording's data do not fit the detector (e.g. a pad layout other
            than the knowledge base's): the detector's SignalError, located by file (and topic
            when the detector reads one stream).
    """
    try:
        return detector_spec(name).trace(recording, params)
    except SignalError as exc:
        if not recording.source:
            raise
        streams = needed_streams(name)
        topic = recording.meta.get(f"{streams[0]}_topic") if len(streams) == 1 else None
        raise RecordingError(str(exc), file=recording.source, topic=topic) from exc


# --- time windows -------------------------------------------------------------------------------


def label_window(labels: Labels | None, name: str, source: str = "") -> tuple[float, float]:
    """``[start, end)`` of the first segment labelled ``name`` (end: the next label or inf)."""
    if labels is None or name not in labels.names:
        valid = ", ".join(dict.fromkeys(labels.names)) if labels is not None else "(no labels)"
        raise RecordingError(
            f"no label {name!r} in the recording; labels: {valid}", file=source or None
        )
    i = labels.names.index(name)
    end = float(labels.t[i + 1]) if i + 1 < len(labels.t) else float("inf")
    return float(labels.t[i]), end


def clip(recording: Recording, start: float = 0.0, end: float = float("inf")) -> Recording:
    """The recording's samples with ``start <= t < end`` (times unchanged)."""
    if not end > start:
        raise RecordingError(
            f"empty time window: start {start} s is not before end {end} s",
            file=recording.source or None,
        )

    def keep(t: np.ndarray) -> np.ndarray:
        return (t >= start) & (t < end)

    tactile = wrench = joints = None
    if recording.tactile is not None:
        s = recording.tactile
        m = keep(s.t)
        tactile = TactileStream(s.t[m], s.seq[m], tuple(p[m] for p in s.pads), s.pad_names)
    if recording.wrench is not None:
        w = recording.wrench
        m = keep(w.t)
        wrench = WrenchStream(w.t[m], w.seq[m], w.force[m], w.torque[m], w.frame_id)
    if recording.joints is not None:
        j = recording.joints
        m = keep(j.t)
        joints = JointStream(j.t[m], j.names, j.position[m], j.velocity[m])
    return replace(recording, tactile=tactile, wrench=wrench, joints=joints)


# --- tare per recording -------------------------------------------------------------------------


def fit_tare(
    params: Parameters,
    recording: Recording,
    *,
    seconds: float | None = None,
    where: str = "",
) -> Parameters:
    """The parameters with a tare that fits this recording (a whole bag or one CSV window).

    Args:
        params: the detector's parameters; only force and combined ones have a tare.
        recording: the recording the detector is about to run over.
        seconds: when given, the tare is the wrench samples within this many seconds of the
            first one (0: no tare); else ``tare_samples`` as it is.
        where: the recording or window, for messages.

    Raises:
        ParameterError: a negative or non-finite ``seconds``, or a tare that covers every
            wrench sample (the detector would never become available); says what is valid.
    """
    force = params.force if isinstance(params, CombinedParameters) else params
    if not isinstance(force, ForceParameters):
        return params
    wrench = recording.wrench
    n_tare = force.tare_samples
    if seconds is not None:
        if not np.isfinite(seconds) or seconds < 0:
            raise ParameterError(f"tare seconds must be a finite number >= 0, got {seconds}")
        if wrench is None or len(wrench) == 0 or seconds == 0:
            n_tare = 0
        else:
            n_tare = int(np.count_nonzero(wrench.t < wrench.t[0] + seconds))
    n = len(wrench) if wrench is not None else 0
    if n and n_tare >= n:
        span = float(wrench.t[-1] - wrench.t[0]) if wrench is not None else 0.0
        raise ParameterError(
            f"{where or recording.source or 'the recording'}: the tare ({n_tare} wrench samples) "
            f"covers all {n} wrench samples, so the detector would never become available; "
            f"valid: a tare of 0 to {n - 1} samples (--tare-samples) or at most {span:g} s "
            "(--tare-seconds)"
        )
    new_force = replace(force, tare_samples=n_tare)
    if isinstance(params, CombinedParameters):
        return CombinedParameters(force=new_force, tactile=params.tactile)
    return new_force
