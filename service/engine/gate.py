"""The one gate a knowledge base passes before it goes live: ``slipkb validate`` and ``slipkb
test`` in one call.

Every way a knowledge base changes while robots run (an edit over HTTP, a rollback, a file
edited by hand under ``slipkb serve --watch``) goes through :func:`gate`: Turtle, SHACL, the
extraction, ASP syntax and safety, the structure and coverage of the strategies asked for
(:func:`~slipkb.service.engine.snapshot.load_snapshot`), the OWL check with HermiT when asked
for, and then the decision cases of ``rules/cases.toml``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from slipkb.ontology.errors import Problem
from slipkb.service.engine.cases import CASES_FILE, CaseResult, load_cases, run_cases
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
    results = run_cases(snapshot, load_cases(cases_file)) if cases_file.exists() else []
    return GateResult(snapshot, tuple(results))
