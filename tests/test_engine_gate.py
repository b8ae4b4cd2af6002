"""The gate of live edits, in the calling thread and in a child process: the same answers."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from kb_fixtures import append, copy_kb
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.engine.gate import ProcessGate, gate


@pytest.fixture
def process_gate() -> Iterator[ProcessGate]:
    checker = ProcessGate()
    yield checker
    checker.close()


def test_a_child_checks_as_the_thread_does(tmp_path: Path, process_gate: ProcessGate) -> None:
    kb = copy_kb(tmp_path)
    here, there = gate(kb), process_gate(kb)
    assert there.snapshot.kb_hash == here.snapshot.kb_hash
    assert [(r.case.name, r.passed) for r in there.cases] == [
        (r.case.name, r.passed) for r in here.cases]
    assert there.failed == [] and len(there.cases) > 10
    decided = there.snapshot.decide("move_base", "hand_over")
    assert decided.detector == "combined_slip_detector"


def test_a_child_reports_every_located_problem(tmp_path: Path,
                                               process_gate: ProcessGate) -> None:
    kb = copy_kb(tmp_path)
    append(kb / "rules" / "ranked.lp", "\nbroken rule :- .\n")
    with pytest.raises(KnowledgeBaseError) as refused:
        process_gate(kb)
    assert any(p.file and p.file.endswith("rules/ranked.lp") and p.line
               for p in refused.value.problems), refused.value


def test_a_child_that_died_is_reported_and_replaced(tmp_path: Path,
                                                    process_gate: ProcessGate) -> None:
    kb = copy_kb(tmp_path)
    process_gate(kb)
    pid = process_gate.sandbox.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)  # the child, killed as the OOM killer would
    for _ in range(50):  # a dead child is noticed before the next job or while it runs
        try:
            assert process_gate(kb).failed == []
            break
        except KnowledgeBaseError as exc:
            assert "killed" in str(exc) or "died" in str(exc), exc
    assert process_gate.sandbox.started == 2
    assert process_gate(kb).failed == []
