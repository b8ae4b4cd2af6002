"""The tokens file and the registry (``service/access``): round trip, hashes only, mode 0600,
atomic writes, reload on change, the last good version kept, roles, the rate limiter."""

from __future__ import annotations

import json
import logging
import os
import stat
import threading
from pathlib import Path

import pytest
from slipkb.service.access import (
    LOCAL,
    Principal,
    RateLimiter,
    TokenInputError,
    TokenRegistry,
    TokensFileError,
    granted,
    new_token,
    read_tokens,
    update_tokens,
    write_tokens,
)
from slipkb.service.access import tokens as tokens_module


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_a_token_round_trips_and_only_its_hash_is_stored(tmp_path: Path) -> None:
    path = tmp_path / "tokens.json"
    record, secret = new_token("planner-1", ["plan"], None, rate=5.0)
    write_tokens(path, [record])
    assert secret.startswith(f"slipkb_{record.id}_") and len(secret.split("_", 2)[2]) >= 32
    text = path.read_text()
    assert secret not in text and secret.split("_", 2)[2] not in text
    assert json.loads(text)["format"] == "slipkb-tokens/1"
    assert read_tokens(path) == [record]
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert "hash" not in record.public()


def test_no_temporary_file_is_left_when_a_write_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "tokens.json"
    record, _ = new_token("a", ["read"])

    def broken(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(tokens_module.os, "replace", broken)
    with pytest.raises(OSError, match="disk full"):
        write_tokens(path, [record])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("subject", "roles", "robots", "message"),
    [
        ("", ["read"], None, "subject ''"),
        ("<script>", ["read"], None, "subject '<script>'"),
        ("a", [], None, "no role given; valid roles: read, plan, edit, worker, admin"),
        ("a", ["root"], None, "unknown role 'root'; valid roles: read, plan, edit, worker"),
        ("a", ["worker"], ["r 1"], "robot id 'r 1'"),
        ("a", ["worker"], [], "an empty robot list"),
    ],
)
def test_bad_token_input_says_what_is_valid(
    subject: str, roles: list[str], robots: list[str] | None, message: str
) -> None:
    with pytest.raises(TokenInputError, match=message.replace("(", r"\(")):
        new_token(subject, roles, robots)


def test_the_registry_verifies_secrets_and_refuses_others(tmp_path: Path) -> None:
    path = tmp_path / "tokens.json"
    worker, worker_secret = new_token("cob3-worker", ["worker"], ["cob3"])
    reader, reader_secret = new_token("dash", ["read"])
    write_tokens(path, [worker, reader])
    registry = TokenRegistry(path)
    principal = registry.verify(worker_secret)
    assert principal == Principal("cob3-worker", frozenset({"worker"}), frozenset({"cob3"}),
                                  worker.id)
    assert registry.verify(reader_secret) is not None
    wrong = worker_secret[:-4] + ("aaaa" if not worker_secret.endswith("aaaa") else "bbbb")
    for bad in (wrong, "slipkb_ffffffff_" + "x" * 40, "not-a-token", ""):
        assert registry.verify(bad) is None


def test_roles_imply_as_documented() -> None:
    assert granted(["admin"]) == {"admin", "plan", "edit", "read"}
    assert granted(["plan"]) == {"plan", "read"}
    assert granted(["edit"]) == {"edit", "read"}
    assert granted(["worker"]) == {"worker"}
    worker = Principal("w", frozenset({"worker"}), frozenset({"r1"}), "abcd")
    assert worker.may("worker", "r1") and not worker.may("worker", "r2")
    assert not worker.may("read")
    assert LOCAL.may("admin") and LOCAL.may("worker", "any") and LOCAL.local


def test_a_changed_file_is_picked_up_within_a_second(tmp_path: Path) -> None:
    path = tmp_path / "tokens.json"
    first, first_secret = new_token("a", ["read"])
    write_tokens(path, [first])
    clock = Clock()
    registry = TokenRegistry(path, clock=clock)
    second, second_secret = new_token("b", ["read"])
    write_tokens(path, [second])  # the first removed, the second added
    assert registry.verify(first_secret) is not None  # not looked at yet
    clock.now += 1.0
    assert registry.verify(first_secret) is None
    assert registry.verify(second_secret) is not None


def test_a_malformed_file_keeps_the_last_good_version_and_says_where(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "tokens.json"
    record, secret = new_token("a", ["read"])
    write_tokens(path, [record])
    clock = Clock()
    registry = TokenRegistry(path, clock=clock)
    data = json.loads(path.read_text())
    data["tokens"].append({**data["tokens"][0], "id": "beef", "roles": ["root"]})
    path.write_text(json.dumps(data))
    clock.now += 1.0
    with caplog.at_level(logging.ERROR):
        assert registry.verify(secret) is not None
    assert "tokens[1].roles" in caplog.text and str(path) in caplog.text
    assert secret not in caplog.text
    assert registry.problem is not None and "unknown role 'root'" in registry.problem
    with pytest.raises(TokensFileError, match=r"tokens\[1\]\.roles"):
        registry.reload()


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (lambda d: d.update(format="x"), "format"),
        (lambda d: d["tokens"][0].update(hash="md5:00"), r"tokens\[0\]\.hash"),
        (lambda d: d["tokens"][0].update(created="yesterday"), r"tokens\[0\]\.created"),
        (lambda d: d["tokens"][0].update(rate=-1), r"tokens\[0\]\.rate"),
        (lambda d: d["tokens"][0].update(robots="cob3"), r"tokens\[0\]\.robots"),
        (lambda d: d["tokens"][0].update(extra=1), r"tokens\[0\]\.extra"),
        (lambda d: d["tokens"].append(dict(d["tokens"][0])), r"tokens\[1\]\.id"),
    ],
)
def test_every_malformed_field_is_located(tmp_path: Path, edit: object, where: str) -> None:
    path = tmp_path / "tokens.json"
    write_tokens(path, [new_token("a", ["read"])[0]])
    data = json.loads(path.read_text())
    edit(data)  # type: ignore[operator]
    path.write_text(json.dumps(data))
    with pytest.raises(TokensFileError, match=where):
        read_tokens(path)


def test_the_rate_limiter_is_a_token_bucket() -> None:
    clock = Clock()
    limiter = RateLimiter(2.0, 3, clock=clock)
    assert [limiter.take("a") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert limiter.take("a") == pytest.approx(0.5)
    assert limiter.take("b") == 0.0  # each key its own bucket
    clock.now += 0.5
    assert limiter.take("a") == 0.0
    # A token's own rate overrides the default, its burst in proportion.
    assert all(limiter.take("c", 20.0) == 0.0 for _ in range(30))
    assert limiter.take("c", 20.0) > 0.0


def test_token_adds_at_the_same_moment_all_land(tmp_path: Path) -> None:
    # Each read-modify-write holds the lock beside the file: none overwrites another's token.
    path = tmp_path / "tokens.json"
    start = threading.Barrier(8)

    def add(n: int) -> None:
        start.wait()
        update_tokens(path, lambda records: [
            *records, new_token(f"planner-{n}", ["plan"], None, taken=[r.id for r in records])[0]
        ])

    threads = [threading.Thread(target=add, args=(n,)) for n in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert sorted(r.subject for r in read_tokens(path)) == [f"planner-{n}" for n in range(8)]


def test_a_removed_tokens_rate_bucket_is_dropped_at_the_next_request(tmp_path: Path) -> None:
    from slipkb.service.http.auth import AccessGate

    path = tmp_path / "tokens.json"
    kept, kept_secret = new_token("kept", ["read"], None)
    gone, gone_secret = new_token("gone", ["read"], None)
    write_tokens(path, [kept, gone])
    clock = Clock()
    registry = TokenRegistry(path, clock=clock)
    limiter = RateLimiter(100.0, 200)
    gate = AccessGate(lambda *a: None, routes=[], tokens=registry, limiter=limiter,  # type: ignore[arg-type]
                      allowed_origins=frozenset())
    for secret in (kept_secret, gone_secret):
        headers = {b"authorization": f"Bearer {secret}".encode()}
        assert gate._check("GET", "read", None, None, "/v1/kb", headers, {}) is None
    assert set(limiter._buckets) == {kept.id, gone.id}
    write_tokens(path, [kept])
    clock.now += 2.0  # past the registry's once-a-second look at the file
    headers = {b"authorization": f"Bearer {kept_secret}".encode()}
    assert gate._check("GET", "read", None, None, "/v1/kb", headers, {}) is None
    assert set(limiter._buckets) == {kept.id}
