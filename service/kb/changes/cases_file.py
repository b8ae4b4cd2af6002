"""``rules/cases.toml`` edited as text: new ``[[case]]`` tables are appended, nothing else moves.

The engine reads the file (``slipkb.service.engine.cases``, a layer above); here it is only
parsed for the names of its cases, so a new case cannot take one, and written back with the
existing text (comments included) unchanged in front.
"""

from __future__ import annotations

import json
import os
import re
import tomllib
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem
from slipkb.service.kb.changes.models import AddCase
from slipkb.service.kb.files import read_kb_text

_TABLE = re.compile(r"^[ \t]*\[\[case\]\][ \t]*(?:#.*)?$", re.MULTILINE)


def _names_case(table: str, name: str) -> bool:
    line = rf'^\s*name\s*=\s*"{re.escape(name)}"\s*(?:#.*)?$'
    return re.search(line, table, re.MULTILINE) is not None


#: A case's detector or controller when nothing may be selected (the engine's ``cases.NONE``).
NONE = "none"


class CasesFile:
    """The cases file of one knowledge base, as it is and with the cases appended so far.

    Attributes:
        key: The file's path relative to the knowledge-base folder (``rules/cases.toml``).
    """

    def __init__(self, path: Path, key: str) -> None:
        self.key = key
        self._path = path
        self._text: str | None = None  # read on first use: most changes leave the file alone
        self._added: list[str] = []
        self._removed = False
        self._names: set[str] = set()

    def names(self) -> set[str]:
        """The names of the cases in the file and of those appended."""
        self._read()
        return self._names

    def append(self, case: AddCase) -> None:
        """Append ``case`` as a ``[[case]]`` table, keys in the file's order."""
        self._read()
        fields: list[tuple[str, str | list[str] | None]] = [
            ("name", case.name),
            ("strategy", case.strategy),
            ("motion", case.motion),
            ("task", case.task),
            ("sensors", case.sensors),
            ("detector", case.detector),
            ("controller", case.controller),
        ]
        # Every value is an identifier (or a strategy spec), and a JSON string of one is a
        # TOML basic string of it; a JSON list of them is a TOML array.
        lines = ["[[case]]"] + [f"{k} = {json.dumps(v)}" for k, v in fields if v is not None]
        self._added.append("\n".join(lines) + "\n")
        self._names.add(case.name)

    def remove(self, name: str) -> bool:
        """Take the ``[[case]]`` table named ``name`` out (its lines, up to the next table);
        False when there is none."""
        self._read()
        for i, table in enumerate(self._added):
            if _names_case(table, name):
                del self._added[i]
                self._names.discard(name)
                return True
        text = self._text or ""
        starts = [m.start() for m in _TABLE.finditer(text)]
        for start, end in zip(starts, [*starts[1:], len(text)], strict=True):
            if _names_case(text[start:end], name):
                self._text = text[:start] + text[end:]
                self._names.discard(name)
                self._removed = True
                return True
        return False

    def changed(self) -> bytes | None:
        """The new text, or None when no case was appended or removed."""
        if not self._added and not self._removed:
            return None
        text = self._text or ""
        if text and not text.endswith("\n"):
            text += "\n"
        return (text + "".join(f"\n{table}" for table in self._added)).encode("utf-8")

    def _read(self) -> None:
        if self._text is not None:
            return
        try:
            text = (read_kb_text(self._path, self._path.parent)
                    if os.path.lexists(self._path) else "")
            data = tomllib.loads(text)
        except KnowledgeBaseError:
            raise
        except (OSError, UnicodeDecodeError) as exc:
            raise KnowledgeBaseError(
                [Problem("cases", f"cannot read the current file: {exc}", file=self.key)]
            ) from exc
        except tomllib.TOMLDecodeError as exc:
            raise KnowledgeBaseError(
                [
                    Problem(
                        "cases",
                        f"the current file is not valid TOML: {exc}",
                        file=self.key,
                        line=getattr(exc, "lineno", None),
                    )
                ]
            ) from exc
        cases = data.get("case", [])
        self._text = text
        # A malformed case (no name, not a table) is the gate's to report, not a name here.
        self._names = (
            {c["name"] for c in cases if isinstance(c, dict) and isinstance(c.get("name"), str)}
            if isinstance(cases, list)
            else set()
        )
