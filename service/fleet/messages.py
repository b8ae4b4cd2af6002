"""Decision messages to workers: what changed for a worker, and what it must (de)activate.

A decision is pushed when what the worker acts on changes (:meth:`DecisionMessages.key`):
motion, task, sensors, detector, controller or their parameters; a strategy swap or a new
explanation that keeps all of these pushes nothing. ``activate``/``deactivate`` follow §3.3 of
the paper: a detector is activated only if it is not already active, judged against what the
worker runs once it applied every decision sent (:func:`expected_active`).
"""

from __future__ import annotations

from typing import Any

from slipkb.ontology.algorithms import controller_parameters, detector_parameters
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.ontology.protocol import ActiveState, DecisionMessage, Selected
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.robots import RobotRecord


class DecisionMessages:
    """Builds the decision messages of one knowledge base (its parameters prepared once)."""

    def __init__(self, kb: KnowledgeBase, kb_revision: int | None = None) -> None:
        self._kb_revision = kb_revision
        # Comparable forms of each detector's and controller's parameters.
        self._detectors = {d.name: repr(sorted(d.parameters.items())) for d in kb.detectors}
        self._controllers = {c.name: repr(sorted(c.parameters.items())) for c in kb.controllers}
        self._selected = {
            **{("detector", d.name): _selected(kb, "detector", d.name) for d in kb.detectors},
            **{("controller", c.name): _selected(kb, "controller", c.name) for c in kb.controllers},
        }

    def key(self, decision: Decision | None) -> tuple[Any, ...] | None:
        """What a worker acts on: contexts, sensors, detector and controller with parameters.

        Two decisions with equal keys need no push, even across knowledge bases (compare the
        key of each by its own knowledge base's builder).
        """
        if decision is None:
            return None
        return (
            decision.motion,
            decision.task,
            decision.sensors,
            decision.detector,
            decision.controller,
            None if decision.detector is None else self._detectors.get(decision.detector, ""),
            None if decision.controller is None else self._controllers.get(decision.controller, ""),
        )

    def message(self, robot: RobotRecord, decision: Decision) -> DecisionMessage:
        """The message that brings ``robot``'s worker to ``decision``, as its ``decision_seq``."""
        wanted = [n for n in (decision.detector, decision.controller) if n]
        active = expected_active(robot.session, robot.acked)
        return DecisionMessage(
            decision_seq=robot.decision_seq,
            motion=decision.motion,
            task=decision.task,
            sensors=sorted(decision.sensors),
            detector=self._selected.get(("detector", decision.detector or "")),
            controller=self._selected.get(("controller", decision.controller or "")),
            activate=[n for n in wanted if n not in active],
            deactivate=sorted(active - set(wanted)),
            strategy=decision.strategy,
            kb_hash=decision.kb_hash,
            kb_revision=self._kb_revision,
            reason=decision.explanation.summary,
        )


def expected_active(session: WorkerSession | None, acked: ActiveState | None) -> set[str]:
    """What the worker runs once it applied everything sent to it (§3.3 of the paper).

    With nothing unacknowledged that is exactly what it acknowledged, so the service never
    activates what the worker acknowledged as active.
    """
    acked_seq = acked.decision_seq if acked is not None else -1
    if session is not None and session.pending:
        last = max(session.pending)
        if last > acked_seq:
            return {n for n in session.pending[last] if n}
    if acked is None:
        return set()
    return {n for n in (acked.detector, acked.controller) if n}


def _selected(kb: KnowledgeBase, kind: str, name: str) -> Selected:
    """The detector or controller with the typed values it runs with, defaults filled in
    (checked when the knowledge base loaded): the worker uses exactly what it is sent."""
    if kind == "detector":
        values = detector_parameters(kb.detector(name), kb)
    else:
        values = controller_parameters(kb.controller(name))
    return Selected(name=name, parameters=values)
