"""The history of a knowledge base: numbered revisions, stored as a git repository.

The knowledge-base directory is a git working tree: every accepted change is one commit on
``main``, so ``git -C DIR log --stat`` and ``git -C DIR diff HEAD~1`` read the history with the
ordinary tool. Revision ``n`` is the ``n``-th commit from the first (1, 2, 3, ... never reused,
history never rewritten); its commit message ends in trailers that name it
(``Slipkb-Revision``, ``Slipkb-Kb-Hash``, ``Slipkb-Author``).

:class:`RevisionStore` is the interface the rest of slipkb uses, so that several service
replicas can later share one history on a server; :class:`GitRevisionStore` is the embedded one
(dulwich, no git binary needed).

Durability. A commit is acknowledged only once the branch points at it; the working tree
follows. A journal (``.git/slipkb-pending.json``, written before any file of the working tree
is touched) names the commit being made and the files it changes, so after a ``kill -9`` at any
moment :meth:`GitRevisionStore.open` finishes a commit the branch already points at, or puts
back the files of one it does not: files and history always move together. It first removes
the lock files a killed writer leaves (dulwich's ``NAME.lock``), which would refuse every later
write of that object, the branch or the index. One process at a time may write a directory (an
exclusive ``flock`` held while the store is open).
"""

from __future__ import annotations

import contextlib
import difflib
import fcntl
import hashlib
import json
import os
import re
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Protocol

from dulwich.index import commit_tree
from dulwich.object_store import BaseObjectStore, MemoryObjectStore, iter_tree_contents
from dulwich.objects import Blob, Commit, ObjectID
from dulwich.refs import Ref
from dulwich.repo import Repo
from slipkb.ontology.errors import KnowledgeBaseError, Problem, SlipkbError
from slipkb.service.kb.files import DEFAULT_LIMITS, FileLimits, list_kb_files, read_kb_file
from slipkb.service.kb.paths import kb_paths

#: What a knowledge base's files may be called: ``ontology/NAME.ttl``, ``rules/NAME.lp``,
#: ``rules/SUB/NAME.lp`` and ``rules/NAME.toml`` (the decision cases).
FILE_PATTERN = (
    # The catalog (the OWL tools' map of the imports) is edited like the Turtle it maps: a new
    # imported ontology needs its entry, in the same change.
    r"^(?:ontology/[A-Za-z0-9_.-]+\.ttl|ontology/catalog-v001\.xml|rules/(?:[A-Za-z0-9_-]+/)?[A-Za-z0-9_.-]+\.lp"
    r"|rules/[A-Za-z0-9_.-]+\.toml)$"
)
_FILE = re.compile(FILE_PATTERN)
VALID_PATHS = (
    "ontology/NAME.ttl, ontology/catalog-v001.xml, rules/NAME.lp, rules/SUB/NAME.lp or "
    "rules/NAME.toml"
)
_BRANCH = Ref(b"refs/heads/main")
_JOURNAL = "slipkb-pending.json"
_LOCK = "slipkb.lock"
_FILES_KEPT = 4

#: New content by path; None deletes the file.
FileChanges = Mapping[str, bytes | None]


class RevisionError(SlipkbError):
    """A revision or file that does not exist, or a store that cannot be used (says why)."""


class BadPath(RevisionError):
    """A path that names no knowledge-base file, or a file a revision does not have."""


class StaleRevision(SlipkbError):
    """A change made against a revision that is no longer the newest (someone else won)."""

    def __init__(self, expected: int, head: int) -> None:
        self.expected, self.head = expected, head
        super().__init__(
            f"the change was made against revision {expected}, but the knowledge base is at "
            f"revision {head} now; read it again and redo the change"
        )


class StoreLocked(RevisionError):
    """Another process holds the directory."""


@dataclass(frozen=True)
class PendingRevision:
    """A commit prepared but not yet the branch's (see :meth:`GitRevisionStore.prepare`).

    ``files`` is the revision's whole content, for a store that writes it only at its commit
    point (the shared one); the git store has written its objects already and leaves it None.
    """

    revision: Revision
    commit: ObjectID
    parent: ObjectID | None
    files: Mapping[str, bytes] | None = None


@dataclass(frozen=True)
class Revision:
    """One accepted change: its number, content hash, when, who, why and which files."""

    number: int
    kb_hash: str
    time: str  # ISO 8601, UTC
    author: str
    message: str
    files: tuple[str, ...]  # the paths this revision changed (all of them for revision 1)
    commit: str  # the git commit id

    def to_json(self) -> dict[str, object]:
        return {
            "kb_revision": self.number,
            "kb_hash": self.kb_hash,
            "time": self.time,
            "author": self.author,
            "message": self.message,
            "files": list(self.files),
            "commit": self.commit,
        }


def check_path(path: str) -> str:
    """``path`` if it names a knowledge-base file; raises :class:`RevisionError` saying what
    is valid otherwise (absolute paths, ``..`` and other extensions are refused)."""
    if not _FILE.match(path) or any(part in ("", ".", "..") for part in path.split("/")):
        raise BadPath(f"{path!r} is not a knowledge-base file; valid: {VALID_PATHS}")
    return path


def kb_files(root: Path | None, limits: FileLimits = DEFAULT_LIMITS) -> dict[str, bytes]:
    """The knowledge-base files under ``root`` (those :func:`check_path` accepts), by path,
    read through :mod:`slipkb.service.kb.files` (regular files inside ``root``, bounded);
    ``root`` None: the knowledge base packaged with slipkb.

    Raises:
        KnowledgeBaseError: every file that is refused (a pipe, a link out, too large), or
            too many files.
    """
    if root is None:
        packaged = kb_paths(None)
        folders = [("ontology", packaged.ontology_dir), ("rules", packaged.rules_dir)]
    else:
        folders = [(name, root / name) for name in ("ontology", "rules")]
    out: dict[str, bytes] = {}
    problems: list[Problem] = []
    for name, folder in folders:

        def wanted(p: Path, name: str = name, folder: Path = folder) -> bool:
            return bool(_FILE.match(f"{name}/{p.relative_to(folder).as_posix()}"))

        for path in list_kb_files(folder, wanted, recursive=True, limits=limits):
            rel = f"{name}/{path.relative_to(folder).as_posix()}"
            try:
                out[rel] = read_kb_file(path, root if root is not None else folder, limits)
            except KnowledgeBaseError as exc:
                # Named as the API names files (ontology/x.ttl), not by the folder's path.
                problems.extend(
                    Problem(p.check, p.message, file=rel, line=p.line) for p in exc.problems
                )
    if problems:
        raise KnowledgeBaseError(problems)
    return out


class RevisionStore(Protocol):
    """Where the revisions of one knowledge base live."""

    def head(self) -> Revision: ...

    def get(self, number: int) -> Revision: ...

    def log(self, *, before: int | None = None, limit: int = 50) -> list[Revision]:
        """Revisions newest first, those below ``before`` when given."""
        ...

    def files(self, number: int) -> dict[str, bytes]:
        """Every file of a revision, by path."""
        ...

    def commit(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> Revision:
        """Make a revision of the newest one with ``changes`` (prepare, publish, finish).

        Raises:
            StaleRevision: the newest revision is not ``expect`` (nothing changed).
        """
        ...

    def prepare(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> PendingRevision:
        """A commit made ready (the slow part), to :meth:`publish` or :meth:`abandon`."""
        ...

    def publish(self, pending: PendingRevision) -> Revision:
        """The commit point: quick enough for the event loop."""
        ...

    def finish(self, pending: PendingRevision) -> None: ...

    def abandon(self, pending: PendingRevision) -> None: ...

    def working_changes(self) -> dict[str, bytes | None]:
        """Files of the served directory that differ from the newest revision (hand edits)."""
        ...

    def close(self) -> None: ...


def commit_at_once(
    store: RevisionStore, changes: FileChanges, *, expect: int, kb_hash: str, author: str,
    message: str,
) -> Revision:
    """:meth:`RevisionStore.commit` in the three steps every store has: prepare, publish,
    finish."""
    pending = store.prepare(changes, expect=expect, kb_hash=kb_hash, author=author,
                            message=message)
    revision = store.publish(pending)
    store.finish(pending)
    return revision


class GitRevisionStore:
    """The revisions of the knowledge base in ``root``, a git working tree (see the module).

    Open it with :meth:`open`; it holds the directory's lock until :meth:`close`.
    """

    def __init__(self, root: Path, repo: Repo, lock: int) -> None:
        self.root = root
        self._repo = repo
        self._lock = lock
        self._commits: list[ObjectID] = self._first_parent_chain()
        self._revisions: dict[int, Revision] = {}
        self._files: dict[ObjectID, dict[str, bytes]] = {}  # oldest first
        self._files_lock = threading.Lock()

    # --- opening -------------------------------------------------------------------------------

    @classmethod
    def read(cls, root: Path) -> GitRevisionStore:
        """The history of ``root`` for reading only (no lock, no repair: a service may hold
        the directory; ``slipkb kb log --kb DIR`` and friends read it beside the service).

        Raises:
            RevisionError: ``root`` has no slipkb history.
        """
        root = Path(root).resolve()
        if not (root / ".git").is_dir():
            raise RevisionError(
                f"{root} has no revision history (no .git folder): a directory gets one the "
                "first time `slipkb serve --kb DIR` serves it"
            )
        store = cls(root, Repo(str(root)), -1)
        if not store._commits:
            raise RevisionError(f"{root}/.git has no commit on main: not a slipkb history")
        return store

    @classmethod
    def open(
        cls, root: Path, *, kb_hash: str | None = None, author: str = "slipkb"
    ) -> GitRevisionStore:
        """Open (and lock) the history of ``root``; a directory without one gets one, its
        current files as revision 1 (``kb_hash`` is their content hash, required then).

        Raises:
            StoreLocked: another process has the directory open.
            RevisionError: ``root`` has no history and ``kb_hash`` was not given.
        """
        root = Path(root).resolve()
        git_dir = root / ".git"
        new = not git_dir.exists()
        if new:
            if kb_hash is None:
                raise RevisionError(f"{root} has no revision history yet")
            repo = Repo.init(str(root), default_branch=b"main")
        else:
            repo = Repo(str(root))
        lock = _lock(git_dir / _LOCK, root)
        try:
            _clear_stale_locks(root, git_dir)
            _recover(root, repo)
            store = cls(root, repo, lock)
            if new:
                files = kb_files(root)
                first = store._prepare(files, sorted(files), kb_hash or "", author,
                                       "revision 1: the knowledge base as found on disk", None)
                store.publish(first)
                store.finish(first)
            elif not store._commits:
                raise RevisionError(f"{root}/.git has no commit on main: not a slipkb history")
        except BaseException:
            os.close(lock)
            raise
        return store

    @classmethod
    def mirror(cls, root: Path) -> GitRevisionStore:
        """Open (and lock) ``root`` to mirror another store's history into (``slipkb kb
        export``): a missing or empty folder becomes a repository without commits, which
        :meth:`replay` then fills; one that mirrors already is opened as it is.

        Raises:
            StoreLocked: another process has the directory open.
            RevisionError: ``root`` holds files but no history (not a mirror).
        """
        root = Path(root).resolve()
        git_dir = root / ".git"
        if not git_dir.exists():
            if root.exists() and any(root.iterdir()):
                raise RevisionError(
                    f"{root} is neither empty nor a mirror (no .git folder): export into a new "
                    "folder, or one an earlier export made"
                )
            root.mkdir(parents=True, exist_ok=True)
            repo = Repo.init(str(root), default_branch=b"main")
        else:
            repo = Repo(str(root))
        lock = _lock(git_dir / _LOCK, root)
        try:
            _clear_stale_locks(root, git_dir)
            if _BRANCH in repo.refs:
                _recover(root, repo)
            else:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(os.path.join(repo.controldir(), _JOURNAL))
            return cls(root, repo, lock)
        except BaseException:
            os.close(lock)
            raise

    def replay(self, revision: Revision, files: Mapping[str, bytes]) -> Revision:
        """Append ``revision``, made by another store, as the next commit: ``files`` is its
        whole content; author, time, message and trailers are its own, so the commit is the
        one :func:`commit_id` names (``revision.commit``), and the mirror maps one to one.

        Raises:
            RevisionError: ``revision`` is not the next number, or its commit id is not the
                one these files, this parent and its fields make (not the same history).
        """
        number = len(self._commits) + 1
        if revision.number != number:
            raise RevisionError(
                f"{self.root} holds revisions 1 to {number - 1}: the next is {number}, "
                f"not {revision.number}"
            )
        for path in files:
            check_path(path)
        before = self.files(number - 1) if number > 1 else {}
        touched = sorted(p for p in before.keys() | files.keys() if before.get(p) != files.get(p))
        pending = self._prepare(
            files, touched, revision.kb_hash, revision.author, revision.message,
            self._commits[-1] if self._commits else None, when=epoch_seconds(revision.time),
        )
        if pending.commit.decode() != revision.commit:
            self.abandon(pending)
            raise RevisionError(
                f"revision {number} is commit {revision.commit} in the store, but its files "
                f"and fields make commit {pending.commit.decode()} here: {self.root} does not "
                "mirror that history"
            )
        self.publish(pending)
        self.finish(pending)
        return pending.revision

    def count(self) -> int:
        """How many revisions there are (the newest one's number; 0 in an empty mirror)."""
        return len(self._commits)

    def close(self) -> None:
        if self._lock >= 0:
            os.close(self._lock)  # releases the flock
            self._lock = -1
        self._repo.close()

    # --- reading -------------------------------------------------------------------------------

    def head(self) -> Revision:
        return self.get(len(self._commits))

    def get(self, number: int) -> Revision:
        if not 1 <= number <= len(self._commits):
            raise RevisionError(
                f"there is no revision {number}; revisions are 1 to {len(self._commits)}"
            )
        found = self._revisions.get(number)
        if found is None:
            found = self._revision(number)
            self._revisions[number] = found
        return found

    def log(self, *, before: int | None = None, limit: int = 50) -> list[Revision]:
        top = len(self._commits) if before is None else min(before - 1, len(self._commits))
        return [self.get(n) for n in range(top, max(top - limit, 0), -1)]

    def files(self, number: int) -> dict[str, bytes]:
        self.get(number)  # checks the number
        commit = self._commits[number - 1]
        with self._files_lock:  # routes read from threads while an edit writes
            found = self._files.get(commit)
        if found is None:
            # A revision never changes: the newest few are kept, since every edit reads the
            # newest one two or three times (each read inflates every blob).
            found = self._tree_files(commit)
            with self._files_lock:
                self._files[commit] = found
                while len(self._files) > _FILES_KEPT:
                    self._files.pop(next(iter(self._files)))
        return dict(found)

    def working_changes(self) -> dict[str, bytes | None]:
        """Files of the working tree that differ from the newest revision (edits by hand)."""
        head = self.files(len(self._commits))
        disk = kb_files(self.root)
        changed: dict[str, bytes | None] = {p: b for p, b in disk.items() if head.get(p) != b}
        changed.update({p: None for p in head if p not in disk})
        return changed

    # --- writing -------------------------------------------------------------------------------

    def commit(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> Revision:
        return commit_at_once(self, changes, expect=expect, kb_hash=kb_hash, author=author,
                              message=message)

    def prepare(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> PendingRevision:
        """Everything of a commit but its commit point (the slow part: objects, journal and
        working-tree files, each fsync'ed); :meth:`publish` or :meth:`abandon` it next.

        Raises:
            StaleRevision: the newest revision is not ``expect`` (nothing changed).
        """
        if self._lock < 0:
            raise RevisionError("this history was opened for reading only")
        head = len(self._commits)
        if expect != head:
            raise StaleRevision(expect, head)
        for path in changes:
            check_path(path)
        files = self.files(head)
        touched = sorted(p for p in changes if files.get(p) != changes[p])
        for path, content in changes.items():
            if content is None:
                files.pop(path, None)
            else:
                files[path] = content
        return self._prepare(files, touched, kb_hash, author, message, self._commits[-1])

    def publish(self, pending: PendingRevision) -> Revision:
        """The commit point: the branch moves to the prepared commit (one small file, about
        half a millisecond); from here the revision is acknowledged and survives any crash."""
        if not self._repo.refs.set_if_equals(_BRANCH, pending.parent, pending.commit):
            self.abandon(pending)
            raise RevisionError(
                "the history's branch moved under the service (a commit made by hand in the "
                "directory?); nothing changed; restart the service to serve the newest commit"
            )
        self._commits.append(pending.commit)
        self._revisions[pending.revision.number] = pending.revision
        return pending.revision

    def finish(self, pending: PendingRevision) -> None:
        """After :meth:`publish`: the index follows (``git status`` clean), the journal goes."""
        self._stage(list(pending.revision.files))
        os.unlink(os.path.join(self._repo.controldir(), _JOURNAL))

    def abandon(self, pending: PendingRevision) -> None:
        """Instead of :meth:`publish`: the working tree's files back to the newest revision."""
        _undo(self.root, self._repo, list(pending.revision.files))
        os.unlink(os.path.join(self._repo.controldir(), _JOURNAL))

    def _prepare(
        self,
        files: Mapping[str, bytes],
        touched: list[str],
        kb_hash: str,
        author: str,
        message: str,
        parent: ObjectID | None,
        when: int | None = None,
    ) -> PendingRevision:
        number = len(self._commits) + 1
        store = self._repo.object_store
        # Loose objects fsync'ed as they are written, so an acknowledged revision survives a
        # power cut, not only a killed process (set here, not in .git/config, where git would
        # warn about the old name dulwich reads).
        if hasattr(store, "fsync_object_files"):
            store.fsync_object_files = True
        commit = _commit(store, files, parent, number=number, kb_hash=kb_hash, author=author,
                         message=message, when=int(time.time()) if when is None else when)
        store.add_object(commit)
        # The journal first: from here a crash is repaired by _recover, one way or the other.
        _write_atomic(self._repo.controldir(), _JOURNAL, json.dumps(
            {"commit": commit.id.decode(), "files": touched}).encode())
        for path in touched:
            new = files.get(path)
            target = self.root / path
            if new is None:
                with contextlib.suppress(FileNotFoundError):
                    target.unlink()
            else:
                target.parent.mkdir(parents=True, exist_ok=True)
                _write_atomic(str(target.parent), target.name, new)
        revision = Revision(
            number=number, kb_hash=kb_hash, time=_iso(commit.commit_time),
            author=_author(author), message=message.strip() or f"revision {number}",
            files=tuple(touched), commit=commit.id.decode(),
        )
        return PendingRevision(revision, commit.id, parent)

    # --- helpers -------------------------------------------------------------------------------

    def _stage(self, paths: list[str]) -> None:
        # Keeps `git status` clean: the index follows the branch.
        self._repo.get_worktree().stage(paths)

    def _first_parent_chain(self) -> list[ObjectID]:
        try:
            sha = self._repo.refs[_BRANCH]
        except KeyError:
            return []
        chain: list[ObjectID] = []
        while True:
            chain.append(sha)
            commit = self._repo[sha]
            assert isinstance(commit, Commit)
            if not commit.parents:
                break
            sha = commit.parents[0]
        chain.reverse()
        return chain

    def _tree_files(self, commit_id: ObjectID) -> dict[str, bytes]:
        return _tree_files(self._repo, commit_id)

    def _revision(self, number: int) -> Revision:
        commit = self._repo[self._commits[number - 1]]
        assert isinstance(commit, Commit)
        text = commit.message.decode("utf-8", "replace")
        trailers = dict(re.findall(r"^(Slipkb-[A-Za-z-]+): (.*)$", text, re.MULTILINE))
        body = re.sub(r"\n*^Slipkb-[A-Za-z-]+: .*$", "", text, flags=re.MULTILINE).strip()
        if number == 1:
            touched = tuple(sorted(self._tree_files(commit.id)))
        else:
            before = self._tree_files(self._commits[number - 2])
            after = self._tree_files(commit.id)
            touched = tuple(sorted(p for p in before.keys() | after.keys()
                                   if before.get(p) != after.get(p)))
        when = _iso(commit.commit_time)
        return Revision(
            number=number,
            kb_hash=trailers.get("Slipkb-Kb-Hash", ""),
            time=when,
            author=trailers.get("Slipkb-Author", commit.author.decode("utf-8", "replace")),
            message=body,
            files=touched,
            commit=commit.id.decode(),
        )


def _tree_files(repo: Repo, commit_id: ObjectID) -> dict[str, bytes]:
    commit = repo[commit_id]
    assert isinstance(commit, Commit)
    out = {}
    for entry in iter_tree_contents(repo.object_store, commit.tree):
        assert entry.path is not None and entry.sha is not None
        blob = repo[entry.sha]
        assert isinstance(blob, Blob)
        out[entry.path.decode()] = blob.data
    return out


def _commit(
    store: BaseObjectStore,
    files: Mapping[str, bytes],
    parent: ObjectID | None,
    *,
    number: int,
    kb_hash: str,
    author: str,
    message: str,
    when: int,
) -> Commit:
    """The commit of revision ``number`` (its blobs and trees added to ``store``, the commit
    itself not): every field is fixed by the arguments, so the same revision is the same
    commit id wherever it is made."""
    blobs = []
    for path, content in sorted(files.items()):
        blob = Blob.from_string(content)
        store.add_object(blob)
        blobs.append((path.encode(), blob.id, 0o100644))
    commit = Commit()
    commit.tree = commit_tree(store, blobs)
    commit.parents = [parent] if parent is not None else []
    commit.author = commit.committer = _person(author)
    commit.author_time = commit.commit_time = when
    commit.author_timezone = commit.commit_timezone = 0
    commit.encoding = b"UTF-8"
    commit.message = _message(message, number, kb_hash, author)
    return commit


def commit_id(
    files: Mapping[str, bytes],
    parent: str | None,
    *,
    number: int,
    kb_hash: str,
    author: str,
    message: str,
    when: int,
) -> str:
    """The git commit id revision ``number`` has in a :class:`GitRevisionStore` that holds
    it (``parent`` is the previous revision's id; ``when`` seconds since the epoch): what a
    store without git gives as :attr:`Revision.commit`, so that its mirror
    (:meth:`GitRevisionStore.replay`) has the very same ids."""
    commit = _commit(MemoryObjectStore(), files,
                     ObjectID(parent.encode()) if parent is not None else None,
                     number=number, kb_hash=kb_hash, author=author, message=message, when=when)
    return commit.id.decode()


def _clear_stale_locks(root: Path, git_dir: Path) -> None:
    """Remove what a killed writer left half-made: dulwich's ``*.lock`` files and ours.

    dulwich writes a loose object, the branch and the index through ``NAME.lock`` (created
    exclusively, renamed over ``NAME`` when complete); after a ``kill -9`` in between, the lock
    stays and every later write of that object, of the branch or of the index fails with
    ``FileLocked``. Holding the directory's flock, nobody else of ours is writing, so any such
    lock is a dead writer's, and what it guarded never took effect (a rename is the commit
    point). Partly written files of :func:`_write_atomic` (``.NAME.slipkb-tmp``) go the same
    way.
    """
    stale = [git_dir / "index.lock", git_dir / "HEAD.lock", git_dir / "packed-refs.lock"]
    stale += git_dir.glob("objects/??/*.lock")
    stale += git_dir.glob("refs/**/*.lock")
    stale += git_dir.glob(".*.slipkb-tmp")
    for folder in ("ontology", "rules"):
        stale += (root / folder).glob("**/.*.slipkb-tmp")
    for path in stale:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _recover(root: Path, repo: Repo) -> None:
    """Finish or undo a commit a crash interrupted (see the module)."""
    journal = Path(repo.controldir()) / _JOURNAL
    if not journal.exists():
        return
    try:
        pending = json.loads(journal.read_text())
        touched = [check_path(p) for p in pending["files"]]
    except (ValueError, KeyError, TypeError, RevisionError):
        # The journal is written atomically, so this is not a crash of ours: say so.
        raise RevisionError(f"{journal} is not a slipkb journal; remove it by hand") from None
    _undo(root, repo, touched)
    repo.get_worktree().stage(touched)
    journal.unlink()


def _undo(root: Path, repo: Repo, touched: list[str]) -> None:
    """Make the ``touched`` files of the working tree those of the branch's commit (none yet:
    a mirror's first replay undone)."""
    files = _tree_files(repo, repo.refs[_BRANCH]) if _BRANCH in repo.refs else {}
    for path in touched:
        target = root / path
        if path in files:
            target.parent.mkdir(parents=True, exist_ok=True)
            _write_atomic(str(target.parent), target.name, files[path])
        else:
            with contextlib.suppress(FileNotFoundError):
                target.unlink()


def _lock(path: Path, root: Path) -> int:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
        os.close(fd)
        raise StoreLocked(
            f"the knowledge base {root} is in use by {holder}; stop that service or serve "
            "another directory (two services may not write one knowledge base)"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"slipkb service pid {os.getpid()}\n".encode(), 0)
    return fd


def _write_atomic(folder: str, name: str, content: bytes) -> None:
    """Write a file so that it is either the old or the new content, never half of it."""
    tmp = os.path.join(folder, f".{name}.slipkb-tmp")
    with open(tmp, "wb") as f:
        f.write(content)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, os.path.join(folder, name))
    dir_fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _person(author: str) -> bytes:
    name = re.sub(r"[<>\n]", "", author).strip() or "anonymous"
    return f"{name} <{name}@slipkb>".encode()


def _iso(seconds: int) -> str:
    return datetime.fromtimestamp(seconds, UTC).isoformat().replace("+00:00", "Z")


def iso_time(seconds: int) -> str:
    """``seconds`` since the epoch as a revision's time (ISO 8601, UTC, ``Z``)."""
    return _iso(seconds)


def epoch_seconds(iso: str) -> int:
    """A revision's time (:func:`iso_time`) as seconds since the epoch."""
    return int(datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp())


def new_revision(
    files: Mapping[str, bytes],
    touched: Sequence[str],
    parent: str | None,
    *,
    number: int,
    kb_hash: str,
    author: str,
    message: str,
    when: int,
) -> Revision:
    """Revision ``number`` as a :class:`GitRevisionStore` records it (author, message and
    time as it writes them, the commit id of :func:`commit_id`), for a store without git."""
    return Revision(
        number=number, kb_hash=kb_hash, time=_iso(when), author=_author(author),
        message=message.strip() or f"revision {number}", files=tuple(sorted(touched)),
        # Made of the author as recorded, as a mirror's replay of this revision makes it.
        commit=commit_id(files, parent, number=number, kb_hash=kb_hash,
                         author=_author(author), message=message, when=when),
    )


def _author(author: str) -> str:
    return re.sub(r"\s+", " ", author).strip() or "anonymous"


def _message(message: str, number: int, kb_hash: str, author: str) -> bytes:
    text = message.strip() or f"revision {number}"
    author = _author(author)
    return (f"{text}\n\nSlipkb-Revision: {number}\nSlipkb-Kb-Hash: {kb_hash}\n"
            f"Slipkb-Author: {author}\n").encode()


def iter_paths(files: Mapping[str, bytes]) -> Iterator[tuple[str, int, str]]:
    """(path, size, sha256) of each file, sorted by path: what ``GET /v1/kb`` lists."""
    for path in sorted(files):
        yield path, len(files[path]), hashlib.sha256(files[path]).hexdigest()


def file_diff(before: Mapping[str, bytes], after: Mapping[str, bytes]) -> list[dict[str, str]]:
    """Per changed file: its path, ``added``/``removed``/``modified`` and a unified diff."""
    out = []
    for path in sorted(before.keys() | after.keys()):
        old, new = before.get(path), after.get(path)
        if old == new:
            continue
        status = "added" if old is None else "removed" if new is None else "modified"
        lines = difflib.unified_diff(
            (old or b"").decode("utf-8", "replace").splitlines(keepends=True),
            (new or b"").decode("utf-8", "replace").splitlines(keepends=True),
            fromfile=f"a/{path}" if old is not None else "/dev/null",
            tofile=f"b/{path}" if new is not None else "/dev/null",
        )
        out.append({"path": path, "status": status, "diff": "".join(lines)})
    return out
