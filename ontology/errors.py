"""Every error slipkb raises on purpose, under one root.

::

    SlipkbError                     the root; the CLI prints these as one message (exit 2)
    ├── KnowledgeBaseError          one or more located Problems (file and line, or subject IRI)
    │   └── RuleError               an ASP program clingo refused, unsafe, or over its budget
    ├── UnknownNameError            a name the knowledge base does not have (lists the valid ones)
    │   └── UnknownNamesError       every unknown name of one query, located (motion, sensors.2)
    ├── SignalError                 an array of the wrong shape, or with NaN/infinite readings
    ├── ParameterError              a detector or motion-monitor parameter (names it)
    ├── ControllerError             a grasp controller's parameter or input (names it)
    ├── WorldError                  a simulated-world script or option (says what is valid)
    ├── RecordingError              a recording that cannot be read (file, topic, message index)
    │   ├── LabelError              a ground-truth label that names no known action
    │   └── CsvError                a CSV recording's cell or header (file, line, column)
    ├── WorkerError                 a worker that cannot start or go on (source, lifecycle)
    ├── ProtocolViolation           a worker broke the push-channel contract (closed with 1008)
    ├── ChannelTaken                a robot's worker channel is held with another token (4409)
    ├── CapacityError               a bounded room of the service is full (says the bound)
    └── ClientError                 (slipkb.clients.errors) what the planner client could not do

Messages say what was wrong, where (file and line, subject IRI, topic and message index, or
the parameter's name) and what is valid. Foreign errors (rdflib, clingo, owlready2, rosbags,
httpx) are translated at the boundary with ``raise ... from``. Subclasses that are also a
``ValueError`` or ``LookupError`` stay catchable as those by code that does not know slipkb.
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


@dataclass(frozen=True)
class BadName:
    """One name of a query that the knowledge base does not have, located by the query's field.

    ``field`` is the field as a request spells it (``motion``, ``task``, ``sensors.2``: the
    index in the sensors as given), ``kind`` what the name should be (``motion context``,
    ``task context``, ``sensor``), ``valid`` the names the knowledge base has, sorted.
    """

    field: str
    kind: str
    name: str
    valid: tuple[str, ...]

    @property
    def message(self) -> str:
        return f"unknown {self.kind} {self.name!r}"

    def __str__(self) -> str:
        return f"{self.message}; valid: {', '.join(self.valid) or '(none)'}"


class UnknownNamesError(UnknownNameError):
    """Every unknown name of one query (motion, task, sensors) at once, in ``names``.

    Raised by the snapshot's one name check, so a planner, a worker and ``POST /v1/decide``
    hear the same thing about the same query. ``kind``, ``name`` and ``valid`` are those of the
    first bad name, and the message of a single bad name is exactly that of
    :class:`UnknownNameError`, so code that handles one unknown name needs no change.
    """

    def __init__(self, names: Iterable[BadName]) -> None:
        self.names = tuple(names)
        if not self.names:
            raise ValueError("UnknownNamesError needs at least one bad name")
        first = self.names[0]
        super().__init__(first.kind, first.name, first.valid)
        # One line per bad name, like KnowledgeBaseError's problems.
        self.args = ("\n".join(str(n) for n in self.names),)


class SignalError(SlipkbError, ValueError):
    """Input arrays that the detectors cannot use: says which array, its shape, what is valid."""


class ParameterError(SlipkbError, ValueError):
    """A parameter that is missing or out of range; the message names detector and parameter."""


class ControllerError(SlipkbError, ValueError):
    """A grasp controller that cannot be built or fed (unknown name, bad parameter or input)."""


class WorldError(SlipkbError, ValueError):
    """A simulated-world script, sensor stop or option that is not valid (lists what is)."""


class RecordingError(SlipkbError):
    """A recording problem, located by file, topic and message index where known."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        topic: str | None = None,
        index: int | None = None,
    ) -> None:
        self.file = file
        self.topic = topic
        self.index = index
        where = ", ".join(
            part
            for part in (
                file,
                f"topic {topic}" if topic else None,
                f"message {index}" if index is not None else None,
            )
            if part
        )
        super().__init__(f"{where}: {message}" if where else message)


class LabelError(RecordingError):
    """A label on the ground-truth topic that names no known action."""


class CsvError(RecordingError):
    """A CSV recording that cannot be read, located by file, line (1-based) and column."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: str | None = None,
    ) -> None:
        self.line = line
        self.column = column
        where = ", ".join(
            part
            for part in (
                f"line {line}" if line is not None else None,
                f"column {column}" if column is not None else None,
            )
            if part
        )
        super().__init__(f"{where}: {message}" if where else message, file=file)


class WorkerError(SlipkbError):
    """A worker cannot start or go on: bad source spec, lifecycle misuse, unusable decision."""


class ProtocolViolation(SlipkbError):
    """A worker broke the push-channel contract (the connection is closed with code 1008)."""


class ChannelTaken(SlipkbError):
    """A robot's worker channel is held by a connection with another token (close 4409)."""


class CapacityError(SlipkbError):
    """A bounded room of the service is full (event streams open at once); says the bound.

    Nothing was changed; the caller may try again once others have left (HTTP answers 503).
    """
