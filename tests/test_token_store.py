"""Where tokens are kept (``TokenStore``): the tokens file and the replicas' shared store
behave alike, and on PostgreSQL a removed token is refused by every replica on the news.

The store-level tests run against both backends; the PostgreSQL ones use a real throwaway
server (``tests/postgres.py``), and the end-to-end one a real ``slipkb serve --store URL
--tokens-in-store`` on a real socket and the real ``slipkb token`` command.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import psycopg
import pytest
from cli_runner import slipkb
from postgres import postgres_server, postgres_url  # noqa: F401 -- fixtures
from processes import Service
from slipkb.service.access import (
    TokenInputError,
    TokenNotFound,
    TokenRegistry,
    TokensFile,
    TokenStore,
)
from slipkb.service.replicas.database import CHANNEL, StoreUnavailable
from slipkb.service.replicas.token_store import PostgresTokenStore


@pytest.fixture(params=["embedded", "postgresql"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> TokenStore:
    if request.param == "embedded":
        return TokensFile(tmp_path / "tokens.json")
    return PostgresTokenStore(request.getfixturevalue("postgres_url"), "a")


def _kept_text(store: TokenStore) -> str:
    """Everything the store keeps, as text (to look for secrets in it)."""
    if isinstance(store, TokensFile):
        return store.path.read_text()
    assert isinstance(store, PostgresTokenStore)
    with psycopg.connect(store.url) as conn:
        return repr(conn.execute("SELECT * FROM tokens").fetchall())


def test_added_tokens_are_listed_verified_and_kept_as_hashes_only(store: TokenStore) -> None:
    worker, worker_secret = store.add("cob3 worker", ["worker"], ["cob3", "cob4"], rate=5.0)
    planner, planner_secret = store.add("planner", ["plan"])
    assert store.records() == [worker, planner]
    assert worker.robots == ("cob3", "cob4") and worker.rate == 5.0 and planner.robots is None
    kept = _kept_text(store)
    assert worker_secret not in kept and planner_secret not in kept
    assert worker.hash in kept
    registry = TokenRegistry(store)
    principal = registry.verify(worker_secret)
    assert principal is not None and principal.subject == "cob3 worker"
    assert principal.may("worker", "cob3") and not principal.may("worker", "cob5")
    assert registry.verify(planner_secret) is not None
    assert registry.verify(planner_secret[:-4] + "AAAA") is None
    assert registry.rate(worker.id) == 5.0


def test_a_removed_token_is_refused_after_the_reload(store: TokenStore) -> None:
    gone, gone_secret = store.add("old", ["read"])
    kept, kept_secret = store.add("new", ["read"])
    registry = TokenRegistry(store)
    assert registry.verify(gone_secret) is not None
    assert store.remove(gone.id) == gone
    registry.reload()
    assert registry.verify(gone_secret) is None
    assert registry.verify(kept_secret) is not None
    assert store.records() == [kept] and registry.ids == {kept.id}


def test_removing_an_unknown_token_says_which_there_are_and_changes_nothing(
    store: TokenStore,
) -> None:
    made, _ = store.add("a", ["read"])
    with pytest.raises(TokenNotFound) as caught:
        store.remove("ffffffff")
    assert str(caught.value) == f"{store.where}: no token 'ffffffff' (ids: {made.id})"
    assert store.records() == [made]


def test_bad_token_input_adds_nothing(store: TokenStore) -> None:
    store.add("a", ["read"])
    before = store.records()
    with pytest.raises(TokenInputError, match="unknown role 'root'"):
        store.add("b", ["root"])
    assert store.records() == before


# --- PostgreSQL only ---------------------------------------------------------------------------


@pytest.fixture
def listener(postgres_url: str) -> Iterator[psycopg.Connection]:  # noqa: F811
    conn = psycopg.connect(postgres_url, autocommit=True)
    conn.execute(f"LISTEN {CHANNEL}")
    try:
        yield conn
    finally:
        conn.close()


def _news(conn: psycopg.Connection, timeout: float) -> list[dict[str, object]]:
    return [json.loads(n.payload) for n in conn.notifies(timeout=timeout, stop_after=1)]


def test_a_token_removed_on_one_replica_is_refused_by_another_on_the_news(
    postgres_url: str, listener: psycopg.Connection,  # noqa: F811
) -> None:
    a, b = PostgresTokenStore(postgres_url, "a"), PostgresTokenStore(postgres_url, "b")
    token, secret = a.add("planner", ["plan"])
    assert _news(listener, 5.0) == [{"replica": "a", "kind": "tokens", "added": token.id}]
    on_b = TokenRegistry(b)  # replica b's registry, loaded from the store
    assert on_b.verify(secret) is not None
    a.remove(token.id)
    # The news come once the removal is committed: b's reload on them refuses the token.
    assert _news(listener, 5.0) == [{"replica": "a", "kind": "tokens", "removed": token.id}]
    assert on_b.verify(secret) is not None  # b holds its tokens until the news reload them
    on_b.reload()
    assert on_b.verify(secret) is None


def test_a_failed_change_sends_no_news(
    postgres_url: str, listener: psycopg.Connection,  # noqa: F811
) -> None:
    store = PostgresTokenStore(postgres_url, "a")
    with pytest.raises(TokenNotFound):
        store.remove("ffffffff")
    with pytest.raises(TokenInputError):
        store.add("b", ["root"])
    assert _news(listener, 0.5) == []


def test_a_reload_in_another_thread_swaps_the_tokens_whole(postgres_url: str) -> None:  # noqa: F811
    store = PostgresTokenStore(postgres_url, "a")
    secrets = [store.add(f"s{i}", ["read"])[1] for i in range(20)]
    registry = TokenRegistry(store)
    stop = threading.Event()
    seen: list[bool] = []

    def verify() -> None:
        while not stop.is_set():
            seen.append(all(registry.verify(s) is not None for s in secrets))

    checker = threading.Thread(target=verify)
    checker.start()
    try:
        for _ in range(20):
            registry.reload()
    finally:
        stop.set()
        checker.join()
    assert seen and all(seen)


def test_an_unreachable_store_is_a_clear_error_and_the_tokens_in_force_stay(
    postgres_url: str,  # noqa: F811
) -> None:
    store = PostgresTokenStore(postgres_url, "a")
    _, secret = store.add("a", ["read"])
    registry = TokenRegistry(store)
    store.url = "postgresql://slipkb:secret-pw@127.0.0.1:1/none"
    with pytest.raises(StoreUnavailable) as caught:
        registry.reload()
    assert "secret-pw" not in str(caught.value) and "127.0.0.1:1" in str(caught.value)
    assert registry.verify(secret) is not None


# --- end to end --------------------------------------------------------------------------------


def test_serve_tokens_in_store_refuses_a_token_removed_with_slipkb_token(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], postgres_url: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("SLIPKB_OWL_CHECK", "false")
    added = slipkb(capsys, "token", "add", "--store", postgres_url, "--subject", "dash",
                   "--roles", "read", "--json")
    assert added.returncode == 0, added.stderr
    token = json.loads(added.stdout)
    listed = slipkb(capsys, "token", "list", "--store", postgres_url)
    assert f"{token['id']}  dash  roles read  robots any robot" in listed.stdout
    assert "secret" not in listed.stdout and "sha256" not in listed.stdout
    with Service(tmp_path / "serve.log", "--store", postgres_url, "--replica", "a",
                 "--tokens-in-store") as service:
        service.start()
        url = f"{service.url}/v1/robots"
        auth = {"Authorization": f"Bearer {token['secret']}"}
        assert httpx.get(url).status_code == 401
        assert httpx.get(url, headers=auth).status_code == 200
        removed = slipkb(capsys, "token", "remove", "--store", postgres_url, token["id"])
        assert removed.returncode == 0, removed.stderr
        assert removed.stdout == (f"token {token['id']} removed from the shared store "
                                  f"{postgres_url}\n")
        started = time.monotonic()
        # The replica's listener reloads on the news: refused within the 2 s (with a
        # margin for a busy machine).
        while httpx.get(url, headers=auth).status_code == 200:
            assert time.monotonic() - started < 5.0, service.output()
            time.sleep(0.02)
        assert httpx.get(url, headers=auth).status_code == 401


def test_slipkb_token_finds_the_store_where_slipkb_serve_does(
    capsys: pytest.CaptureFixture[str], postgres_url: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("SLIPKB_TOKENS_FILE", raising=False)
    monkeypatch.setenv("SLIPKB_STORE", postgres_url)
    # The store holds the tokens only where serve is told so: not by itself.
    run = slipkb(capsys, "token", "list")
    assert run.returncode == 2 and "SLIPKB_TOKENS_IN_STORE is not true" in run.stderr
    monkeypatch.setenv("SLIPKB_TOKENS_IN_STORE", "maybe")
    run = slipkb(capsys, "token", "list")
    assert run.returncode == 2 and "SLIPKB_TOKENS_IN_STORE='maybe'" in run.stderr
    monkeypatch.setenv("SLIPKB_TOKENS_IN_STORE", "true")
    added = slipkb(capsys, "token", "add", "--subject", "dash", "--roles", "read", "--json")
    assert added.returncode == 0, added.stderr
    token = json.loads(added.stdout)
    listed = slipkb(capsys, "token", "list", "--store", postgres_url)  # it is in the store
    assert f"{token['id']}  dash  roles read" in listed.stdout
    monkeypatch.setenv("SLIPKB_STORE", "http://not-a-database")
    run = slipkb(capsys, "token", "list")
    assert run.returncode == 2 and "SLIPKB_STORE 'http://not-a-database'" in run.stderr


def test_tokens_in_store_needs_a_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "serve", "--tokens-in-store", "--port", "0")
    assert run.returncode == 2 and "give store (postgresql://...) too" in run.stderr
    assert "Traceback" not in run.stderr


def test_tokens_in_store_count_as_tokens_for_listening_beyond_loopback() -> None:
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.http.server import check_exposure, guard_hosts
    from slipkb.service.http.settings import Settings

    store = "postgresql://slipkb@127.0.0.1:5432/fleet"
    with pytest.raises(SlipkbError, match="--tokens-in-store"):
        check_exposure(Settings(host="0.0.0.0", store=store))
    shared = Settings(host="0.0.0.0", store=store, tokens_in_store=True)
    check_exposure(shared)
    assert guard_hosts(shared).allowed_hosts is None  # with tokens, any Host is answered


def test_tokens_in_store_and_a_tokens_file_do_not_go_together(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = slipkb(capsys, "serve", "--store", "postgresql://slipkb@127.0.0.1:1/none",
                 "--tokens-in-store", "--tokens", str(tmp_path / "t.json"), "--port", "0")
    assert run.returncode == 2 and "give one" in run.stderr and "Traceback" not in run.stderr
