"""Errors of the knowledge-base engine.

::

    SlipkbError
    ├── KnowledgeBaseError      one or more located Problems (Turtle, SHACL, ASP, OWL)
    │   └── RuleError           an ASP program that clingo refused or that is unsafe
    └── UnknownNameError        a name that is not in the knowledge base (lists the valid ones)

Messages say what was wrong, where (file and line, or subject IRI) and what is valid.
Foreign errors (rdflib, clingo, owlready2) are translated at the boundary with ``raise ... from``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


class SlipkbError(Exception):
    """Base of every error slipkb raises on purpose."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a knowledge base, located as precisely as the check allows.

    ``check`` names the check that found it (``turtle``, ``shacl``, ``port_type``, ``cycle``,
    ``coverage``, ``duplicate_rank``, ``unknown_context``, ``asp_syntax``, ``owl``, ...).
    """

    check: str
    message: str
    file: str | None = None
    line: int | None = None
    subject: str | None = None

    def location(self) -> str:
        if self.file and self.line:
            return f"{self.file}:{self.line}"
        if self.file:
            return self.file
        return self.subject or "<knowledge base>"

    def __str__(self) -> str:
        return f"{self.location()}: [{self.check}] {self.message}"


class KnowledgeBaseError(SlipkbError):
    """The knowledge base cannot go live; ``problems`` says every reason found."""

    def __init__(self, problems: Iterable[Problem]) -> None:
        self.problems = tuple(problems)
        super().__init__("\n".join(str(p) for p in self.problems) or "invalid knowledge base")


class RuleError(KnowledgeBaseError):
    """An ASP program is malformed, unsafe, or took too long to ground or solve."""


class UnknownNameError(SlipkbError, LookupError):
    """A name (strategy, context, detector, sensor, robot, ...) that is not known."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(sorted(valid))
        super().__init__(
            f"unknown {kind} {name!r}; valid: {', '.join(self.valid) or '(none)'}"
        )

    def __str__(self) -> str:  # LookupError would quote the message
        return str(self.args[0])
