"""A push's JSON is built from cached parts, not by the model: it must be exactly the model's.

The hub encodes what only changes with the decision once per decision (``messages.py``) and
fills in ``decision_seq``, ``activate`` and ``deactivate`` per push. A worker (or any client
that compares bytes, caches or signs them) must not be able to tell: every text pushed here is
byte for byte what pydantic dumps for the same message.
"""

from __future__ import annotations

import itertools
from typing import Any

from slipkb.ontology.protocol import Ack, DecisionMessage, Hello, MotionChange
from slipkb.service.fleet.fanout import WorkerSession
from slipkb.service.fleet.hub import Hub

SENSORS = ["tactile_sensor", "wrench_sensor"]
#: Notes end up in ``reason``: quotes, backslashes and non-ASCII characters must come out as
#: pydantic writes them (a note has no control characters: the protocol refuses them).
NOTES = [None, 'said "hold" \\ twice / so', "über die Kante: grüßen ✓ 𝄞"]


def _texts(session: WorkerSession) -> list[str]:
    out = []
    while not session.outbox.empty():
        item = session.outbox.get_nowait()
        assert item.kind == "decision"
        out.append(item.text)
    return out


def _ack(hub: Hub, session: WorkerSession, text: str) -> None:
    m = DecisionMessage.model_validate_json(text)
    hub.on_ack(
        session,
        Ack(
            decision_seq=m.decision_seq,
            detector=m.detector.name if m.detector else None,
            controller=m.controller.name if m.controller else None,
            detector_parameters=m.detector.parameters if m.detector else None,
            controller_parameters=m.controller.parameters if m.controller else None,
        ),
    )


def test_every_pushed_text_is_the_models_json_byte_for_byte(snapshot: Any) -> None:
    hub = Hub(snapshot)
    motions = [m.name for m in snapshot.kb.motion_contexts]
    tasks = [t.name for t in snapshot.kb.task_contexts]
    seen = 0
    for i, task in enumerate(tasks):
        robot = f"r{i}"
        hub.set_task(robot, task)
        session = hub.attach_worker(robot, Hello(motion=motions[0], sensors=SENSORS), register=True)
        texts = _texts(session)
        # Unacknowledged pushes (activate judged against what was sent) and acknowledged ones.
        for k, (motion, note) in enumerate(itertools.product(motions[1:] + motions[:1], NOTES)):
            hub.on_motion(session, MotionChange(motion=motion, confidence=0.5, note=note))
            new = _texts(session)
            if k % 2 and new:
                _ack(hub, session, new[-1])
            texts += new
        for text in texts:
            assert DecisionMessage.model_validate_json(text).model_dump_json() == text
        seen += len(texts)
        assert any('"activate":[]' not in t for t in texts)  # some activate, some do not
        assert any('"activate":[]' in t for t in texts)
    assert seen > len(tasks) * len(motions)


def test_the_reason_with_a_note_is_pushed_as_written(snapshot: Any) -> None:
    hub = Hub(snapshot)
    motions = [m.name for m in snapshot.kb.motion_contexts]
    hub.set_task("a", snapshot.kb.task_contexts[0].name)
    session = hub.attach_worker("a", Hello(motion=motions[0], sensors=SENSORS), register=True)
    _texts(session)
    hub.on_motion(session, MotionChange(motion=motions[1], confidence=0.5, note=NOTES[2]))
    (text,) = _texts(session)
    message = DecisionMessage.model_validate_json(text)
    assert NOTES[2] in message.reason
    assert message.decision_seq == 2 and message.motion == motions[1]
