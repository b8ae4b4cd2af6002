"""A worker's source by spec: ``SCHEME:ARGUMENT``, one explicit registry of schemes.

=========  ==========================================  ==========================================
scheme     argument                                    source
=========  ==========================================  ==========================================
``sim``    a world script, e.g. ``hand_over``, with    :class:`~.sim.SimSource` (closed loop)
           ``?stop=SENSOR@T0[-T1]`` to stop a stream
           (``dead=`` sends zeros, ``frozen=``
           repeats the last frame)
``bag``    a ROS 1 ``.bag``, a ROS 2 bag folder or     :class:`~.recording.RecordingSource`
           file                                        (replay, open loop)
``csv``    a CSV recording of one window (the layout   :class:`~.recording.RecordingSource`
           of :mod:`slipkb.detectors.io.csvfile`)      (replay, open loop)
=========  ==========================================  ==========================================

The runtime (:mod:`slipkb.detectors.runtime`) takes any object with the
:class:`~slipkb.detectors.runtime.worker.Source` interface; this registry is only how the CLI
and the demo turn a spec into one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from slipkb.detectors.runtime.worker import Source
from slipkb.ontology.errors import WorkerError
from slipkb.ontology.model import KnowledgeBase


def _sim(argument: str, kb: KnowledgeBase | None, seed: int, options: dict[str, Any]) -> Source:
    from slipkb.detectors.sources.sim import open_sim

    return open_sim(argument, kb=kb, seed=seed)


def _bag(argument: str, kb: KnowledgeBase | None, seed: int, options: dict[str, Any]) -> Source:
    from slipkb.detectors.sources.recording import open_bag

    return open_bag(argument, **options)


def _csv(argument: str, kb: KnowledgeBase | None, seed: int, options: dict[str, Any]) -> Source:
    from slipkb.detectors.sources.recording import open_csv

    return open_csv(argument)


#: Scheme -> factory ``(argument, kb, seed, options) -> Source``; the simulator and the bag
#: reader are imported only when their scheme is asked for.
SOURCES: dict[str, Callable[[str, KnowledgeBase | None, int, dict[str, Any]], Source]] = {
    "sim": _sim,
    "bag": _bag,
    "csv": _csv,
}


def open_source(
    spec: str, *, kb: KnowledgeBase | None = None, seed: int = 0, **options: Any
) -> Source:
    """The source a spec names (see the module docstring).

    Args:
        spec: ``sim:SCRIPT[?stop=...]``, ``bag:PATH`` or ``csv:PATH``.
        kb: the knowledge base (the simulated world takes its grasp geometry).
        seed: the simulated world's noise seed.
        options: passed to the bag reader (topic names, ...).

    Raises:
        WorkerError: an unknown scheme or an empty argument (lists the valid schemes).
        RecordingError / WorldError: from the bag reader or the world's script parser.
    """
    scheme, sep, argument = spec.partition(":")
    if not sep or not argument or scheme not in SOURCES:
        raise WorkerError(
            f"source {spec!r}: expected SCHEME:ARGUMENT with scheme "
            f"{' or '.join(sorted(SOURCES))} (e.g. sim:hand_over, bag:recording.bag, "
            "csv:recording.csv)"
        )
    return SOURCES[scheme](argument, kb, seed, options)
