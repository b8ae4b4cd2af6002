"""The shared store's history as a git repository: ``slipkb kb export --store URL DIR``.

Each revision becomes one commit of ``main`` in ``DIR``, written by
:meth:`~slipkb.service.kb.revisions.GitRevisionStore.replay` with the revision's own author,
time, message and ``Slipkb-*`` trailers, so ``git -C DIR log`` reads the history as it reads
a served directory's, and each commit's id is the revision's :attr:`Revision.commit`. A
folder an earlier export made gets only the revisions it lacks; its newest commit must be the
store's revision of that number (the ids chain the whole history, so one check covers all).
"""

from __future__ import annotations

from pathlib import Path

from slipkb.service.kb.revisions import (
    GitRevisionStore,
    Revision,
    RevisionError,
    RevisionStore,
)
from slipkb.service.replicas.revision_store import PostgresRevisionStore

#: The replica name an export reads under (it writes nothing, so sends no news).
EXPORT_REPLICA = "export"


def export(url: str, root: Path) -> list[Revision]:
    """Mirror the revisions of the shared store at ``url`` into the git repository ``root``.

    Returns:
        The revisions added (none when ``root`` is up to date).

    Raises:
        StoreUnavailable: the server is not there or fails.
        RevisionError: the store has no revision, or ``root`` is not a mirror of it.
        StoreLocked: another export writes ``root``.
    """
    store = PostgresRevisionStore.open(url, EXPORT_REPLICA)
    try:
        return mirror(store, root)
    finally:
        store.close()


def mirror(store: RevisionStore, root: Path) -> list[Revision]:
    """Append to the git repository ``root`` the revisions of ``store`` it lacks (see the
    module); a new or empty folder gets the whole history."""
    newest = store.head().number
    target = GitRevisionStore.mirror(root)
    try:
        have = target.count()
        if have > newest:
            raise RevisionError(
                f"{target.root} holds {have} revisions but the store only {newest}: it mirrors "
                "another history; export into a new folder"
            )
        if have and target.get(have).commit != store.get(have).commit:
            raise RevisionError(
                f"revision {have} is commit {target.get(have).commit} in {target.root} but "
                f"{store.get(have).commit} in the store: it mirrors another history; export "
                "into a new folder"
            )
        return [target.replay(store.get(n), store.files(n)) for n in range(have + 1, newest + 1)]
    finally:
        target.close()
