"""The revision store: numbered revisions in git, one writer, repaired after a crash."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from dulwich.objects import Blob
from kb_fixtures import copy_kb
from slipkb.service.kb.revisions import (
    GitRevisionStore,
    RevisionError,
    StaleRevision,
    StoreLocked,
    check_path,
    file_diff,
    kb_files,
)

GIT = shutil.which("git")


@pytest.fixture
def store(tmp_path: Path):
    s = GitRevisionStore.open(copy_kb(tmp_path), kb_hash="first")
    yield s
    s.close()


def git(root: Path, *args: str) -> str:
    if GIT is None:
        pytest.skip("git is not on PATH: the history is read with dulwich elsewhere")
    return subprocess.run([GIT, "-C", str(root), *args], check=True, capture_output=True,
                          text=True).stdout


def test_a_directory_without_history_gets_its_files_as_revision_1(store) -> None:
    head = store.head()
    assert head.number == 1 and head.kb_hash == "first"
    assert set(head.files) == set(kb_files(store.root))
    assert "ontology/care_o_bot3.ttl" in head.files and "rules/cases.toml" in head.files
    assert store.files(1) == kb_files(store.root)


def test_revisions_are_numbered_and_read_by_git(store) -> None:
    for n in range(2, 5):
        rev = store.commit({"rules/note.lp": f"% {n}\n".encode()}, expect=n - 1,
                           kb_hash=f"h{n}", author="ana lopez", message=f"note {n}")
        assert (rev.number, rev.author, rev.message, rev.files) == (
            n, "ana lopez", f"note {n}", ("rules/note.lp",))
    assert [r.number for r in store.log()] == [4, 3, 2, 1]
    assert [r.number for r in store.log(before=3, limit=1)] == [2]
    assert (store.root / "rules/note.lp").read_text() == "% 4\n"
    log = git(store.root, "log", "--format=%an|%s", "main")
    assert log.splitlines()[0] == "ana lopez|note 4"
    assert "Slipkb-Revision: 4" in git(store.root, "log", "-1", "--format=%B")
    assert git(store.root, "status", "--porcelain", "--untracked-files=no") == ""


def test_a_change_against_an_old_revision_is_refused_and_changes_nothing(store) -> None:
    store.commit({"rules/note.lp": b"% a\n"}, expect=1, kb_hash="a", author="a", message="a")
    before = kb_files(store.root)
    with pytest.raises(StaleRevision, match=r"against revision 1.*at revision 2"):
        store.commit({"rules/note.lp": b"% b\n"}, expect=1, kb_hash="b", author="b", message="b")
    assert kb_files(store.root) == before and store.head().number == 2


def test_deleting_a_file_and_reading_old_revisions(store) -> None:
    store.commit({"rules/cases.toml": None}, expect=1, kb_hash="x", author="a", message="rm")
    assert not (store.root / "rules/cases.toml").exists()
    assert "rules/cases.toml" in store.files(1) and "rules/cases.toml" not in store.files(2)
    diff = file_diff(store.files(1), store.files(2))
    assert [(d["path"], d["status"]) for d in diff] == [("rules/cases.toml", "removed")]
    with pytest.raises(RevisionError, match="no revision 3; revisions are 1 to 2"):
        store.get(3)


@pytest.mark.parametrize("path", [
    "../etc/passwd", "/etc/passwd", "ontology/../rules/x.lp", "ontology/x.txt", "rules/x.ttl",
    "other/x.ttl", "ontology/sub/x.ttl", "rules/a/b/x.lp", "ontology/", "", "rules/./x.lp",
    "ontology\\x.ttl", "rules/x.lp\x00.ttl", ".git/config", "rules/x.py",
])
def test_paths_outside_the_knowledge_base_are_refused(path: str) -> None:
    with pytest.raises(RevisionError, match="not a knowledge-base file; valid: ontology/NAME"):
        check_path(path)


def test_one_writer_per_directory_and_readers_beside_it(store) -> None:
    with pytest.raises(StoreLocked, match=r"in use by slipkb service pid \d+"):
        GitRevisionStore.open(store.root)
    reader = GitRevisionStore.read(store.root)
    try:
        assert reader.head() == store.head()
        with pytest.raises(RevisionError, match="reading only"):
            reader.commit({}, expect=1, kb_hash="", author="", message="")
    finally:
        reader.close()


def test_hand_edits_are_the_working_changes(store) -> None:
    assert store.working_changes() == {}
    (store.root / "rules/new.lp").write_text("% hi\n")
    (store.root / "rules/fixed.lp").unlink()
    assert store.working_changes() == {"rules/new.lp": b"% hi\n", "rules/fixed.lp": None}


class Crash(BaseException):
    """Stands for the process dying at this point (nothing after it runs)."""


def _crash(*_args: object, **_kwargs: object) -> None:
    raise Crash


def test_a_crash_before_the_commit_point_leaves_the_old_revision(
    store, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, before = store.root, kb_files(store.root)
    monkeypatch.setattr(store._repo.refs, "set_if_equals", _crash)
    with pytest.raises(Crash):
        store.commit({"rules/ranked.lp": b"% half\n", "rules/new.lp": b"% new\n"}, expect=1,
                     kb_hash="x", author="a", message="m")
    assert (root / "rules/new.lp").exists()  # the crash left the working tree half changed
    store.close()
    monkeypatch.undo()
    reopened = GitRevisionStore.open(root)
    try:
        assert reopened.head().number == 1 and kb_files(root) == before
    finally:
        reopened.close()


def test_a_crash_after_the_commit_point_finishes_the_revision(
    store, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = store.root
    monkeypatch.setattr(GitRevisionStore, "_stage", _crash)
    with pytest.raises(Crash):
        store.commit({"rules/new.lp": b"% new\n"}, expect=1, kb_hash="x", author="a",
                     message="m")
    store.close()
    monkeypatch.undo()
    reopened = GitRevisionStore.open(root)
    try:
        assert reopened.head().number == 2
        assert kb_files(root) == reopened.files(2)
        assert not (root / ".git" / "slipkb-pending.json").exists()
        assert git(root, "status", "--porcelain", "--untracked-files=no") == ""
    finally:
        reopened.close()


def test_a_crash_inside_dulwich_leaves_no_lock_that_refuses_later_writes(store) -> None:
    # dulwich writes through NAME.lock, renamed over NAME when complete; a SIGKILL in between
    # left the lock, and every later write of the same object (a client retrying the same
    # content), of the branch or of the index failed with FileLocked.
    root = store.root
    store.close()
    git_dir = root / ".git"
    blob = Blob.from_string(b"% retried\n").id.decode()
    stale = [
        git_dir / "objects" / blob[:2] / f"{blob[2:]}.lock",
        git_dir / "refs" / "heads" / "main.lock",
        git_dir / "index.lock",
        root / "rules" / ".new.lp.slipkb-tmp",
    ]
    for path in stale:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"half")
    reopened = GitRevisionStore.open(root)
    try:
        assert [p for p in stale if p.exists()] == []
        revision = reopened.commit({"rules/new.lp": b"% retried\n"}, expect=1, kb_hash="x",
                                   author="a", message="after a crash")
        assert revision.number == 2 and (root / "rules/new.lp").read_bytes() == b"% retried\n"
        assert reopened.working_changes() == {}
    finally:
        reopened.close()
