"""Live edits of the knowledge base: the gate, the impact, a numbered revision, the swap.

Every change (a file written or deleted over HTTP, a list of structured edits, a rollback, a
file edited by hand and picked up by ``--watch``) is one :class:`Edit`: a function that, given
a scratch copy of the newest revision, says which files change. :meth:`KbEditor.apply` runs
it, passes the result through :func:`~slipkb.service.engine.gate.gate` (what ``slipkb
validate`` and ``slipkb test`` check), works out the impact (decisions before and after, the
failing decision cases, the robots that get a new decision), and only then, unless it is a dry
run, commits the revision and swaps the new snapshot in for every robot. A change that fails
raises :class:`Rejected` with every problem located by the file's path in the knowledge base;
the live revision, its answers and every file stay exactly as they were.

Writes are serialized (one at a time) and each is made against a revision number (HTTP's
``If-Match``): of two editors on the same revision exactly one wins, the other gets
:class:`~slipkb.service.kb.revisions.StaleRevision`.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem, SlipkbError
from slipkb.ontology.events import RevisionEvent
from slipkb.ontology.model import Decision, KnowledgeBase
from slipkb.service.engine.gate import GateResult
from slipkb.service.engine.impact import Choice, DecisionDiff, choice, choice_json, decision_diff
from slipkb.service.engine.snapshot import Question, Snapshot
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.messages import DecisionMessages
from slipkb.service.fleet.robots import RobotState
from slipkb.service.kb.revisions import (
    BadPath,
    FileChanges,
    GitRevisionStore,
    Revision,
    RevisionStore,
    StaleRevision,
    check_path,
)

log = logging.getLogger(__name__)

#: Given a scratch copy of the newest revision, the files that change (None: deleted).
Edit = Callable[[Path], FileChanges]
#: Checks a knowledge-base directory as ``validate`` and ``test`` do.
Gate = Callable[[Path], GateResult]

DISK_AUTHOR = "disk"

#: A knowledge base's history, opened, and the snapshot of its newest revision (a served
#: directory's, :func:`open_history`, or a shared store's,
#: :func:`slipkb.service.replicas.history.open_shared_history`).
History = tuple[RevisionStore, Snapshot]


@dataclass(frozen=True)
class RobotChange:
    """A robot whose decision changes, and whether its worker gets a push for it."""

    robot: str
    before: Choice
    after: Choice
    pushed: bool
    worker_connected: bool

    def to_json(self) -> dict[str, object]:
        return {
            "robot": self.robot,
            "before": choice_json(self.before),
            "after": choice_json(self.after),
            "pushed": self.pushed,
            "worker_connected": self.worker_connected,
        }


@dataclass(frozen=True)
class Impact:
    """What a change changes (the same whether it is applied or a dry run)."""

    files: tuple[str, ...]
    decisions: DecisionDiff | None
    parameters: tuple[str, ...]  # detectors and controllers whose parameters change
    robots: tuple[RobotChange, ...]
    cases_passed: int
    cases_failed: tuple[Problem, ...]

    def to_json(self) -> dict[str, object]:
        return {
            "files": list(self.files),
            "decisions": self.decisions.to_json() if self.decisions is not None else None,
            "parameters": list(self.parameters),
            "robots": [r.to_json() for r in self.robots],
            "cases": {
                "passed": self.cases_passed,
                "failed": [_problem(p) for p in self.cases_failed],
            },
        }


@dataclass(frozen=True)
class Outcome:
    """The answer to a change: the revision live afterwards and what the change does."""

    applied: bool
    dry_run: bool
    revision: Revision  # the new revision, or the unchanged live one
    previous: Revision
    impact: Impact
    pushed: tuple[str, ...] = ()  # robots whose worker got a new decision

    def to_json(self) -> dict[str, object]:
        return {
            "applied": self.applied,
            "dry_run": self.dry_run,
            "kb_revision": self.revision.number,
            "kb_hash": self.revision.kb_hash,
            "previous": {"kb_revision": self.previous.number, "kb_hash": self.previous.kb_hash},
            "revision": self.revision.to_json(),
            "impact": self.impact.to_json(),
            "pushed": list(self.pushed),
        }


class Rejected(KnowledgeBaseError):
    """A change that cannot go live; ``impact`` when it got as far as being compared."""

    def __init__(self, problems: Sequence[Problem], impact: Impact | None = None) -> None:
        super().__init__(problems)
        self.impact = impact


@dataclass
class DiskState:
    """Hand edits in the directory that the gate refused (shown by ``GET /v1/kb``)."""

    files: tuple[str, ...] = ()
    problems: tuple[Problem, ...] = ()
    key: str = ""

    def to_json(self) -> dict[str, object]:
        if not self.files:
            return {"status": "clean", "files": [], "problems": []}
        return {
            "status": "rejected",
            "files": list(self.files),
            "problems": [_problem(p) for p in self.problems],
        }


@dataclass(frozen=True)
class _Candidate:
    changes: dict[str, bytes | None]
    snapshot: Snapshot
    impact: Impact


class KbEditor:
    """The one writer of a served knowledge base (see the module).

    Args:
        store: the revision history of the directory served.
        hub: the robots; it gets the new snapshot and announces the revision.
        gate: checks a candidate directory.
    """

    def __init__(self, store: RevisionStore, hub: Hub, gate: Gate) -> None:
        self.store = store
        self._hub = hub
        self._gate = gate
        self._lock = asyncio.Lock()
        self.disk = DiskState()

    def head(self) -> Revision:
        return self.store.head()

    async def apply(
        self,
        edit: Edit,
        *,
        expect: int | None,
        author: str,
        message: str,
        dry_run: bool = False,
    ) -> Outcome:
        """Check ``edit`` against the newest revision and, unless ``dry_run``, make it live.

        Args:
            expect: the revision the editor saw (None: whatever is newest, for hand edits).

        Raises:
            StaleRevision: ``expect`` is not the newest revision (nothing changed).
            Rejected: the change fails the gate (nothing changed).
            BadPath: a path that is no knowledge-base file, or a file that is not there.
            RevisionError: the history moved under the service (nothing changed).
        """
        # Shielded: a request cancelled half way (its client gone, a shutdown) cannot stop a
        # write between its prepared commit and its commit point; it finishes or undoes.
        return await asyncio.shield(self._apply(edit, expect, author, message, dry_run))

    async def _apply(
        self, edit: Edit, expect: int | None, author: str, message: str, dry_run: bool
    ) -> Outcome:
        async with self._lock:
            head = self.store.head()
            if expect is not None and expect != head.number:
                raise StaleRevision(expect, head.number)
            hub = self._hub
            robots = [(r.name, r.motion, r.task, r.sensors, r.decision, r.worker_connected)
                      for r in hub.robots()]
            old = hub.snapshot
            candidate = await asyncio.to_thread(
                self._candidate, edit, head, old, hub.strategy, hub.questions(), robots
            )
            if dry_run or not candidate.changes:
                return Outcome(False, dry_run, head, head, candidate.impact)
            # The slow part of the commit (objects, journal, files: fsyncs) off the event loop,
            # so that decisions are answered meanwhile; nothing is acknowledged yet.
            pending = await asyncio.to_thread(
                self.store.prepare, candidate.changes, expect=head.number,
                kb_hash=candidate.snapshot.kb_hash, author=author, message=message,
            )
            # Nothing awaits from here on: the robots are checked again (they may have moved
            # while the gate ran), and the commit point (the branch moves, half a millisecond)
            # and the swap for every robot happen in one step of the event loop.
            moved = _unanswered(candidate.snapshot, hub.strategy, hub.robots())
            if moved:
                await asyncio.to_thread(self.store.abandon, pending)
                raise Rejected(moved, candidate.impact)
            revision = self.store.publish(pending)
            pushed = hub.swap_snapshot(candidate.snapshot.at_revision(revision.number))
            outcome = Outcome(True, False, revision, head, candidate.impact, tuple(pushed))
            hub.announce("revision", RevisionEvent.model_validate(outcome.to_json()).payload())
            log.info("revision %d (%s) by %s: %s", revision.number, revision.kb_hash,
                     revision.author, revision.message)
            await asyncio.to_thread(self.store.finish, pending)
            return outcome

    async def pick_up_disk_edits(self) -> Outcome | None:
        """Take files edited by hand in the directory through the gate (``--watch``, reload).

        A refused edit is remembered in :attr:`disk` and logged once; it is not applied.
        """
        try:
            changes = await asyncio.to_thread(self.store.working_changes)
        except KnowledgeBaseError as exc:
            # A file that is not read (a pipe, a link out, too large) refuses the hand edit
            # it is part of, as the gate would: remembered, logged once, nothing applied.
            key = _key({p.file or "": p.message.encode() for p in exc.problems})
            if key != self.disk.key:
                log.warning("hand edit refused, not applied:\n%s", exc)
            files = tuple(sorted({p.file for p in exc.problems if p.file})) or ("?",)
            self.disk = DiskState(files, exc.problems, key)
            return None
        if not changes:
            self.disk = DiskState()
            return None
        key = _key(changes)
        if key == self.disk.key:
            return None  # refused already, and unchanged since
        names = ", ".join(sorted(changes))
        try:
            outcome = await self.apply(
                lambda _root: changes, expect=None, author=DISK_AUTHOR,
                message=f"edited on disk: {names}",
            )
            self.disk = DiskState()
            return outcome
        except Rejected as exc:
            self.disk = DiskState(tuple(sorted(changes)), exc.problems, key)
            log.warning("hand edit of %s refused, not applied:\n%s", names, exc)
            return None

    async def watch(self, seconds: float) -> None:
        """Pick up hand edits every ``seconds`` until cancelled (``slipkb serve --watch``)."""
        while True:
            await asyncio.sleep(seconds)
            try:
                await self.pick_up_disk_edits()
            except (SlipkbError, OSError):
                log.exception("could not pick up the hand edits")

    # --- off the event loop --------------------------------------------------------------------

    def _candidate(
        self,
        edit: Edit,
        head: Revision,
        old: object,
        strategy: str,
        questions: Sequence[Question],
        robots: list[tuple[str, str | None, str | None, tuple[str, ...] | None,
                           Decision | None, bool]],
    ) -> _Candidate:
        files = self.store.files(head.number)
        root = Path(tempfile.mkdtemp(prefix="slipkb-candidate-"))
        try:
            _write_tree(root, files)
            try:
                wanted = edit(root)
            except KnowledgeBaseError as exc:
                raise Rejected(exc.problems) from None
            for path, content in wanted.items():
                if content is None and check_path(path) not in files:
                    raise BadPath(f"there is no file {path} in revision {head.number}")
            changes = {check_path(p): c for p, c in wanted.items() if files.get(p) != c}
            _write_tree(root, changes)
            try:
                result = self._gate(root)
                result.snapshot.prepare(questions, strategy)
            except KnowledgeBaseError as exc:
                raise Rejected(_relative(exc.problems, root)) from None
            except SlipkbError as exc:  # the strategy in force is gone
                raise Rejected([Problem("strategy", str(exc))]) from None
        finally:
            shutil.rmtree(root, ignore_errors=True)
        new = result.snapshot
        failed = tuple(_relative(result.failed, root))
        problems = list(failed)
        changed_robots = []
        old_messages = DecisionMessages(old.kb) if isinstance(old, Snapshot) else None
        new_messages = DecisionMessages(new.kb)
        for name, motion, task, sensors, before, connected in robots:
            if motion is None or task is None:
                continue
            try:
                after = new.decide(motion, task, sensors, strategy)
            except SlipkbError as exc:
                problems.append(_robot_problem(name, motion, task, exc))
                continue
            pushed = old_messages is None or old_messages.key(before) != new_messages.key(after)
            if choice(before) != choice(after) or pushed:
                changed_robots.append(
                    RobotChange(name, choice(before), choice(after), pushed, connected))
        impact = Impact(
            files=tuple(sorted(changes)),
            decisions=(decision_diff(old, new, strategy, questions)
                       if isinstance(old, Snapshot) else None),
            parameters=_parameter_changes(old.kb, new.kb) if isinstance(old, Snapshot) else (),
            robots=tuple(changed_robots),
            cases_passed=sum(r.passed for r in result.cases),
            cases_failed=failed,
        )
        if problems:
            raise Rejected(problems, impact)
        return _Candidate(changes, new, impact)


def _unanswered(snapshot: Snapshot, strategy: str, robots: Sequence[RobotState]) -> list[Problem]:
    problems = []
    for r in robots:
        if r.motion is not None and r.task is not None:
            try:
                snapshot.decide(r.motion, r.task, r.sensors, strategy)
            except SlipkbError as exc:
                problems.append(_robot_problem(r.name, r.motion, r.task, exc))
    return problems


def _robot_problem(robot: str, motion: str, task: str, exc: SlipkbError) -> Problem:
    return Problem("robot", f"robot {robot} is in motion context {motion} and task context "
                   f"{task}, which this change leaves without a decision: {exc}")


def open_history(kb_dir: Path, gate: Gate) -> History:
    """Open the history of a served directory and the snapshot of its newest revision.

    A directory without a history gets one: its files, once they pass the gate, become
    revision 1. One with a history is first repaired if a crash interrupted a commit
    (:meth:`GitRevisionStore.open`), then serves its newest revision; files edited by hand
    since are the caller's to pick up (:meth:`KbEditor.pick_up_disk_edits`).

    Raises:
        KnowledgeBaseError: a new directory that fails the gate (every problem).
        StoreLocked: another service serves the directory.
    """
    root = Path(kb_dir).resolve()
    if not (root / ".git").exists():
        result = gate(root)
        for problem in result.failed:
            log.warning("%s", problem)
        store = GitRevisionStore.open(root, kb_hash=result.snapshot.kb_hash)
        return store, result.snapshot.at_revision(1)
    store = GitRevisionStore.open(root)
    try:
        head = store.head()
        scratch = Path(tempfile.mkdtemp(prefix="slipkb-revision-"))
        try:
            _write_tree(scratch, store.files(head.number))
            snapshot = gate(scratch).snapshot
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    except BaseException:
        store.close()
        raise
    return store, snapshot.at_revision(head.number)


def file_edit(changes: Mapping[str, bytes | None]) -> Edit:
    """An edit that writes (or, for None, deletes) whole files."""
    for path in changes:
        check_path(path)
    return lambda _root: changes


def rollback_edit(store: RevisionStore, target: int) -> Edit:
    """An edit that makes the files those of revision ``target`` (a new revision; the history
    is never rewritten)."""
    wanted = store.files(target)

    def edit(root: Path) -> FileChanges:
        current = store.files(store.head().number)
        changes: dict[str, bytes | None] = {p: b for p, b in wanted.items()
                                            if current.get(p) != b}
        changes.update({p: None for p in current if p not in wanted})
        return changes

    return edit


def _write_tree(root: Path, files: Mapping[str, bytes | None]) -> None:
    for path, content in files.items():
        target = root / path
        if content is None:
            target.unlink(missing_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
    for folder in ("ontology", "rules"):
        (root / folder).mkdir(exist_ok=True)


def _relative(problems: Sequence[Problem], root: Path) -> list[Problem]:
    """Problems located in the scratch copy, located in the knowledge base instead."""
    prefixes = [f"{root}/", f"{root.resolve()}/"]

    def strip(text: str | None) -> str | None:
        if text is None:
            return None
        for prefix in prefixes:
            text = text.replace(prefix, "")
        return text

    return [
        Problem(p.check, strip(p.message) or "", file=strip(p.file), line=p.line,
                subject=p.subject)
        for p in problems
    ]


def _parameter_changes(old: KnowledgeBase, new: KnowledgeBase) -> tuple[str, ...]:
    def parameters(kb: KnowledgeBase) -> dict[str, dict[str, object]]:
        return {**{d.name: dict(d.parameters) for d in kb.detectors},
                **{c.name: dict(c.parameters) for c in kb.controllers}}

    before, after = parameters(old), parameters(new)
    return tuple(sorted(n for n in before.keys() & after.keys() if before[n] != after[n]))


def _key(changes: Mapping[str, bytes | None]) -> str:
    digest = hashlib.sha256()
    for path in sorted(changes):
        digest.update(path.encode() + b"\0" + (changes[path] or b"\0deleted") + b"\0")
    return digest.hexdigest()


def _problem(p: Problem) -> dict[str, object]:
    return {"check": p.check, "message": p.message, "file": p.file, "line": p.line,
            "subject": p.subject, "location": p.location()}

