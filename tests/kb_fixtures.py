"""Knowledge-base fixtures for the engine tests.

* :func:`paper_kb` (from :mod:`slipkb.service.kb.synthetic`) is the paper's knowledge base
  built by hand as values, so rules and engine can be tested apart from the Turtle files;
* :func:`copy_kb` copies the shipped ``ontology/`` and ``rules/`` to a temporary folder and
  :func:`edit` changes one file's text there, for the broken-knowledge-base tests.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.synthetic import paper_kb

__all__ = ["append", "copy_kb", "edit", "paper_kb"]


def copy_kb(tmp_path: Path) -> Path:
    """Copy the shipped knowledge base (``ontology/`` and ``rules/``) into ``tmp_path/kb``."""
    shipped = kb_paths(None)
    root = tmp_path / "kb"
    for source, name in ((shipped.ontology_dir, "ontology"), (shipped.rules_dir, "rules")):
        shutil.copytree(source, root / name, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    return root


def edit(path: Path, old: str, new: str, *, count: int = 1) -> None:
    """Replace ``old`` by ``new`` in a file of a copied knowledge base (``old`` must occur)."""
    text = path.read_text(encoding="utf-8")
    if old not in text:
        raise AssertionError(f"{old!r} not found in {path}; the fixture is out of date")
    path.write_text(text.replace(old, new, count), encoding="utf-8")


def append(path: Path, text: str) -> None:
    """Append ``text`` to a file of a copied knowledge base."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(text)
