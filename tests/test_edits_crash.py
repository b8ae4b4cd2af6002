"""Crash durability of live edits: ``slipkb serve --kb DIR`` killed with SIGKILL mid-write.

The reduced form of part 3 of ``bench/bench_edits.py``: real processes, real HTTP, real
SIGKILL at seeded random moments while a writer puts ``rules/bench_marker.lp`` with a counter
again and again (retrying an unanswered write with the same content, as a client would).
Afterwards every acknowledged write is the revision it was acknowledged as, every counter the
history holds is there once and in order, the working tree equals the newest revision after
every restart, the service was ready after every restart, and ``git log`` reads the history.
"""

from __future__ import annotations

import random
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest
from kb_fixtures import copy_kb
from processes import Service
from slipkb.service.kb.revisions import GitRevisionStore

MARKER = "rules/bench_marker.lp"
KILLS = 5


def marker(n: int) -> bytes:
    return f"% crash test, write {n}\n".encode()


class Writer(threading.Thread):
    """Writes the marker with counters from ``n`` on until the service goes away."""

    def __init__(self, url: str, n: int) -> None:
        super().__init__(daemon=True)
        self.url, self.n = url, n
        self.acked: list[tuple[int, int, str]] = []  # (counter, revision, kb_hash)
        self.failures: list[str] = []

    def run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=30.0) as http:
            try:
                current = http.get(f"/v1/kb/files/{MARKER}")
                if current.status_code == 200 and current.content == marker(self.n):
                    self.n += 1  # the unanswered write of the last life was committed
                etag = current.headers.get("etag") or http.get("/v1/kb").headers["etag"]
                while True:
                    answer = http.put(f"/v1/kb/files/{MARKER}", content=marker(self.n),
                                      headers={"If-Match": etag})
                    if answer.status_code != 200:
                        self.failures.append(f"write {self.n}: {answer.status_code} "
                                             f"{answer.text[:300]}")
                        return
                    body = answer.json()
                    self.acked.append((self.n, body["kb_revision"], body["kb_hash"]))
                    etag = answer.headers["etag"]
                    self.n += 1
            except httpx.TransportError:
                return  # killed


def working_tree_problems(kb: Path) -> list[str]:
    problems = []
    if shutil.which("git"):  # the ordinary tool's view, where it is installed
        status = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(kb), "status", "--porcelain",
             "--untracked-files=no"], capture_output=True, text=True, check=False)
        if status.returncode != 0 or status.stdout.strip():
            problems.append(f"git status: {status.stdout}{status.stderr}")
    store = GitRevisionStore.read(kb)
    try:
        changed = store.working_changes()
        if changed:
            problems.append(f"working tree differs from the newest revision: {sorted(changed)}")
        if store.head().author == "disk":
            problems.append("the service took half-written files from the disk as a revision")
    finally:
        store.close()
    return problems


@pytest.mark.e2e
def test_sigkill_during_edits_loses_no_acknowledged_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SLIPKB_OWL_CHECK", "false")  # HermiT at every start: too slow here
    kb = copy_kb(tmp_path)
    rng = random.Random(7)
    service = Service(tmp_path / "serve.log", "--kb", str(kb))
    acked: list[tuple[int, int, str]] = []
    failures: list[str] = []
    n = 1
    with service:
        for life in range(KILLS + 1):
            service.start(timeout=30.0)  # raises, with the log, if it is not ready in time
            if life == 0:
                with httpx.Client(base_url=service.url) as http:
                    kb_state = http.get("/v1/kb")
                assert kb_state.status_code == 200, kb_state.text  # --kb DIR keeps a history
                assert kb_state.json()["kb_revision"] == 1
            failures += [f"after start {life}: {p}" for p in working_tree_problems(kb)]
            if life == KILLS:
                break
            writer = Writer(service.url, n)
            writer.start()
            # The first edit of a life starts the gate's child (seconds on a loaded machine):
            # kill only once this life acknowledged something, at a random moment after.
            deadline = time.monotonic() + 60.0
            while not writer.acked and writer.is_alive() and time.monotonic() < deadline:
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 0.7))
            assert service.stop(signal.SIGKILL) == -signal.SIGKILL
            writer.join(30)
            acked += writer.acked
            failures += writer.failures
            n = writer.n
    assert failures == [], failures
    assert acked, "no write was acknowledged between the kills"

    store = GitRevisionStore.read(kb)
    try:
        head = store.head().number
        counters = [int(c.decode().rsplit(" ", 1)[1]) for number in range(1, head + 1)
                    if (c := store.files(number).get(MARKER)) is not None]
        assert counters == list(range(1, len(counters) + 1))  # none lost, none twice
        for counter, number, kb_hash in acked:
            assert store.files(number)[MARKER] == marker(counter)
            assert store.get(number).kb_hash == kb_hash
    finally:
        store.close()
    if shutil.which("git"):
        log = subprocess.run(["git", "-C", str(kb), "log", "--format=%H"], capture_output=True,
                             text=True, check=True)
        assert len(log.stdout.split()) == head

