"""The shared state of applying edits: the files, name look-ups, and located Problems.

A Problem of edit N is located by the edit's field: its ``subject`` is ``changes.N.field``
(so ``Problem.location()`` is that), its ``check`` says what was wrong (``unknown_name``,
``no_ranking``, ``name_taken``, ``value_type``, ...) and its message what is valid.
"""

from __future__ import annotations

from collections.abc import Mapping

from rdflib.term import Node, URIRef
from slipkb.ontology.errors import Problem
from slipkb.service.kb.changes.cases_file import CasesFile
from slipkb.service.kb.changes.turtle import TurtleFiles
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP

#: How many valid names a message lists.
SHOWN_NAMES = 20

_DETECTORS = (SLIP.SlipDetector, SLIP.PerceptionGraph)
_COMPONENTS = (SLIP.Sensor, SLIP.SensorComponent, SLIP.ProcessingComponent)


class Editor:
    """The files being edited, and the Problems of the edits that cannot be made.

    Attributes:
        files: The Turtle data files, one graph each.
        cases: ``rules/cases.toml``.
        problems: Every Problem so far, in the order of the edits.
    """

    def __init__(self, files: TurtleFiles, cases: CasesFile) -> None:
        self.files = files
        self.cases = cases
        self.problems: list[Problem] = []
        self._index = 0
        self._start = 0  # len(problems) when the current edit began

    def start(self, index: int) -> None:
        """Begin edit number ``index``: its Problems are located under ``changes.<index>``."""
        self._index, self._start = index, len(self.problems)

    # --- problems and names ----------------------------------------------------------------

    def fail(self, field: str, check: str, message: str) -> None:
        """A Problem of the current edit, located by its field (``changes.2.detector``)."""
        self.problems.append(
            Problem(check=check, message=message, subject=f"changes.{self._index}.{field}")
        )

    def ok(self) -> bool:
        """Whether the current edit has no Problem so far."""
        return len(self.problems) == self._start

    def lookup(
        self, field: str, kind: str, name: str, known: Mapping[str, URIRef]
    ) -> URIRef | None:
        """The IRI of ``name`` among ``known``, or None with an unknown-name Problem."""
        if name in known:
            return known[name]
        self.fail(field, "unknown_name", f"unknown {kind} {name!r}; valid: {listed(known)}")
        return None

    def names(self) -> dict[str, dict[str, URIRef]]:
        """The named things of the files as they are now (earlier edits included), by kind."""
        files = self.files
        return {
            "detector": files.instances(*_DETECTORS),
            "controller": files.instances(SLIP.GraspController),
            "motion": files.instances(SLIP.MotionContext),
            "task": files.instances(SLIP.TaskContext),
            "sensor": files.instances(SLIP.Sensor),
            "component": files.instances(*_COMPONENTS),
        }

    def fresh(self, namespace: str, name: str) -> URIRef:
        """``namespace + name``, numbered (``_2``, ``_3``, ...) if that IRI is in use."""
        node, n = URIRef(namespace + name), 1
        while self.files.used(node):
            n += 1
            node = URIRef(f"{namespace}{name}_{n}")
        return node


# --- messages and names ---------------------------------------------------------------------


def namespace(node: Node) -> str:
    """The IRI of ``node`` without its local name (``https://slipkb.org/cob3#``)."""
    text = str(node)
    return text[: len(text) - len(local_name(text))]


def listed(names: Mapping[str, object]) -> str:
    """The names, sorted, for a message: the first :data:`SHOWN_NAMES` and how many more."""
    shown = sorted(names)
    more = len(shown) - SHOWN_NAMES
    text = ", ".join(shown[:SHOWN_NAMES]) or "(none)"
    return f"{text}, ... ({more} more)" if more > 0 else text


def article(kind: str) -> str:
    """``a number``, ``an integer``."""
    return ("an " if kind[0] in "aeiou" else "a ") + kind
