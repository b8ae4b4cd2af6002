"""A checked knowledge base kept on disk, so an unchanged one is not read and checked again.

``slipkb decide`` on an unchanged knowledge base, and a restarted ``slipkb serve``, skip the
Turtle parsing, SHACL, extraction and the strategies' checks: what passed the gate once is
read back from a JSON file. The file is found by the knowledge base's content hash (its Turtle
and rules files) and a fingerprint of the slipkb code that checks them (its version and the
size and time of its source files), so a changed file or another slipkb reads and checks the
knowledge base again. A cache file is data, never trusted code:

* JSON, not pickle: reading it can only build the value classes of ``slipkb.ontology.model``
  named in :data:`_CLASSES`, with the fields they declare;
* it carries the sha256 of its own payload; a truncated, edited or foreign file, or one that
  does not decode into a knowledge base, is ignored (and replaced by the next full load);
* it is written to a temporary file and renamed, so a reader never sees half a file.

The cache lives in ``$SLIPKB_CACHE_DIR``, else ``$XDG_CACHE_HOME/slipkb``, else
``~/.cache/slipkb``; a folder that cannot be written only means no cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

from slipkb.ontology import model
from slipkb.ontology.model import KnowledgeBase

log = logging.getLogger(__name__)

FORMAT = "slipkb-kb-cache/1"
#: Cache files kept (the newest); each is one knowledge base for one slipkb.
KEEP = 16

#: The only classes a cache file may build.
_CLASSES: Mapping[str, type] = MappingProxyType(
    {
        cls.__name__: cls
        for cls in (
            model.DataType,
            model.Port,
            model.Component,
            model.Connection,
            model.Pad,
            model.Sensor,
            model.Ranking,
            model.Detector,
            model.Controller,
            model.MotionContext,
            model.MotionArbitration,
            model.TaskContext,
            model.Domain,
            model.Prototype,
            model.ConceptualSpace,
            model.Robot,
            model.SourceFile,
            model.KnowledgeBase,
        )
    }
)


@dataclasses.dataclass(frozen=True)
class Cached:
    """A knowledge base that passed the gate, and the strategies that passed their checks."""

    kb: KnowledgeBase
    checked: tuple[str, ...]


def cache_dir() -> Path:
    """Where cache files go (see the module docstring)."""
    given = os.environ.get("SLIPKB_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "slipkb"


def read(kb_hash: str) -> Cached | None:
    """The cached knowledge base of ``kb_hash`` for this slipkb, or None (absent or unusable)."""
    path = _path(kb_hash)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None
    try:
        document = json.loads(text)
        payload = document["payload"]
        if (
            document.get("format") != FORMAT
            or document.get("digest") != _digest(payload)
            or payload.get("kb_hash") != kb_hash
            or payload.get("code") != code_fingerprint()
        ):
            raise ValueError("not this knowledge base's cache for this slipkb")
        kb = _decode(payload["kb"])
        checked = tuple(str(name) for name in payload["checked"])
        if not isinstance(kb, KnowledgeBase):
            raise ValueError("the payload is not a knowledge base")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        log.info("ignoring the knowledge-base cache %s: %s", path, exc)
        return None
    return Cached(kb, checked)


def write(kb_hash: str, kb: KnowledgeBase, checked: Iterable[str]) -> None:
    """Keep ``kb`` (which passed the gate) for the next load; failing to write is not an error."""
    payload = {
        "kb_hash": kb_hash,
        "code": code_fingerprint(),
        "checked": sorted(set(checked)),
        "kb": _encode(kb),
    }
    document = {"format": FORMAT, "digest": _digest(payload), "payload": payload}
    path = _path(kb_hash)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                json.dump(document, out, separators=(",", ":"))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(path)
    except OSError as exc:
        log.info("not caching the knowledge base in %s: %s", path.parent, exc)


def _prune(written: Path) -> None:
    """Keep ``written`` and the newest of the others, :data:`KEEP` files in all (old knowledge
    bases and old slipkb versions would otherwise pile up)."""
    others = [f for f in written.parent.glob("kb-*.json") if f != written]
    others.sort(key=lambda f: f.stat().st_mtime_ns, reverse=True)
    for old in others[KEEP - 1 :]:
        old.unlink(missing_ok=True)


@cache
def code_fingerprint() -> str:
    """slipkb's version and the size and time of the source files that check a knowledge base."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        parts = [version("slipkb")]
    except PackageNotFoundError:  # pragma: no cover - running from a plain checkout
        parts = ["unknown"]
    import slipkb.service

    for folder in (
        Path(model.__file__).resolve().parent,
        Path(slipkb.service.__file__).resolve().parent,
    ):
        for path in sorted(folder.rglob("*.py")):
            stat = path.stat()
            parts.append(f"{path.relative_to(folder.parent)}:{stat.st_size}:{stat.st_mtime_ns}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _path(kb_hash: str) -> Path:
    return cache_dir() / f"kb-{kb_hash}-{code_fingerprint()}.json"


def _digest(payload: Any) -> str:
    return hashlib.sha256(
        json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def _encode(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            "@": type(value).__name__,
            **{f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value)},
        }
    if isinstance(value, tuple):
        return {"@t": [_encode(v) for v in value]}
    if isinstance(value, frozenset):
        return {"@f": sorted(_encode(v) for v in value)}
    if isinstance(value, Mapping):
        return {"@m": [[str(k), _encode(v)] for k, v in value.items()]}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot cache a {type(value).__name__}")


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if "@" in value:
            cls = _CLASSES[value["@"]]  # KeyError: a class a cache may not build
            fields = {f.name for f in dataclasses.fields(cls)}
            given = {k: v for k, v in value.items() if k != "@"}
            if set(given) != fields:
                raise ValueError(f"{value['@']} with fields {sorted(given)}")
            return cls(**{k: _decode(v) for k, v in given.items()})
        if set(value) == {"@t"}:
            return tuple(_decode(v) for v in value["@t"])
        if set(value) == {"@f"}:
            return frozenset(_decode(v) for v in value["@f"])
        if set(value) == {"@m"}:
            return MappingProxyType({str(k): _decode(v) for k, v in value["@m"]})
        raise ValueError(f"an object with keys {sorted(value)[:5]}")
    if isinstance(value, list):
        raise ValueError("a bare list")
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise ValueError(f"a {type(value).__name__}")  # pragma: no cover - json gives no others
