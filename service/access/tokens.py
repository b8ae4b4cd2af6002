"""The tokens file: who may call the service, stored as hashes of their secrets.

::

    {"format": "slipkb-tokens/1",
     "tokens": [{"id": "k3f9a2", "subject": "planner-1", "roles": ["plan"],
                 "robots": null, "hash": "sha256:<64 hex>", "created": "2026-12-16T18:40:00Z",
                 "rate": 50.0}]}

A secret is ``slipkb_<id>_<at least 32 random URL-safe characters>``; only its SHA-256 is
stored, so the file leaks no secret. ``robots`` (null = any robot) binds a token to robots;
``rate`` (optional) is its own requests per second. The file is written atomically (a
temporary file in the same folder, fsync, rename; none left behind on error) with mode 0600.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import secrets
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from slipkb.ontology.errors import SlipkbError
from slipkb.service.access.roles import ROLES

FORMAT = "slipkb-tokens/1"
PREFIX = "slipkb_"
#: A token id: short, and free of the ``_`` that separates it from the secret's random part.
ID_PATTERN = r"[a-z0-9]{4,32}"
#: What a subject may be (it becomes a revision's author, so the same set as X-Slipkb-Author).
SUBJECT_PATTERN = r"[A-Za-z0-9 .@+:_-]{1,128}"
#: A robot id (as ``routes_robots.ROBOT_PATTERN``, kept here so domain code need not import it).
ROBOT_PATTERN = r"[A-Za-z0-9_.\-]{1,64}"
#: Bytes of randomness of a secret: 24 bytes are 32 URL-safe characters.
SECRET_BYTES = 24

_ID_RE = re.compile(ID_PATTERN)
_SUBJECT_RE = re.compile(SUBJECT_PATTERN)
_ROBOT_RE = re.compile(ROBOT_PATTERN)
_HASH_RE = re.compile(r"sha256:[0-9a-f]{64}")
_SECRET_RE = re.compile(rf"{PREFIX}({ID_PATTERN})_([A-Za-z0-9_-]{{32,256}})")


class TokensFileError(SlipkbError):
    """The tokens file cannot be read or a token in it is malformed; says the file and where."""

    def __init__(self, path: Path | str, where: str, message: str) -> None:
        self.path, self.where = str(path), where
        super().__init__(f"{path}: {where}: {message}" if where else f"{path}: {message}")


class TokenInputError(SlipkbError, ValueError):
    """A token to be added is malformed (bad subject, role or robot id)."""


@dataclass(frozen=True)
class TokenRecord:
    """One token as the file holds it (the hash of its secret, never the secret)."""

    id: str
    subject: str
    roles: tuple[str, ...]
    robots: tuple[str, ...] | None
    hash: str
    created: str
    rate: float | None = None

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "id": self.id, "subject": self.subject, "roles": list(self.roles),
            "robots": None if self.robots is None else list(self.robots),
            "hash": self.hash, "created": self.created,
        }
        if self.rate is not None:
            data["rate"] = self.rate
        return data

    def public(self) -> dict[str, Any]:
        """What may be shown: everything but the hash."""
        data = self.to_json()
        del data["hash"]
        return data


def hash_secret(secret: str) -> str:
    return "sha256:" + hashlib.sha256(secret.encode()).hexdigest()


def split_secret(secret: str) -> str | None:
    """The token id a presented secret names, or None when it is not shaped like one."""
    match = _SECRET_RE.fullmatch(secret)
    return match.group(1) if match else None


def new_token(
    subject: str,
    roles: Iterable[str],
    robots: Iterable[str] | None = None,
    *,
    rate: float | None = None,
    taken: Iterable[str] = (),
) -> tuple[TokenRecord, str]:
    """A new token and its secret (shown once; only its hash is kept).

    Raises:
        TokenInputError: a subject, role or robot id that is not valid (the message lists
            what is).
    """
    roles = tuple(dict.fromkeys(r.strip() for r in roles if r.strip()))
    robot_ids = None if robots is None else tuple(dict.fromkeys(r.strip() for r in robots))
    _check_subject(subject)
    _check_roles(roles)
    if robot_ids is not None:
        _check_robots(robot_ids)
    if rate is not None and not (0 < rate < float("inf")):
        raise TokenInputError(f"rate {rate!r}: expected requests per second > 0")
    used = set(taken)
    token_id = secrets.token_hex(4)
    while token_id in used:  # 2**32 ids: a clash is rare, never silent
        token_id = secrets.token_hex(4)
    secret = f"{PREFIX}{token_id}_{secrets.token_urlsafe(SECRET_BYTES)}"
    created = datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    record = TokenRecord(token_id, subject, roles, robot_ids, hash_secret(secret), created, rate)
    return record, secret


def _check_subject(subject: str) -> None:
    if not _SUBJECT_RE.fullmatch(subject):
        raise TokenInputError(
            f"subject {subject!r}: expected 1 to 128 letters, digits, spaces or .@+:-_"
        )


def _check_roles(roles: Sequence[str]) -> None:
    if not roles:
        raise TokenInputError(f"no role given; valid roles: {', '.join(ROLES)}")
    bad = [r for r in roles if r not in ROLES]
    if bad:
        raise TokenInputError(f"unknown role {bad[0]!r}; valid roles: {', '.join(ROLES)}")


def _check_robots(robots: Sequence[str]) -> None:
    if not robots:
        raise TokenInputError("an empty robot list binds the token to no robot; omit it instead")
    for robot in robots:
        if not _ROBOT_RE.fullmatch(robot):
            raise TokenInputError(
                f"robot id {robot!r}: expected 1 to 64 letters, digits, '_', '.' or '-'"
            )


# --- reading -----------------------------------------------------------------------------------


def read_tokens(path: Path) -> list[TokenRecord]:
    """The tokens of the file at ``path``.

    Raises:
        TokensFileError: the file is missing, not JSON, or a token is malformed (the message
            names the file, the token's index and the field).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TokensFileError(path, "", f"cannot read the tokens file ({exc})") from exc
    return parse_tokens(text, path)


def parse_tokens(text: str, path: Path | str = "<tokens>") -> list[TokenRecord]:
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise TokensFileError(path, "", f"not JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise TokensFileError(path, "format", f'expected an object with "format": "{FORMAT}"')
    items = data.get("tokens")
    if not isinstance(items, list):
        raise TokensFileError(path, "tokens", "expected a list of tokens")
    records: list[TokenRecord] = []
    seen: set[str] = set()
    for index, item in enumerate(items):
        record = _record(item, path, index)
        if record.id in seen:
            raise TokensFileError(path, f"tokens[{index}].id", f"id {record.id!r} appears twice")
        seen.add(record.id)
        records.append(record)
    return records


def _record(item: Any, path: Path | str, index: int) -> TokenRecord:
    def bad(field: str, message: str) -> TokensFileError:
        return TokensFileError(path, f"tokens[{index}].{field}" if field else f"tokens[{index}]",
                               message)

    if not isinstance(item, dict):
        raise bad("", "expected an object")
    token_id = item.get("id")
    if not isinstance(token_id, str) or not _ID_RE.fullmatch(token_id):
        raise bad("id", f"expected 4 to 32 lower-case letters or digits, got {token_id!r}")
    subject, roles, robots = item.get("subject"), item.get("roles"), item.get("robots")
    if not isinstance(subject, str):
        raise bad("subject", "expected a string")
    if not isinstance(roles, list) or not all(isinstance(r, str) for r in roles):
        raise bad("roles", f"expected a list of roles ({', '.join(ROLES)})")
    if robots is not None and (
        not isinstance(robots, list) or not all(isinstance(r, str) for r in robots)
    ):
        raise bad("robots", "expected null or a list of robot ids")
    checks: list[tuple[str, Callable[[Any], None], Any]] = [
        ("subject", _check_subject, subject), ("roles", _check_roles, roles),
        ("robots", _check_robots, robots),
    ]
    for field, check, value in checks:
        if value is None:
            continue
        try:
            check(value)
        except TokenInputError as exc:
            raise bad(field, str(exc)) from exc
    digest = item.get("hash")
    if not isinstance(digest, str) or not _HASH_RE.fullmatch(digest):
        raise bad("hash", "expected sha256: and 64 lower-case hex digits")
    created = item.get("created")
    if not isinstance(created, str):
        raise bad("created", "expected an ISO 8601 time")
    try:
        datetime.fromisoformat(created)
    except ValueError as exc:
        raise bad("created", f"expected an ISO 8601 time, got {created!r}") from exc
    rate = item.get("rate")
    if rate is not None and (
        isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 < rate < float("inf")
    ):
        raise bad("rate", f"expected requests per second > 0, got {rate!r}")
    extra = set(item) - {"id", "subject", "roles", "robots", "hash", "created", "rate"}
    if extra:
        raise bad(sorted(extra)[0], "unknown field")
    return TokenRecord(token_id, subject, tuple(roles), None if robots is None else tuple(robots),
                       digest, created, None if rate is None else float(rate))


# --- writing -----------------------------------------------------------------------------------


def update_tokens(
    path: Path, change: Callable[[list[TokenRecord]], list[TokenRecord]]
) -> list[TokenRecord]:
    """Read the tokens file (none yet: no tokens), apply ``change`` and write the result, with
    an exclusive lock held throughout, so two ``slipkb token add`` at once both land.

    The lock is a file beside (``.NAME.lock``, kept): the tokens file itself is replaced by
    a rename, so a lock on it would guard an inode that is gone. Returns what was written.
    """
    folder = path.parent if str(path.parent) else Path(".")
    lock = os.open(folder / f".{path.name}.lock", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        records = change(read_tokens(path) if path.exists() else [])
        write_tokens(path, records)
        return records
    finally:
        os.close(lock)  # releases the lock


def write_tokens(path: Path, records: Iterable[TokenRecord]) -> None:
    """Replace the tokens file with ``records``, atomically, readable by its owner only."""
    data = {"format": FORMAT, "tokens": [r.to_json() for r in records]}
    text = json.dumps(data, indent=2) + "\n"
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            os.fchmod(out.fileno(), 0o600)  # before any secret-derived byte is written
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # The rename itself survives a crash once the folder is synced.
    with contextlib.suppress(OSError):
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
