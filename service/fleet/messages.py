"""Decision messages to workers: what changed for a worker, and what it must (de)activate.

A decision is pushed when what the worker acts on changes (:meth:`DecisionMessages.key`):
motion, task, sensors, detector, controller or their parameters; a strategy swap or a new
explanation that keeps all of these pushes nothing. ``activate``/``deactivate`` follow §3.3 of
the paper: a detector is activated only if it is not already active, judged against what the
worker runs once it applied every decision sent (:func:`expected_active`). This is the one
place that rule is decided: the worker obeys the lists (:mod:`slipkb.ontology.protocol`).
A part "is active" when the worker runs it under that name *and* with the decision's
parameter values, so a knowledge base that changes a threshold re-activates the detector.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from pydantic_core import to_json
from slipkb.ontology.algorithms import controller_parameters, detector_parameters
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.ontology.protocol import ActiveState, DecisionMessage, Selected
from slipkb.service.fleet.fanout import EncodedDecision, WorkerSession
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
        #: The JSON around ``decision_seq``/``activate``/``deactivate`` of each decision seen,
        #: by what it says (:meth:`_parts`): a push fills in only what differs per push.
        self._texts: dict[tuple[Any, ...], tuple[str, str]] = {}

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
        return self.encoded(robot, decision).message

    def encoded(self, robot: RobotRecord, decision: Decision) -> EncodedDecision:
        """:meth:`message` as a push sends it: its JSON text, byte for byte what
        ``message.model_dump_json()`` gives, built without the model.

        Every field comes from the snapshot or the hub (names the knowledge base checked,
        parameters typed when it loaded), so nothing needs validating; and what only changes
        with the decision is encoded once per decision, not once per push: a push costs a
        dict lookup, two short lists and one string join (validating and dumping the model
        cost about 28 us of the 210 us a change and its ack took in the hub, measured in
        process on a loaded machine)."""
        detector = self._selected.get(("detector", decision.detector or ""))
        controller = self._selected.get(("controller", decision.controller or ""))
        wanted = [(s.name, parameters_key(s.parameters)) for s in (detector, controller) if s]
        active = expected_active(robot.session, robot.acked)
        activate = [name for name, key in wanted if active.get(name) != key]
        deactivate = sorted(set(active) - {name for name, _ in wanted})
        head, tail = self._parts(decision, detector, controller)
        text = (
            f'{{"type":"decision","decision_seq":{robot.decision_seq},{head},'
            f'"activate":{to_json(activate).decode()},'
            f'"deactivate":{to_json(deactivate).decode()},{tail}}}'
        )
        return EncodedDecision(robot.decision_seq, detector, controller, text)

    def _parts(
        self, decision: Decision, detector: Selected | None, controller: Selected | None
    ) -> tuple[str, str]:
        """The JSON members of the message before ``activate`` (from ``motion``) and after
        ``deactivate``, without braces: encoded by pydantic's serializer, as the whole model
        would be, once per distinct decision."""
        reason = decision.explanation.summary
        key = (
            decision.motion,
            decision.task,
            decision.sensors,
            decision.detector,  # a name stands for this builder's selection and parameters
            decision.controller,
            decision.strategy,
            decision.kb_hash,
            reason,
        )
        parts = self._texts.get(key)
        if parts is None:
            head = {
                "motion": decision.motion,
                "task": decision.task,
                "sensors": sorted(decision.sensors),
                "detector": detector,
                "controller": controller,
            }
            tail = {
                "strategy": decision.strategy,
                "kb_hash": decision.kb_hash,
                "kb_revision": self._kb_revision,
                "reason": reason,
            }
            parts = (to_json(head).decode()[1:-1], to_json(tail).decode()[1:-1])
            if len(self._texts) >= _MAX_TEXTS:
                self._texts.clear()  # notes that vary (times, counts) would grow it for ever
            self._texts[key] = parts
        return parts


def expected_active(
    session: WorkerSession | None, acked: ActiveState | None
) -> dict[str, str | None]:
    """What the worker runs once it applied everything sent to it (§3.3 of the paper): each
    part's name -> its :func:`parameters_key` (None: the worker did not say its parameters).

    With nothing unacknowledged that is exactly what it acknowledged, so the service never
    activates what the worker acknowledged as running with the decision's parameters.
    """
    acked_seq = acked.decision_seq if acked is not None else -1
    if session is not None and session.pending:
        last = max(session.pending)
        if last > acked_seq:
            return {s.name: parameters_key(s.parameters) for s in session.pending[last] if s}
    if acked is None:
        return {}
    parts = (
        (acked.detector, acked.detector_parameters),
        (acked.controller, acked.controller_parameters),
    )
    return {
        name: None if parameters is None else parameters_key(parameters)
        for name, parameters in parts
        if name
    }


#: parameters_key of the mappings seen last, by identity: every push compares the same few
#: mappings (the snapshot's selected parameters, the last ack's) and a key costs a JSON dump.
#: Each entry keeps its mapping alive, so an id is never another mapping's while it is here.
_KEYS: dict[int, tuple[Mapping[str, Any], str]] = {}
_MAX_KEYS = 4096
#: Distinct decisions whose JSON parts one builder keeps (contexts x strategies x notes).
_MAX_TEXTS = 4096


def parameters_key(parameters: Mapping[str, Any]) -> str:
    """A comparable form of parameter values, equal for the knowledge base's values and the
    same values back from a worker's JSON (tuples come back as lists, 2.0 may come back as 2).

    The mappings compared are never changed once made (a snapshot's, a parsed ack's), so the
    key of one is computed once."""
    hit = _KEYS.get(id(parameters))
    if hit is not None and hit[0] is parameters:
        return hit[1]
    key = _parameters_key(parameters)
    if len(_KEYS) >= _MAX_KEYS:
        _KEYS.clear()
    _KEYS[id(parameters)] = (parameters, key)
    return key


def _parameters_key(parameters: Mapping[str, Any]) -> str:
    def plain(value: Any) -> Any:
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        return value

    return json.dumps({k: plain(v) for k, v in parameters.items()}, sort_keys=True)


def _selected(kb: KnowledgeBase, kind: str, name: str) -> Selected:
    """The detector or controller with the typed values it runs with, defaults filled in
    (checked when the knowledge base loaded): the worker uses exactly what it is sent."""
    if kind == "detector":
        values = detector_parameters(kb.detector(name), kb)
    else:
        values = controller_parameters(kb.controller(name))
    return Selected(name=name, parameters=values)
