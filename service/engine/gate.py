"""The one gate a knowledge base passes before it goes live: ``slipkb validate`` and ``slipkb
test`` in one call.

Every way a knowledge base changes while robots run (an edit over HTTP, a rollback, a file
edited by hand under ``slipkb serve --watch``) goes through :func:`gate`: Turtle, SHACL, the
extraction, ASP syntax and safety, the structure and coverage of the strategies asked for
(:func:`~slipkb.service.engine.snapshot.load_snapshot`), the OWL check with HermiT when asked
for, and then the decision cases of ``rules/cases.toml``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem, SlipkbError
from slipkb.service.engine.cases import (
    CASES_FILE,
    CaseResult,
    DecisionCase,
    load_cases,
    run_cases,
)
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.snapshot import Snapshot, load_snapshot


@dataclass(frozen=True)
class GateResult:
    """A knowledge base that loaded and checked, with the results of its decision cases."""

    snapshot: Snapshot
    cases: tuple[CaseResult, ...]

    @property
    def failed(self) -> list[Problem]:
        """A failing decision case as a problem of check ``case``, at its line of the file."""
        return [
            Problem("case", f"case {r.case.name} [{r.case.strategy}]: {r.message}",
                    file=r.case.file, line=r.case.line)
            for r in self.cases
            if not r.passed
        ]


def gate(
    kb_dir: Path,
    *,
    strategies: Iterable[str] | None = None,
    limits: EngineLimits | None = None,
    reasoner: bool = False,
) -> GateResult:
    """Check the knowledge base in ``kb_dir`` as ``validate`` and ``test`` do.

    It passes when this returns and :attr:`GateResult.failed` is empty; the decision cases
    are reported rather than raised so that a change's impact can name the failing ones.

    Raises:
        KnowledgeBaseError: every problem found before the cases could run.
    """
    snapshot = load_snapshot(kb_dir, reasoner=reasoner, strategies=strategies, limits=limits)
    cases_file = snapshot.paths.rules_dir / CASES_FILE
    files = (limits or EngineLimits()).files
    results = run_cases(snapshot, load_cases(cases_file, files)) if cases_file.exists() else []
    return GateResult(snapshot, tuple(results))


#: How much lower the child that checks edits runs than the service (``nice``).
GATE_NICENESS = 10


class ProcessGate:
    """:func:`gate` in a child process, so that an edit's checks (rdflib, pySHACL, clingo:
    CPU-bound, about half a second for the paper's knowledge base) do not hold the service's
    GIL while it answers decisions and pushes.

    The child checks the candidate and keeps it in the disk cache
    (:mod:`~slipkb.service.engine.disk_cache`, the same folder: ``$SLIPKB_CACHE_DIR`` is
    inherited); this process then takes the snapshot from there (milliseconds) and compiles
    the table it needs. Without a usable disk cache it loads the candidate again itself,
    which is slower but gives the same answer. One child is started on first use and kept;
    one that died is replaced and the check is reported as a problem.
    """

    def __init__(
        self,
        *,
        strategies: Iterable[str] | None = None,
        limits: EngineLimits | None = None,
        reasoner: bool = False,
    ) -> None:
        self._strategies = list(strategies) if strategies is not None else None
        self._limits = limits
        self._reasoner = reasoner
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def __call__(self, kb_dir: Path) -> GateResult:
        """Check ``kb_dir`` as :func:`gate` does (same result, same errors)."""
        with self._lock:
            if self._pool is None:
                # spawn, not fork: the service has threads (and an event loop) to not copy.
                self._pool = ProcessPoolExecutor(
                    1, mp_context=get_context("spawn"), initializer=_behind_the_service
                )
            pool = self._pool
        try:
            problems, cases = pool.submit(
                _gate_in_child, str(kb_dir), self._strategies, self._limits, self._reasoner
            ).result()
        except BrokenProcessPool as exc:
            with self._lock:
                self._pool = None
            raise KnowledgeBaseError(
                [Problem("gate", f"the process that checks the knowledge base died ({exc}); "
                         "nothing changed; the next change starts a new one")]
            ) from None
        if problems:
            raise KnowledgeBaseError(problems)
        snapshot = load_snapshot(kb_dir, strategies=self._strategies, limits=self._limits)
        return GateResult(snapshot, tuple(CaseResult(c, p, m) for c, p, m in cases))

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _behind_the_service() -> None:
    # The robots' decisions come first: on a busy machine the checks of an edit wait for a
    # free core instead of taking one from the service (an edit is slower then, not them).
    os.nice(GATE_NICENESS)


def _gate_in_child(
    kb_dir: str, strategies: list[str] | None, limits: EngineLimits | None, reasoner: bool
) -> tuple[list[Problem], list[tuple[DecisionCase, bool, str]]]:
    # What crosses back is plain data: the problems, or each case with its result.
    try:
        result = gate(Path(kb_dir), strategies=strategies, limits=limits, reasoner=reasoner)
    except KnowledgeBaseError as exc:
        return list(exc.problems), []
    except SlipkbError as exc:  # an unknown strategy: said as a problem, pickled as one
        return [Problem("gate", str(exc))], []
    return [], [(r.case, r.passed, r.message) for r in result.cases]
