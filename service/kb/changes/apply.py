"""Apply structured edits to a knowledge-base folder, returning the new file contents.

:func:`apply_changes` reads the current files, applies each edit in order and returns the new
text of every file that changed; it writes nothing. Whether the result is a consistent
knowledge base (SHACL, rules, coverage, cases) is for the caller's gate to say: this package
only refuses an edit it cannot make (an unknown name, a ranking that is not there, a name that
is taken), with a Problem located by the edit's index and field.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.kb.changes.cases_file import CasesFile
from slipkb.service.kb.changes.editor import Editor
from slipkb.service.kb.changes.edits import apply_edit
from slipkb.service.kb.changes.models import Change
from slipkb.service.kb.changes.turtle import TurtleFiles
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.writer import CASES_FILE


def apply_changes(kb_dir: Path, changes: Sequence[Change]) -> dict[str, bytes | None]:
    """Apply ``changes`` in order to the knowledge base in ``kb_dir``, in memory.

    An edited Turtle file is parsed and changed as triples, and its text is then patched
    where the triples changed (:mod:`.textpatch`): a changed rank, count, source or parameter
    value is replaced where it is written, a new ranking, prototype or task context is a new
    statement in the file's style, a removed one loses its lines; the comments and layout of
    the rest are kept, and the patch is checked to parse back to the edited triples. Only when
    the difference cannot be patched with certainty (a statement about a blank node, a
    ``_:label``, two statements sharing a line that one edit must cut, ...) is the file
    serialized back as a whole: it keeps its triples and prefixes but then **loses its
    comments and layout**. Either way the output is deterministic (the same files and edits
    give the same bytes). ``rules/cases.toml`` keeps its text;
    a new case is appended as a ``[[case]]`` table. New triples go to the file where the same
    kind of thing already is: a ranking next to that component's other rankings (else its
    definition), a prototype next to that motion's (else any) prototypes, a task context next
    to the other task contexts.

    Args:
        kb_dir: The knowledge-base folder (``ontology/*.ttl``, ``rules/``).
        changes: The edits (see :mod:`slipkb.service.kb.changes.models`).

    Returns:
        The new content of each file that changed, keyed by its path relative to ``kb_dir``
        in POSIX form (``ontology/care_o_bot3.ttl``, ``rules/cases.toml``), sorted; a value
        None would mean the file is deleted (no edit deletes one yet).

    Raises:
        KnowledgeBaseError: with every edit that cannot be made, each Problem's ``subject``
            the edit's field (``changes.2.detector``, so ``location()`` is that) and its
            message what is valid; or a current file that cannot be read.
    """
    kb_dir = Path(kb_dir)
    paths = kb_paths(kb_dir)
    cases_path = paths.rules_dir / CASES_FILE
    editor = Editor(
        TurtleFiles(kb_dir, paths.ontology_dir),
        CasesFile(cases_path, cases_path.relative_to(kb_dir).as_posix()),
    )
    for index, change in enumerate(changes):
        apply_edit(editor, index, change)
    if editor.problems:
        raise KnowledgeBaseError(editor.problems)
    changed: dict[str, bytes | None] = {**editor.files.changed()}
    cases = editor.cases.changed()
    if cases is not None:
        changed[editor.cases.key] = cases
    return dict(sorted(changed.items()))
