"""Reading the history: what changed between two revisions, in files and in decisions.

Every revision passed the gate when it was made, so each loads again; an unchanged content
comes from the disk cache of checked knowledge bases (keyed by its hash) in milliseconds.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

from slipkb.service.engine.impact import decision_diff
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.engine.snapshot import Snapshot, load_snapshot
from slipkb.service.kb.revisions import RevisionStore, file_diff, kb_files


def snapshot_of(files: Mapping[str, bytes], limits: EngineLimits | None = None) -> Snapshot:
    """Load the knowledge base made of ``files`` (a revision's) from a scratch folder."""
    root = Path(tempfile.mkdtemp(prefix="slipkb-revision-"))
    try:
        for path, content in files.items():
            (root / path).parent.mkdir(parents=True, exist_ok=True)
            (root / path).write_bytes(content)
        for folder in ("ontology", "rules"):
            (root / folder).mkdir(exist_ok=True)
        return load_snapshot(root, limits=limits)
    finally:
        shutil.rmtree(root, ignore_errors=True)


def compare_files(
    before: Mapping[str, bytes],
    after: Mapping[str, bytes],
    strategy: str,
    limits: EngineLimits | None = None,
) -> dict[str, object]:
    """The file diff and the decision diff (under ``strategy``) from ``before`` to ``after``."""
    old, new = snapshot_of(before, limits), snapshot_of(after, limits)
    return {
        "files": file_diff(before, after),
        "decisions": decision_diff(old, new, strategy).to_json(),
        "kb_hash": {"from": old.kb_hash, "to": new.kb_hash},
    }


def compare_revisions(
    store: RevisionStore, a: int, b: int, strategy: str, limits: EngineLimits | None = None
) -> dict[str, object]:
    """:func:`compare_files` of two revisions (revision 0 is the empty knowledge base: only
    its file diff is given)."""
    after = store.files(b)
    if a == 0:
        return {"files": file_diff({}, after), "decisions": None}
    return {"from": a, "to": b, **compare_files(store.files(a), after, strategy, limits)}


def compare_dirs(
    a: Path, b: Path, strategy: str, limits: EngineLimits | None = None
) -> dict[str, object]:
    """:func:`compare_files` of two knowledge-base directories (``kb diff --kb A --kb B``)."""
    return {"from": str(a), "to": str(b),
            **compare_files(kb_files(a), kb_files(b), strategy, limits)}
