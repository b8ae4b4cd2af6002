"""The one gate a knowledge base passes before it goes live: ``slipkb validate`` and ``slipkb
test`` in one call.

Every way a knowledge base changes while robots run (an edit over HTTP, a rollback, a file
edited by hand under ``slipkb serve --watch``) goes through :func:`gate`: Turtle, SHACL, the
extraction, ASP syntax and safety, the structure and coverage of the strategies asked for
(:func:`~slipkb.service.engine.snapshot.load_snapshot`), the OWL check with HermiT when asked
for, and then the decision cases of ``rules/cases.toml``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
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
from slipkb.service.engine.sandbox import Sandbox, stage
from slipkb.service.engine.snapshot import Question, Snapshot, load_snapshot
from slipkb.service.kb.paths import content_hash, kb_paths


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
    every_strategy: bool = False,
) -> GateResult:
    """Check the knowledge base in ``kb_dir`` as ``validate`` and ``test`` do (``strategies``
    and ``every_strategy`` as :func:`~slipkb.service.engine.snapshot.load_snapshot` takes them).

    It passes when this returns and :attr:`GateResult.failed` is empty; the decision cases
    are reported rather than raised so that a change's impact can name the failing ones.

    Raises:
        KnowledgeBaseError: every problem found before the cases could run.
    """
    snapshot = load_snapshot(kb_dir, reasoner=reasoner, strategies=strategies, limits=limits,
                             every_strategy=every_strategy)
    cases_file = snapshot.paths.rules_dir / CASES_FILE
    files = (limits or EngineLimits()).files
    stage(f"running the decision cases of {cases_file.name}")
    results = run_cases(snapshot, load_cases(cases_file, files)) if cases_file.exists() else []
    return GateResult(snapshot, tuple(results))


#: What the gate's child imports before its first job (rdflib, pySHACL, clingo: seconds).
GATE_MODULES = (
    "slipkb.service.engine.validate",
    "slipkb.service.kb.loader",
    "slipkb.service.kb.shacl",
    "slipkb.service.kb.extract",
)


class ProcessGate:
    """:func:`gate` in the sandbox's child process (:mod:`~slipkb.service.engine.sandbox`):
    an edit's checks (rdflib, pySHACL, clingo: CPU-bound, about half a second for the paper's
    knowledge base) do not hold the service's GIL while it answers decisions and pushes, and
    a rule set or a file that would cost more than its budget (time, CPU, memory) is refused
    and the child replaced, so what it held goes with it.

    The child checks the candidate and keeps it in the disk cache
    (:mod:`~slipkb.service.engine.disk_cache`, the same folder: ``$SLIPKB_CACHE_DIR`` is
    inherited); this process then takes the snapshot from there (milliseconds) and compiles
    the tables it needs: the same rules over the same facts that the child grounded and
    solved within its budget, so bounded by it. Without a usable disk cache it loads the
    candidate again itself, which is slower but gives the same answer (and also ran within
    the budget in the child first). One child is started on first use and kept.
    """

    def __init__(
        self,
        *,
        strategies: Iterable[str] | None = None,
        limits: EngineLimits | None = None,
        reasoner: bool = False,
        sandbox: Sandbox | None = None,
    ) -> None:
        self._strategies = list(strategies) if strategies is not None else None
        self._limits = limits
        self._reasoner = reasoner
        self.sandbox = sandbox or Sandbox(warm=GATE_MODULES)

    def __call__(self, kb_dir: Path) -> GateResult:
        """Check ``kb_dir`` as :func:`gate` does (same result, same errors).

        Raises:
            KnowledgeBaseError: every problem found, or the check went over its budget.
        """
        problems, cases = self.sandbox.run(
            _gate_in_child, str(kb_dir), self._strategies, self._limits, self._reasoner,
            what="checking the knowledge base",
        )
        if problems:
            raise KnowledgeBaseError(problems)
        snapshot = load_snapshot(kb_dir, strategies=self._strategies, limits=self._limits)
        return GateResult(snapshot, tuple(CaseResult(c, p, m) for c, p, m in cases))

    def load(
        self, kb_dir: Path | None, questions: Sequence[Question], strategy: str | None
    ) -> Snapshot:
        """The knowledge base in ``kb_dir``, checked in the sandbox first (``POST
        /v1/kb/reload`` of a read-only service), with ``questions`` answered in ``strategy``.

        Raises:
            KnowledgeBaseError: every problem found, over its budget, or the files changed
                while they were checked (reload again).
        """
        problems, kb_hash = self.sandbox.run(
            _load_in_child, None if kb_dir is None else str(kb_dir), self._strategies,
            self._limits, list(questions), strategy, what="loading the knowledge base",
        )
        if problems:
            raise KnowledgeBaseError(problems)
        limits = self._limits or EngineLimits()
        if content_hash(kb_paths(kb_dir), limits.files) != kb_hash:
            raise KnowledgeBaseError([Problem(
                "gate", "the knowledge-base files changed while they were checked: nothing "
                "changed; reload again once they are written",
            )])
        snapshot = load_snapshot(kb_dir, strategies=self._strategies, limits=self._limits)
        snapshot.prepare(questions, strategy)
        return snapshot

    def close(self) -> None:
        self.sandbox.close()



def _gate_in_child(
    kb_dir: str, strategies: list[str] | None, limits: EngineLimits | None, reasoner: bool
) -> tuple[list[Problem], list[tuple[DecisionCase, bool, str]]]:
    # What crosses back is plain data: the problems, or each case with its result. Every
    # strategy the knowledge base declares is checked in the child, not only the one in force:
    # a later PUT /v1/strategy then takes it as checked (from the disk cache) instead of
    # grounding an edited strategy file in this process for the first time.
    try:
        result = gate(Path(kb_dir), strategies=strategies, limits=limits, reasoner=reasoner,
                      every_strategy=True)
    except KnowledgeBaseError as exc:
        return list(exc.problems), []
    except SlipkbError as exc:  # an unknown strategy: said as a problem, pickled as one
        return [Problem("gate", str(exc))], []
    return [], [(r.case, r.passed, r.message) for r in result.cases]


def _load_in_child(
    kb_dir: str | None,
    strategies: list[str] | None,
    limits: EngineLimits | None,
    questions: list[Question],
    strategy: str | None,
) -> tuple[list[Problem], str]:
    # Loading keeps the checked knowledge base in the disk cache for the parent to take;
    # the robots' questions are answered here too, so they ran within the budget first.
    try:
        snapshot = load_snapshot(
            None if kb_dir is None else Path(kb_dir), strategies=strategies, limits=limits,
            every_strategy=True,
        )
        snapshot.prepare(questions, strategy)
    except KnowledgeBaseError as exc:
        return list(exc.problems), ""
    except SlipkbError as exc:
        return [Problem("gate", str(exc))], ""
    return [], snapshot.kb_hash
