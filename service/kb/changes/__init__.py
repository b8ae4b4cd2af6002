"""Structured edits of a knowledge-base folder, applied in memory as new file contents.

:mod:`.models` holds the edits (a union on ``op``) and :func:`apply_changes` (:mod:`.apply`)
applies them: :mod:`.edits` says what each edit does, on an :mod:`.editor` that looks names
up and locates Problems; :mod:`.turtle` keeps one graph per Turtle file and writes it back
deterministically, as a patch of the file's own text (:mod:`.textpatch`, reading it with
:mod:`.turtle_text`) where it can, :mod:`.values` turns parameter values into RDF and
:mod:`.cases_file` appends to ``rules/cases.toml``.
"""

from slipkb.service.kb.changes.apply import apply_changes
from slipkb.service.kb.changes.edits import DEFAULT_SOURCE
from slipkb.service.kb.changes.models import (
    AddCase,
    AddMotionPrototype,
    AddTaskContext,
    Change,
    ChangeList,
    RemoveCase,
    RemoveControllerRank,
    RemoveDetectorRank,
    RemoveMotionPrototype,
    SetControllerRank,
    SetDetectorRank,
    SetParameter,
)

__all__ = [
    "DEFAULT_SOURCE",
    "AddCase",
    "AddMotionPrototype",
    "AddTaskContext",
    "Change",
    "ChangeList",
    "RemoveCase",
    "RemoveControllerRank",
    "RemoveDetectorRank",
    "RemoveMotionPrototype",
    "SetControllerRank",
    "SetDetectorRank",
    "SetParameter",
    "apply_changes",
]
