"""Rules and files that would cost more than their budget, sent to a real ``slipkb serve``
(small budgets: 20 s wall clock, 400 MiB address space): each is refused by name, the service
answers ``POST /v1/decide`` throughout and still serves the revision it served before; a
named pipe or a link out of the knowledge base neither hangs nor wedges a reload."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from kb_fixtures import copy_kb
from processes import Service, serving

pytestmark = pytest.mark.e2e

WALL_SECONDS = 20
MEMORY_BYTES = 400 * 1024 * 1024
BUDGETS = ("--sandbox-wall-seconds", str(WALL_SECONDS), "--sandbox-cpu-seconds", "60",
           "--sandbox-memory-bytes", str(MEMORY_BYTES), "--rules-timeout", "120")
REFUSED = "refused; nothing changed"

GROUNDING_BOMB = b"bomb(1..30000000).\n"
#: Wide atoms: memory grows faster than time, so the address space runs out first.
MEMORY_BOMB = ("wide(" + ",".join(f"X+{i}" for i in range(60)) + ") :- X = 1..100000000.\n"
               ).encode()
#: Harmless alone (the syntax check grounds it without facts), a product of every ranking
#: six times over with the knowledge base's facts (the strategy's check).
CROSS_PRODUCT = (b"\ncross(A,B,C,D,E,F,X,Y) :- detector_rank(A,_,_), detector_rank(B,_,_), "
                 b"detector_rank(C,_,_), detector_rank(D,_,_), detector_rank(E,_,_), "
                 b"detector_rank(F,_,_), X = 1..1000, Y = 1..1000.\n")


class Decisions:
    """``POST /v1/decide`` sent back to back in a thread: every answer's status and kb_hash."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.answers: list[tuple[int, str | None]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=30) as http:
            while not self._stop.is_set():
                answer = http.post("/v1/decide", json={"motion": "move_base", "task": "carry"})
                self.answers.append((answer.status_code, answer.json().get("kb_hash")))
                # A planner's pace, not a load test: the child (at lower priority) gets a core.
                time.sleep(0.01)

    def _answered(self, more_than: int) -> None:
        # Waits for an answer (a stalled service fails the test at its timeout, not here).
        while len(self.answers) <= more_than and self._thread.is_alive():
            time.sleep(0.01)

    def __enter__(self) -> Decisions:
        self._thread.start()
        self._answered(0)
        return self

    def __exit__(self, *_: object) -> None:
        self._answered(len(self.answers))  # one more, asked after the request was answered
        self._stop.set()
        self._thread.join(60)


@pytest.fixture(scope="module")
def edited(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Service, Path]]:
    tmp = tmp_path_factory.mktemp("sandbox-edits")
    kb = copy_kb(tmp)
    with pytest.MonkeyPatch.context() as env:
        env.setenv("SLIPKB_OWL_CHECK", "false")  # HermiT is tested on its own
        with serving(tmp / "serve.log", "--kb", str(kb), *BUDGETS) as service:
            yield service, kb


@pytest.fixture(scope="module")
def read_only(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Service, Path]]:
    tmp = tmp_path_factory.mktemp("sandbox-reload")
    kb = copy_kb(tmp)
    with pytest.MonkeyPatch.context() as env:
        env.setenv("SLIPKB_KB_HISTORY", "false")
        with serving(tmp / "serve.log", "--kb", str(kb), *BUDGETS) as service:
            yield service, kb


def put_file(service: Service, path: str, content: bytes) -> httpx.Response:
    with httpx.Client(base_url=service.url, timeout=120) as http:
        before = http.get("/v1/kb")
        with Decisions(service.url) as decisions:
            answer = http.put(f"/v1/kb/files/{path}", content=content,
                              headers={"If-Match": before.headers["etag"]})
        assert http.get("/v1/kb").headers["etag"] == before.headers["etag"]  # nothing changed
    served(decisions, before.json()["kb_hash"])
    return answer


def reload(service: Service) -> tuple[httpx.Response, Decisions]:
    with httpx.Client(base_url=service.url, timeout=120) as http, Decisions(
        service.url
    ) as decisions:
        return http.post("/v1/kb/reload"), decisions


def served(decisions: Decisions, kb_hash: str) -> None:
    assert decisions.answers, "no decision was answered meanwhile"
    assert {a for a in decisions.answers} == {(200, kb_hash)}


def kb_hash(service: Service) -> str:
    return str(httpx.get(f"{service.url}/v1/strategies", timeout=30).json()["kb_hash"])


def over_budget(answer: httpx.Response, file: str) -> None:
    assert answer.status_code == 422, answer.text
    assert f"grounding {file}" in answer.text, answer.text
    assert (f"took more than {WALL_SECONDS} s: {REFUSED}" in answer.text
            or f"needed more than 400 MiB: {REFUSED}" in answer.text), answer.text


def test_an_edit_with_a_grounding_bomb_is_refused_within_its_budget(
    edited: tuple[Service, Path],
) -> None:
    over_budget(put_file(edited[0], "rules/bomb.lp", GROUNDING_BOMB), "rules/bomb.lp")


def test_an_edit_with_a_memory_bomb_is_refused_by_its_memory(
    edited: tuple[Service, Path],
) -> None:
    answer = put_file(edited[0], "rules/wide.lp", MEMORY_BOMB)
    assert answer.status_code == 422, answer.text
    assert f"grounding rules/wide.lp needed more than 400 MiB: {REFUSED}" in answer.text


def test_a_cross_product_rule_in_a_strategy_is_refused_within_its_budget(
    edited: tuple[Service, Path],
) -> None:
    service, kb = edited
    ranked = (kb / "rules" / "ranked.lp").read_bytes()
    answer = put_file(service, "rules/ranked.lp", ranked + CROSS_PRODUCT)
    assert answer.status_code == 422, answer.text
    assert "rules/ranked.lp" in answer.text and REFUSED in answer.text, answer.text


def test_a_50_mb_turtle_upload_is_refused_by_its_size(edited: tuple[Service, Path]) -> None:
    answer = put_file(edited[0], "ontology/big.ttl", b"# padding\n" * 5_000_000)
    assert answer.status_code == 413, answer.text


def test_a_named_pipe_in_the_working_tree_is_refused_and_does_not_wedge_reloads(
    edited: tuple[Service, Path],
) -> None:
    service, kb = edited
    before = kb_hash(service)
    fifo = kb / "rules" / "fifo.lp"
    os.mkfifo(fifo)
    try:
        for _ in range(3):  # each reload answers: none is left blocked on the pipe
            answer, decisions = reload(service)
            assert answer.status_code == 422, answer.text
            assert "fifo.lp is a named pipe (FIFO), not a regular file" in answer.text
            served(decisions, before)
    finally:
        fifo.unlink()
    answer, _ = reload(service)
    assert answer.status_code == 200, answer.text


def test_a_link_out_of_the_knowledge_base_is_refused_on_reload(
    edited: tuple[Service, Path], tmp_path: Path,
) -> None:
    service, kb = edited
    before = kb_hash(service)
    secret = tmp_path / "secret.lp"
    secret.write_text("secret.\n")
    link = kb / "rules" / "out.lp"
    link.symlink_to(secret)
    try:
        answer, decisions = reload(service)
        assert answer.status_code == 422, answer.text
        assert "out.lp leads (a symbolic link) to" in answer.text, answer.text
        served(decisions, before)
    finally:
        link.unlink()


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("rules/bomb.lp", GROUNDING_BOMB, REFUSED),
        ("rules/wide.lp", MEMORY_BOMB, f"needed more than 400 MiB: {REFUSED}"),
        ("ontology/big.ttl", b"# padding\n" * 5_000_000,
         "big.ttl is 50000000 bytes, larger than the 4194304 bytes"),
    ],
    ids=["grounding-bomb", "memory-bomb", "50MB-turtle"],
)
def test_a_read_only_reload_refuses_what_is_over_its_budget(
    read_only: tuple[Service, Path], name: str, content: bytes, expected: str,
) -> None:
    service, kb = read_only
    before = kb_hash(service)
    path = kb / name
    path.write_bytes(content)
    try:
        answer, decisions = reload(service)
        assert answer.status_code == 422, answer.text
        assert expected in answer.text, answer.text
        served(decisions, before)
    finally:
        path.unlink()
    answer, _ = reload(service)
    assert answer.status_code == 200, answer.text
    assert kb_hash(service) == before


def test_a_read_only_reload_refuses_a_named_pipe(read_only: tuple[Service, Path]) -> None:
    service, kb = read_only
    fifo = kb / "rules" / "fifo.lp"
    os.mkfifo(fifo)
    try:
        answer, _ = reload(service)
        assert answer.status_code == 422, answer.text
        assert "fifo.lp is a named pipe (FIFO), not a regular file" in answer.text
    finally:
        fifo.unlink()
