"""Knowledge-base revisions behind one interface: in git (one process) and in PostgreSQL
(replicas), the same behaviour; then what only a shared store has: races between replicas,
the first import, the news, and the export to git."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from cli_runner import slipkb
from kb_fixtures import copy_kb
from postgres import cluster, fresh_database, postgres_server, postgres_url  # noqa: F401
from slipkb.service.engine.gate import gate
from slipkb.service.kb.revisions import (
    BadPath,
    GitRevisionStore,
    RevisionError,
    RevisionStore,
    StaleRevision,
    kb_files,
)
from slipkb.service.replicas.database import CHANNEL, StoreUnavailable
from slipkb.service.replicas.export import export
from slipkb.service.replicas.history import open_shared_history
from slipkb.service.replicas.revision_store import PostgresRevisionStore

GIT = shutil.which("git")


def shared_store(url: str, kb: Path, replica: str = "a") -> PostgresRevisionStore:
    """A shared store whose revision 1 is ``kb``'s files (as a first import makes it)."""
    store = PostgresRevisionStore.open(url, replica)
    store.commit(kb_files(kb), expect=0, kb_hash="first", author="slipkb",
                 message="revision 1: the knowledge base as found on disk")
    return store


@pytest.fixture
def db(request: pytest.FixtureRequest) -> str:
    """A fresh, empty PostgreSQL database (``postgres_url``, under a name no import shadows)."""
    return str(request.getfixturevalue("postgres_url"))


@pytest.fixture
def kb(tmp_path: Path) -> Path:
    """The knowledge base revision 1 is made of."""
    return copy_kb(tmp_path)


@pytest.fixture(params=["embedded", "postgresql"])
def store(request: pytest.FixtureRequest, kb: Path) -> Iterator[RevisionStore]:
    made: RevisionStore
    if request.param == "embedded":
        made = GitRevisionStore.open(kb, kb_hash="first")
    else:
        made = shared_store(request.getfixturevalue("postgres_url"), kb)
    yield made
    made.close()


# --- both stores ---------------------------------------------------------------------------


def test_revision_1_is_every_file_of_the_knowledge_base(store, kb: Path) -> None:
    head = store.head()
    assert head.number == 1 and head.kb_hash == "first"
    assert store.files(1) == kb_files(kb)
    assert head.files == tuple(sorted(kb_files(kb)))
    assert len(head.commit) == 40 and int(head.commit, 16) >= 0


def test_revisions_are_numbered_and_read_back_as_written(store, kb: Path) -> None:
    made = []
    for n in range(2, 5):
        made.append(store.commit({"rules/note.lp": f"% {n}\n".encode()}, expect=n - 1,
                                 kb_hash=f"h{n}", author="ana  lopez", message=f" note {n}\n"))
    assert [(r.number, r.kb_hash, r.author, r.message, r.files) for r in made] == [
        (n, f"h{n}", "ana lopez", f"note {n}", ("rules/note.lp",)) for n in range(2, 5)]
    assert [store.get(n) for n in range(2, 5)] == made
    assert [r.number for r in store.log()] == [4, 3, 2, 1]
    assert [r.number for r in store.log(before=3, limit=1)] == [2]
    assert store.head() == made[-1]
    assert store.files(4)["rules/note.lp"] == b"% 4\n" and "rules/note.lp" not in store.files(1)
    assert store.files(4) == {**kb_files(kb), "rules/note.lp": b"% 4\n"}
    assert len({r.commit for r in store.log()}) == 4  # one id per revision
    assert all(r.time.endswith("Z") and r.time[:4].isdigit() for r in made)


def test_a_change_against_an_old_revision_is_refused_and_changes_nothing(store) -> None:
    store.commit({"rules/note.lp": b"% a\n"}, expect=1, kb_hash="a", author="a", message="a")
    with pytest.raises(StaleRevision, match=r"against revision 1.*at revision 2") as caught:
        store.commit({"rules/note.lp": b"% b\n"}, expect=1, kb_hash="b", author="b",
                     message="b")
    assert (caught.value.expected, caught.value.head) == (1, 2)
    assert store.head().number == 2 and store.files(2)["rules/note.lp"] == b"% a\n"
    with pytest.raises(RevisionError, match="no revision 3; revisions are 1 to 2"):
        store.get(3)


def test_a_deleted_file_is_gone_from_the_new_revision_only(store) -> None:
    rev = store.commit({"rules/cases.toml": None, "rules/absent.lp": None}, expect=1,
                       kb_hash="x", author="a", message="rm")
    assert rev.files == ("rules/cases.toml",)  # deleting what is not there changes nothing
    assert "rules/cases.toml" in store.files(1) and "rules/cases.toml" not in store.files(2)
    assert store.get(2).files == ("rules/cases.toml",)


@pytest.mark.parametrize("path", ["../etc/passwd", "/etc/passwd", "ontology/x.py",
                                  "rules/a/b/c.lp", "ontology/../rules/x.lp"])
def test_paths_outside_the_knowledge_base_are_refused(store, path: str) -> None:
    with pytest.raises(BadPath, match=r"is not a knowledge-base file; valid: ontology/NAME\.ttl"):
        store.commit({path: b"x"}, expect=1, kb_hash="x", author="a", message="m")
    assert store.head().number == 1


# --- PostgreSQL only -----------------------------------------------------------------------


def test_of_two_replicas_editing_the_same_revision_exactly_one_wins(
    tmp_path: Path, db: str
) -> None:
    a = shared_store(db, copy_kb(tmp_path), "a")
    b = PostgresRevisionStore.open(db, "b")
    try:
        first = a.prepare({"rules/note.lp": b"% from a\n"}, expect=1, kb_hash="ha",
                          author="ana", message="a's")
        second = b.prepare({"rules/note.lp": b"% from b\n", "rules/b.lp": b"% b only\n"},
                           expect=1, kb_hash="hb", author="bo", message="b's")
        assert a.publish(first).number == 2
        with pytest.raises(StaleRevision) as caught:
            b.publish(second)
        assert (caught.value.expected, caught.value.head) == (1, 2)
        # The loser learnt of the winner's revision, and nothing of its own was kept.
        assert b.head() == a.head() and b.head().author == "ana"
        assert b.files(2) == a.files(2) and b.files(2)["rules/note.lp"] == b"% from a\n"
        assert "rules/b.lp" not in b.files(2)
        with psycopg.connect(db) as conn:
            assert conn.execute("SELECT count(*) FROM slipkb_revisions").fetchone() == (2,)
            blobs = [bytes(r[0]) for r in conn.execute("SELECT content FROM slipkb_blobs")]
        assert b"% b only\n" not in blobs and b"% from b\n" not in blobs
    finally:
        a.close()
        b.close()


def test_many_replicas_racing_for_one_revision_make_exactly_one(
    tmp_path: Path, db: str
) -> None:
    shared_store(db, copy_kb(tmp_path)).close()
    stores = [PostgresRevisionStore.open(db, f"r{i}") for i in range(6)]
    start = threading.Barrier(len(stores))
    won: list[str] = []
    lost: list[int] = []

    def edit(store: PostgresRevisionStore) -> None:
        start.wait()
        try:
            store.commit({"rules/note.lp": store.replica.encode()}, expect=1, kb_hash="h",
                         author=store.replica, message="race")
            won.append(store.replica)
        except StaleRevision as exc:
            lost.append(exc.head)

    threads = [threading.Thread(target=edit, args=(s,)) for s in stores]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert len(won) == 1 and lost == [2] * (len(stores) - 1)
        for s in stores:
            s.refresh()
            assert s.head().number == 2 and s.head().author == won[0]
            assert s.files(2)["rules/note.lp"] == won[0].encode()
    finally:
        for s in stores:
            s.close()


def test_replicas_starting_on_an_empty_store_import_the_knowledge_base_once(
    tmp_path: Path, db: str
) -> None:
    kb = copy_kb(tmp_path)
    both = threading.Barrier(2)

    def gated(folder: Path):  # the real gate, then both replicas commit at the same moment
        result = gate(folder)
        both.wait(timeout=120)
        return result

    opened: dict[str, tuple[RevisionStore, object]] = {}
    errors: list[BaseException] = []

    def start(replica: str) -> None:
        try:
            opened[replica] = open_shared_history(db, replica, kb, gated)
        except BaseException as exc:  # reported below, with its traceback
            errors.append(exc)

    threads = [threading.Thread(target=start, args=(r,)) for r in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    try:
        (sa, snap_a), (sb, snap_b) = opened["a"], opened["b"]
        assert sa.head() == sb.head() and sa.head().number == 1
        assert sa.files(1) == kb_files(kb)
        assert snap_a.kb_hash == snap_b.kb_hash == sa.head().kb_hash  # type: ignore[attr-defined]
        with psycopg.connect(db) as conn:
            assert conn.execute("SELECT number, replica FROM slipkb_revisions").fetchall() in (
                [(1, "a")], [(1, "b")])
    finally:
        for s, _ in opened.values():
            s.close()
    # A store that has revisions serves its newest, whatever folder the replica is given.
    store, snapshot = open_shared_history(db, "c", None, gate)
    try:
        assert store.head().number == 1 and snapshot.kb_hash == store.head().kb_hash
        assert snapshot.kb_revision == 1
    finally:
        store.close()


def test_an_empty_store_given_no_folder_imports_the_packaged_knowledge_base(db: str) -> None:
    store, snapshot = open_shared_history(db, "a", None, gate)
    try:
        head = store.head()
        assert head.number == 1 and "the packaged knowledge base" in head.message
        assert store.files(1) == kb_files(None)
        assert {"ontology/care_o_bot3.ttl", "ontology/catalog-v001.xml",
                "rules/cases.toml"} <= set(head.files)
        assert not any("__init__" in p or p.endswith(".py") for p in head.files)
        assert snapshot.kb_hash == head.kb_hash and snapshot.kb_revision == 1
    finally:
        store.close()


def _waiting_on_a_lock(url: str) -> bool:
    with psycopg.connect(url) as conn:
        row = conn.execute("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = "
                           "'Lock' AND application_name = 'slipkb' "
                           "AND datname = current_database()").fetchone()
    return row is not None and row[0] > 0


def test_the_news_of_a_revision_is_sent_on_its_commit_only(
    tmp_path: Path, db: str
) -> None:
    a = shared_store(db, copy_kb(tmp_path), "a")
    b = PostgresRevisionStore.open(db, "b")
    listener = psycopg.connect(db, autocommit=True)
    blocker = psycopg.connect(db)
    try:
        listener.execute(f"LISTEN {CHANNEL}")
        # A transaction that holds the table: a's commit waits inside its transaction.
        blocker.execute("LOCK TABLE slipkb_revisions IN SHARE ROW EXCLUSIVE MODE")
        done: list[object] = []
        writer = threading.Thread(target=lambda: done.append(a.commit(
            {"rules/note.lp": b"% a\n"}, expect=1, kb_hash="h", author="a", message="a")))
        writer.start()
        for _ in range(200):
            if _waiting_on_a_lock(db):
                break
            time.sleep(0.05)
        else:
            pytest.fail("the commit never reached its transaction")
        assert list(listener.notifies(timeout=0.5)) == []  # not committed: not heard of
        blocker.rollback()
        writer.join(timeout=30)
        heard = [n.payload for n in listener.notifies(timeout=10, stop_after=1)]
        assert heard == ['{"replica":"a","kind":"revision","number":2}']
        # A replica that loses the race is never heard of.
        with pytest.raises(StaleRevision):
            b.commit({"rules/note.lp": b"% b\n"}, expect=1, kb_hash="h", author="b",
                     message="b")
        assert list(listener.notifies(timeout=0.5)) == []
    finally:
        for c in (listener, blocker):
            c.close()
        a.close()
        b.close()


def _drop_every_connection(url: str) -> None:
    """What a server restart does to the connections a store keeps."""
    with psycopg.connect(url, autocommit=True) as admin:
        admin.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE "
                      "application_name = 'slipkb' AND datname = current_database()")


def test_a_dropped_connection_is_made_again_and_a_gone_server_refuses_writes_clearly(
    tmp_path: Path,
) -> None:
    kb = copy_kb(tmp_path)
    change = {"rules/note.lp": b"% x\n"}
    # A server of this test's own: it is stopped and started again.
    with cluster(Path(tempfile.mkdtemp(prefix="slipkb-postgres-revisions-"))) as server:
        url = fresh_database(server.url)
        store = shared_store(url, kb)
        try:
            # The first read and the first write after the server dropped the store's
            # connection are served, not refused: the server is there.
            _drop_every_connection(url)
            assert store.refresh() == []
            _drop_every_connection(url)
            assert store.commit(change, expect=1, kb_hash="h", author="a",
                                message="m").number == 2
            server.stop("immediate")
            assert store.files(2) == {**kb_files(kb), **change}  # kept: no server needed
            with pytest.raises(StoreUnavailable,
                               match=r"the shared store postgresql://.* is unreachable"):
                store.commit({"rules/note.lp": b"% y\n"}, expect=2, kb_hash="h2",
                             author="a", message="m")
            assert store.count() == 2  # nothing of the refused write
            server.start()
            assert store.commit({"rules/note.lp": b"% y\n"}, expect=2, kb_hash="h2",
                                author="a", message="m").number == 3
        finally:
            store.close()
    with pytest.raises(StoreUnavailable, match=r"postgresql://slipkb:\*\*\*@127.0.0.1:9/x is "
                       "unreachable"):
        PostgresRevisionStore.open("postgresql://slipkb:secret@127.0.0.1:9/x", "a")


def _git(root: Path, *args: str) -> str:
    assert GIT is not None
    return subprocess.run([GIT, "-C", str(root), *args], check=True, capture_output=True,
                          text=True).stdout


def test_the_export_is_a_git_repository_of_the_same_revisions_added_to_incrementally(
    tmp_path: Path, db: str, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    store = shared_store(db, copy_kb(tmp_path))
    mirror = tmp_path / "mirror"
    try:
        store.commit({"rules/note.lp": b"% 2\n"}, expect=1, kb_hash="h2", author=" ana  lopez",
                     message="a note\n\nwith a body\n")
        store.commit({"rules/cases.toml": None}, expect=2, kb_hash="h3", author="bo",
                     message="no cases")
        run = slipkb(capsys, "kb", "export", "--store", db, str(mirror))
        assert run.returncode == 0, run.stderr
        assert "revisions 1 to 3 exported" in run.stdout
        read = GitRevisionStore.read(mirror)
        try:
            assert read.log() == store.log()  # numbers, hashes, times, authors, messages, ids
            for n in (1, 2, 3):
                assert read.files(n) == store.files(n)
        finally:
            read.close()
        if GIT is not None:
            log = _git(mirror, "log", "--format=%H|%an|%s", "main").splitlines()
            assert log == [f"{r.commit}|{r.author}|{r.message.splitlines()[0]}"
                           for r in store.log()]
            assert "Slipkb-Revision: 2\nSlipkb-Kb-Hash: h2\nSlipkb-Author: ana lopez" in _git(
                mirror, "log", "-1", "--format=%B", store.get(2).commit)
            assert _git(mirror, "status", "--porcelain") == ""

        store.commit({"rules/note.lp": b"% 4\n"}, expect=3, kb_hash="h4", author="cy",
                     message="again")
        before = {n: store.get(n).commit for n in (1, 2, 3)}
        # The store from $SLIPKB_STORE, as for slipkb serve.
        monkeypatch.setenv("SLIPKB_STORE", db)
        run = slipkb(capsys, "kb", "export", str(mirror))
        assert run.returncode == 0 and "revisions 4 to 4 exported" in run.stdout, run.stderr
        assert export(db, mirror) == []  # up to date
        read = GitRevisionStore.read(mirror)
        try:
            assert read.log() == store.log()
            assert {n: read.get(n).commit for n in (1, 2, 3)} == before
            assert (mirror / "rules/note.lp").read_bytes() == b"% 4\n"
        finally:
            read.close()
    finally:
        store.close()
    # A folder that holds another history is refused, and left as it was.
    other = GitRevisionStore.open(copy_kb(tmp_path / "other"), kb_hash="x")
    other.close()
    run = slipkb(capsys, "kb", "export", "--store", db, str(other.root))
    assert run.returncode == 2 and "mirrors another history" in run.stderr
    (tmp_path / "full" / "x").mkdir(parents=True)
    run = slipkb(capsys, "kb", "export", "--store", db, str(tmp_path / "full"))
    assert run.returncode == 2 and "is neither empty nor a mirror" in run.stderr
    assert not (tmp_path / "full" / ".git").exists()
    run = slipkb(capsys, "kb", "export", "--store", "http://x", str(tmp_path / "n"))
    assert run.returncode == 2 and "not a PostgreSQL URL" in run.stderr
    monkeypatch.delenv("SLIPKB_STORE")
    run = slipkb(capsys, "kb", "export", str(tmp_path / "n"))
    assert run.returncode == 2 and "which store? give --store" in run.stderr


# --- through the service ------------------------------------------------------------------


def test_if_match_on_two_replicas_is_a_compare_and_set_on_the_shared_revision(
    kb: Path, db: str
) -> None:
    from fastapi.testclient import TestClient
    from slipkb.service.http.app import create_app
    from slipkb.service.http.settings import Settings

    def replica(name: str) -> TestClient:
        history = open_shared_history(db, name, kb, gate)
        return TestClient(create_app(Settings(kb_dir=kb, owl_check=False, gate_process=False),
                                     history=history))

    with replica("a") as a, replica("b") as b:
        seen = b.get("/v1/kb").headers["etag"]
        assert a.get("/v1/kb").headers["etag"] == seen  # one revision 1 for both
        won = a.put("/v1/kb/files/rules/note.lp", content=b"% a\n",
                    headers={"If-Match": seen, "X-Slipkb-Author": "ana"})
        assert won.status_code == 200 and won.json()["kb_revision"] == 2
        lost = b.put("/v1/kb/files/rules/note.lp", content=b"% b\n",
                     headers={"If-Match": seen, "X-Slipkb-Author": "ben"})
        assert lost.status_code == 412, lost.text
        assert lost.headers["etag"] == won.headers["etag"]
        assert "revision 1" in lost.json()["detail"] and "revision 2" in lost.json()["detail"]
        # Nothing of the loser was kept: B reads the winner's revision 2 from the shared store.
        revisions = b.get("/v1/kb/revisions").json()["revisions"]
        assert [(r["kb_revision"], r["author"]) for r in revisions] == [(2, "ana"), (1, "slipkb")]
