"""The knowledge base's revisions in the shared PostgreSQL store (schema part ``revisions``).

The same :class:`~slipkb.service.kb.revisions.RevisionStore` as the embedded git history, on
three tables:

* ``slipkb_revisions``: one row per revision (number, content hash, time, author, message,
  the paths it changed, its commit id, the replica that made it); ``number`` is the primary
  key and ``parent`` (always ``number - 1``) references the row before, so the numbers are 1,
  2, 3, ... with no gap, and a number once taken is never taken again (nothing deletes);
* ``slipkb_blobs``: file contents by their sha256, each stored once (a revision that changes
  one file writes one blob);
* ``slipkb_revision_files``: every revision's whole tree, ``path -> blob``.

Compare-and-set. :meth:`PostgresRevisionStore.publish` is the commit point: one transaction
inserts the row ``expected + 1``; when another replica took that number first, the primary
key refuses it and nothing of this change is kept: :class:`StaleRevision` (HTTP's 412, as with
one process). In the same transaction it queues the news ``revision`` (:func:`notify`), which
PostgreSQL delivers to the other replicas on commit only.

Commit ids. :attr:`Revision.commit` is the git commit id the revision has in a mirror
(:func:`~slipkb.service.kb.revisions.commit_id`: its files, its parent's id, its author, time
and message make it), so ``slipkb kb export`` writes exactly these commits and a revision is
found in the mirror by the id the service gives (``git -C DIR show COMMIT``).

What this replica has read is kept: revisions never change, so the newest one's files serve
reads while the server is gone. :meth:`head` is the newest revision this replica knows of;
:meth:`refresh` (on the news, or after losing a race) reads the ones made elsewhere.
"""

from __future__ import annotations

import hashlib
import time
from typing import Any

import psycopg
from dulwich.objects import ObjectID
from psycopg import errors as pg_errors
from slipkb.service.kb.revisions import (
    FileChanges,
    PendingRevision,
    Revision,
    RevisionError,
    StaleRevision,
    check_path,
    commit_at_once,
    epoch_seconds,
    iso_time,
    new_revision,
)
from slipkb.service.replicas.database import (
    Link,
    ensure_schema,
    notify,
    redacted,
    unavailable,
)

#: The schema part of this store (see :func:`ensure_schema`): its numbered steps.
PART = "revisions"
STEPS = (
    """
    CREATE TABLE slipkb_revisions (
        number integer PRIMARY KEY CHECK (number >= 1),
        parent integer REFERENCES slipkb_revisions (number),
        kb_hash text NOT NULL,
        created timestamptz NOT NULL,
        author text NOT NULL,
        message text NOT NULL,
        changed text[] NOT NULL,
        commit_id text NOT NULL UNIQUE,
        replica text NOT NULL,
        CHECK ((number = 1 AND parent IS NULL) OR parent = number - 1)
    );
    CREATE TABLE slipkb_blobs (
        sha256 text PRIMARY KEY,
        content bytea NOT NULL
    );
    CREATE TABLE slipkb_revision_files (
        revision integer NOT NULL REFERENCES slipkb_revisions (number),
        path text NOT NULL,
        blob text NOT NULL REFERENCES slipkb_blobs (sha256),
        PRIMARY KEY (revision, path)
    );
    """,
)
#: Whole trees kept in memory besides the newest one (an edit reads the newest two or three
#: times; ``kb show`` and ``kb diff`` read two).
_FILES_KEPT = 4
_COLUMNS = ("number, kb_hash, extract(epoch FROM created)::bigint, author, message, changed, "
            "commit_id")


class PostgresRevisionStore:
    """The revisions of the knowledge base in the shared store at ``url`` (see the module).

    Open it with :meth:`open`. Safe to use from several threads (the routes read while an edit
    writes): one connection, used by one thread at a time.
    """

    def __init__(self, url: str, replica: str) -> None:
        self.url = url
        self.replica = replica
        self._link = Link(url)
        self._lock = self._link.lock
        self._revisions: dict[int, Revision] = {}
        self._head = 0
        self._files: dict[int, dict[str, bytes]] = {}  # oldest first, and the newest

    @classmethod
    def open(cls, url: str, replica: str) -> PostgresRevisionStore:
        """Connect, create or upgrade the ``revisions`` tables, and read which is the newest
        revision (an empty database has none: :meth:`commit` with ``expect=0`` makes the
        first).

        Raises:
            StoreUnavailable: the server is not there or fails.
        """
        store = cls(url, replica)
        try:
            with store._lock:
                ensure_schema(store._link.fresh(), PART, STEPS)
            store.refresh()
        except BaseException as exc:
            store.close()
            if isinstance(exc, psycopg.Error):
                raise unavailable(url, exc) from exc
            raise
        return store

    def close(self) -> None:
        with self._lock:
            self._link.drop()

    # --- reading -------------------------------------------------------------------------------

    def count(self) -> int:
        """The newest revision's number this replica knows of (0: the store has none yet)."""
        return self._head

    def head(self) -> Revision:
        if self._head == 0:
            raise RevisionError(
                f"the shared store {self._where()} has no revision yet: the first replica to "
                "start imports the knowledge base as revision 1"
            )
        return self.get(self._head)

    def get(self, number: int) -> Revision:
        found = self._revisions.get(number)
        if found is not None:
            return found
        if number > self._head:
            self.refresh()  # made by another replica since this one last looked
        found = self._revisions.get(number)
        if found is None:
            raise RevisionError(
                f"there is no revision {number}; revisions are 1 to {self._head}"
                if self._head else f"there is no revision {number}; there is none yet"
            )
        return found

    def log(self, *, before: int | None = None, limit: int = 50) -> list[Revision]:
        top = self._head if before is None else min(before - 1, self._head)
        return [self.get(n) for n in range(top, max(top - limit, 0), -1)]

    def files(self, number: int) -> dict[str, bytes]:
        self.get(number)  # checks the number
        with self._lock:
            found = self._files.get(number)
            if found is None:
                rows = self._link.query(lambda c: c.execute(
                    "SELECT f.path, b.content FROM slipkb_revision_files f "
                    "JOIN slipkb_blobs b ON b.sha256 = f.blob WHERE f.revision = %s",
                    (number,),
                ).fetchall())
                found = {str(path): bytes(content) for path, content in rows}
                self._files[number] = found
                self._trim()
            return dict(found)

    def refresh(self) -> list[Revision]:
        """Read the revisions committed since this replica last looked (by any replica),
        oldest first; :meth:`head` is the newest of them afterwards.

        Raises:
            StoreUnavailable: the server is not there or fails.
        """
        with self._lock:
            rows = self._link.query(lambda c: c.execute(
                f"SELECT {_COLUMNS} FROM slipkb_revisions WHERE number > %s ORDER BY number",
                (self._head,),
            ).fetchall())
            found = [_revision(row) for row in rows]
            for revision in found:
                self._revisions[revision.number] = revision
            if found:
                self._head = found[-1].number
            return found

    def working_changes(self) -> dict[str, bytes | None]:
        """Nothing: a shared history has no working tree to edit by hand."""
        return {}

    # --- writing -------------------------------------------------------------------------------

    def commit(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> Revision:
        return commit_at_once(self, changes, expect=expect, kb_hash=kb_hash, author=author,
                              message=message)

    def prepare(
        self, changes: FileChanges, *, expect: int, kb_hash: str, author: str, message: str
    ) -> PendingRevision:
        """The revision made ready in memory (its files, its commit id); nothing is written
        until :meth:`publish`. ``expect=0`` on an empty store prepares revision 1.

        Raises:
            StaleRevision: the newest revision this replica knows of is not ``expect``.
            BadPath: a path that names no knowledge-base file.
        """
        head = self._head
        if expect != head:
            raise StaleRevision(expect, head)
        for path in changes:
            check_path(path)
        files = self.files(head) if head else {}
        parent = self.get(head).commit if head else None
        touched = sorted(p for p in changes if files.get(p) != changes[p])
        for path, content in changes.items():
            if content is None:
                files.pop(path, None)
            else:
                files[path] = content
        if head == 0:
            touched = sorted(files)  # revision 1 changes every file it has
        revision = new_revision(files, touched, parent, number=head + 1, kb_hash=kb_hash,
                                author=author, message=message, when=int(time.time()))
        return PendingRevision(
            revision, _oid(revision.commit), _oid(parent) if parent else None, files
        )

    def publish(self, pending: PendingRevision) -> Revision:
        """The commit point: one transaction takes the revision's number (the primary key is
        the compare-and-set), writes its new blobs and its tree, and queues the news.

        Raises:
            StaleRevision: another replica made that revision first (nothing was kept).
            StoreUnavailable: the server is not there or fails (nothing was kept).
        """
        revision, files = pending.revision, pending.files
        if files is None:
            raise RevisionError("this pending revision was not prepared by a shared store")
        number = revision.number
        touched = [p for p in revision.files if p in files]
        with self._lock:
            c = self._link.begin()
            try:
                # Queued first, delivered by PostgreSQL at the commit only: a loser's news
                # goes with the rest of its transaction.
                notify(c, self.replica, "revision", number=number)
                c.execute(
                    "INSERT INTO slipkb_revisions (number, parent, kb_hash, created, author, "
                    "message, changed, commit_id, replica) "
                    "VALUES (%s, %s, %s, to_timestamp(%s), %s, %s, %s, %s, %s)",
                    (number, number - 1 if number > 1 else None, revision.kb_hash,
                     epoch_seconds(revision.time), revision.author, revision.message,
                     list(revision.files), revision.commit, self.replica),
                )
                blobs = {_sha(files[p]): files[p] for p in touched}
                with c.cursor() as cur:
                    cur.executemany(
                        "INSERT INTO slipkb_blobs (sha256, content) VALUES (%s, %s) "
                        "ON CONFLICT (sha256) DO NOTHING",
                        sorted(blobs.items()),
                    )
                if number > 1:
                    # The files it leaves as they were: the parent's rows, on the server.
                    c.execute(
                        "INSERT INTO slipkb_revision_files (revision, path, blob) "
                        "SELECT %s, path, blob FROM slipkb_revision_files "
                        "WHERE revision = %s AND NOT (path = ANY(%s))",
                        (number, number - 1, list(revision.files)),
                    )
                with c.cursor() as cur:
                    cur.executemany(
                        "INSERT INTO slipkb_revision_files (revision, path, blob) "
                        "VALUES (%s, %s, %s)",
                        [(number, p, _sha(files[p])) for p in touched],
                    )
                c.execute("COMMIT")
            except (pg_errors.UniqueViolation, pg_errors.ForeignKeyViolation,
                    pg_errors.CheckViolation):
                # The number was taken by another replica (or the one before it is not there
                # yet): that replica won; learn what it made.
                self._link.abandon(c)
                self.refresh()
                raise StaleRevision(number - 1, self._head) from None
            except BaseException as exc:
                self._link.abandon(c)
                if isinstance(exc, psycopg.Error):
                    raise unavailable(self.url, exc) from exc
                raise
            self._revisions[number] = revision
            self._head = max(self._head, number)
            self._files[number] = dict(files)
            self._trim()
        return revision

    def finish(self, pending: PendingRevision) -> None:
        """Nothing left to do: the commit point wrote everything."""

    def abandon(self, pending: PendingRevision) -> None:
        """Nothing to undo: nothing was written before the commit point."""

    # --- helpers -------------------------------------------------------------------------------

    def _trim(self) -> None:
        # The newest revision's files stay: they serve reads while the server is gone.
        while len(self._files) > _FILES_KEPT + 1:
            oldest = next(n for n in self._files if n != self._head)
            self._files.pop(oldest)

    def _where(self) -> str:
        return redacted(self.url)


def _revision(row: tuple[Any, ...]) -> Revision:
    number, kb_hash, seconds, author, message, changed, commit = row
    return Revision(number=number, kb_hash=kb_hash, time=iso_time(int(seconds)), author=author,
                    message=message, files=tuple(changed), commit=commit)


def _sha(content: bytes) -> str:
    return hashlib.sha256(content).hexdigest()


def _oid(commit: str) -> ObjectID:
    return ObjectID(commit.encode())
