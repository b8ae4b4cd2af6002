"""The paper's three detectors called directly: batch traces and defaults by name.

A knowledge base's detector runs as whatever graph of registered algorithms it describes
(:func:`slipkb.detectors.algorithms.graph.compose`, what a worker does); this module is the
other way in, for the paper's detectors by their names (``force_slip_detector``, ...; the CLI's
short names ``force``, ``tactile``, ``combined``): their vectorised batch traces over a whole
recording (``slipkb detect``, ``calibrate``, the evaluation) and their paper defaults when no
knowledge base is at hand::

    det = build_detector("combined", kb.detector("combined_slip_detector"), kb)
    out = det.feed(WrenchSample(t, seq, force))    # None: held for the next tactile frame
    out = det.feed(TactileFrame(t, seq, pads))     # SlipOutput(value, state, event, ...)

A streaming detector built here equals the composed one of the same graph (tested).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slipkb.detectors.algorithms.combined import CombinedSlipDetector, combined_trace
from slipkb.detectors.algorithms.force import ForceSlipDetector, force_trace
from slipkb.detectors.algorithms.frames import SlipDetector, SlipTrace
from slipkb.detectors.algorithms.params import (
    CombinedParameters,
    ForceParameters,
    TactileParameters,
)
from slipkb.detectors.algorithms.streams import Recording
from slipkb.detectors.algorithms.tactile import TactileSlipDetector, tactile_trace
from slipkb.ontology.errors import ParameterError, RecordingError, UnknownNameError
from slipkb.ontology.model import Detector, KnowledgeBase

Parameters = ForceParameters | TactileParameters | CombinedParameters


@dataclass(frozen=True)
class DetectorSpec:
    """One registered detector: how to read its parameters, build it, run it in batch."""

    name: str
    output_type: str
    inputs: frozenset[str]
    read_parameters: Callable[[Detector, KnowledgeBase], Parameters]
    default_parameters: Callable[[], Parameters]
    build: Callable[[Any], SlipDetector]
    trace: Callable[[Recording, Any], SlipTrace]

    def parameters(
        self, detector: Detector | None = None, kb: KnowledgeBase | None = None
    ) -> Parameters:
        """Parameters from the knowledge base, or the paper's defaults without a detector."""
        if detector is None:
            return self.default_parameters()
        if kb is None:
            raise ParameterError(
                f"detector {detector.name}: its parameters need the knowledge base"
            )
        if detector.name != self.name:
            raise ParameterError(
                f"detector {detector.name} given to the {self.name} implementation"
            )
        return self.read_parameters(detector, kb)


def _need(recording: Recording, stream: str, detector: str) -> Any:
    value = getattr(recording, stream)
    if value is None or len(value) == 0:
        raise RecordingError(
            f"no {stream} stream (or it is empty); {detector} needs it",
            file=recording.source or None,
        )
    return value


def _force_trace(recording: Recording, params: ForceParameters) -> SlipTrace:
    return force_trace(_need(recording, "wrench", "force_slip_detector"), params)


def _tactile_trace(recording: Recording, params: TactileParameters) -> SlipTrace:
    return tactile_trace(_need(recording, "tactile", "tactile_slip_detector"), params)


def _combined_trace(recording: Recording, params: CombinedParameters) -> SlipTrace:
    tactile = _need(recording, "tactile", "combined_slip_detector")
    wrench = _need(recording, "wrench", "combined_slip_detector")
    return combined_trace(tactile, wrench, params)


DETECTORS: dict[str, DetectorSpec] = {
    "force_slip_detector": DetectorSpec(
        name="force_slip_detector",
        output_type=ForceSlipDetector.output_type,
        inputs=ForceSlipDetector.inputs,
        read_parameters=ForceParameters.from_detector,
        default_parameters=ForceParameters,
        build=ForceSlipDetector,
        trace=_force_trace,
    ),
    "tactile_slip_detector": DetectorSpec(
        name="tactile_slip_detector",
        output_type=TactileSlipDetector.output_type,
        inputs=TactileSlipDetector.inputs,
        read_parameters=TactileParameters.from_detector,
        default_parameters=TactileParameters,
        build=TactileSlipDetector,
        trace=_tactile_trace,
    ),
    "combined_slip_detector": DetectorSpec(
        name="combined_slip_detector",
        output_type=CombinedSlipDetector.output_type,
        inputs=CombinedSlipDetector.inputs,
        read_parameters=CombinedParameters.from_detector,
        default_parameters=CombinedParameters,
        build=CombinedSlipDetector,
        trace=_combined_trace,
    ),
}

#: The CLI's short names.
ALIASES: dict[str, str] = {
    "force": "force_slip_detector",
    "tactile": "tactile_slip_detector",
    "combined": "combined_slip_detector",
}


def resolve_detector_name(name: str) -> str:
    """``force`` -> ``force_slip_detector``; a registry key is returned as is."""
    if name in DETECTORS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    raise UnknownNameError("detector", name, [*DETECTORS, *ALIASES])


def detector_spec(name: str) -> DetectorSpec:
    return DETECTORS[resolve_detector_name(name)]


def with_thresholds(
    params: Parameters,
    *,
    threshold: float | None = None,
    force: float | None = None,
    tactile: float | None = None,
) -> Parameters:
    """``params`` with thresholds replaced (``threshold`` for force/tactile, ``force`` and
    ``tactile`` for the combined detector); a threshold the detector does not have is an error."""
    if isinstance(params, CombinedParameters):
        if threshold is not None:
            raise ParameterError(
                "the combined detector has two thresholds: give force_threshold and/or "
                "tactile_threshold (--force-threshold, --tactile-threshold)"
            )
        return dataclasses.replace(
            params,
            force=(
                dataclasses.replace(params.force, threshold=force)
                if force is not None
                else params.force
            ),
            tactile=(
                dataclasses.replace(params.tactile, threshold=tactile)
                if tactile is not None
                else params.tactile
            ),
        )
    if force is not None or tactile is not None:
        raise ParameterError(
            "force_threshold / tactile_threshold belong to the combined detector; use "
            "threshold (--threshold) for the force and tactile detectors"
        )
    return dataclasses.replace(params, threshold=threshold) if threshold is not None else params


def build_detector(
    name: str, detector: Detector | None = None, kb: KnowledgeBase | None = None
) -> SlipDetector:
    """A paper detector by name (or alias) from the knowledge base, or with defaults."""
    spec = detector_spec(name)
    return spec.build(spec.parameters(detector, kb))


def run_detector(
    name: str,
    recording: Recording,
    *,
    detector: Detector | None = None,
    kb: KnowledgeBase | None = None,
    threshold: float | None = None,
) -> SlipTrace:
    """Run a detector over a whole recording (batch).

    ``threshold`` replaces the detector's main threshold: for the combined detector the tactile
    one (calibrated per hand; the force threshold keeps the knowledge base's value).
    """
    spec = detector_spec(name)
    params = spec.parameters(detector, kb)
    if threshold is not None:
        params = (
            with_thresholds(params, tactile=threshold)
            if isinstance(params, CombinedParameters)
            else with_thresholds(params, threshold=threshold)
        )
    return spec.trace(recording, params)
