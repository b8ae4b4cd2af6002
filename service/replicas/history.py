"""A replica's knowledge base: the shared store's newest revision, imported first if none.

:func:`open_shared_history` is :func:`~slipkb.service.editing.editor.open_history` for
replicas: the same ``(store, snapshot)``. The first replica to start on an empty database
imports the knowledge base it is given (``--kb DIR``, or the packaged one) as revision 1 once
it passes the gate; replicas starting at the same moment race for revision 1 as two editors
race for any revision (the primary key decides), and the losers serve the winner's.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

from slipkb.service.editing.editor import Gate, History
from slipkb.service.editing.history import snapshot_of
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.kb.revisions import StaleRevision, kb_files
from slipkb.service.replicas.revision_store import PostgresRevisionStore

log = logging.getLogger(__name__)

#: Who made revision 1 of a shared store (as ``open_history`` names its first revision's).
IMPORT_AUTHOR = "slipkb"


def open_shared_history(
    url: str,
    replica: str,
    kb_dir: Path | None,
    gate: Gate,
    *,
    limits: EngineLimits | None = None,
) -> History:
    """Open the revisions in the shared store at ``url`` and the snapshot of the newest one.

    Args:
        url: the PostgreSQL database (``postgresql://...``).
        replica: this replica's name (the news it sends say who sent them).
        kb_dir: what an empty store imports as revision 1; None: the packaged knowledge base.
            A store that has revisions serves its newest one and ignores ``kb_dir``.
        gate: checks the knowledge base before it is imported.
        limits: the engine's budgets for loading the newest revision.

    Raises:
        StoreUnavailable: the server is not there or fails.
        KnowledgeBaseError: the knowledge base to import fails the gate (every problem).
    """
    store = PostgresRevisionStore.open(url, replica)
    try:
        if store.count() == 0:
            imported = _import(store, kb_dir, gate)
            if imported is not None:
                return imported
        head = store.head()
        snapshot = snapshot_of(store.files(head.number), limits)
        if head.number == 1 and kb_dir is not None and store.files(1) != kb_files(kb_dir):
            log.warning("the shared store has a knowledge base already (another replica's): "
                        "%s is not imported; serving revision %d", kb_dir, head.number)
        return store, snapshot.at_revision(head.number)
    except BaseException:
        store.close()
        raise


def _import(store: PostgresRevisionStore, kb_dir: Path | None, gate: Gate) -> History | None:
    """Revision 1 made of ``kb_dir``'s files, or None when another replica made it first."""
    files = kb_files(kb_dir)
    if kb_dir is not None:
        result = gate(Path(kb_dir))  # problems located in the user's folder
    else:
        # The packaged one is two package folders: the gate reads a copy laid out as one.
        scratch = Path(tempfile.mkdtemp(prefix="slipkb-import-"))
        try:
            _write(scratch, files)
            result = gate(scratch)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    for problem in result.failed:
        log.warning("%s", problem)
    where = "the packaged knowledge base" if kb_dir is None else str(Path(kb_dir).resolve())
    try:
        store.commit(files, expect=0, kb_hash=result.snapshot.kb_hash, author=IMPORT_AUTHOR,
                     message=f"revision 1: the knowledge base imported from {where}")
    except StaleRevision:
        log.info("another replica imported the knowledge base first: serving its revision")
        return None
    return store, result.snapshot.at_revision(1)


def _write(root: Path, files: dict[str, bytes]) -> None:
    for path, content in files.items():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_bytes(content)
    for folder in ("ontology", "rules"):
        (root / folder).mkdir(exist_ok=True)
