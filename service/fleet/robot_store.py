"""Where the registered robots are kept, behind one small interface (:class:`RobotStore`).

Only the planner's part of a robot is kept: that it is registered (since when), its task
context and the motion commanded for it (while it lasts), and which replica holds its worker
(where several share the store). Motion, sensors and what is active come back from each
worker's ``hello``, so after a restart every robot converges to the right decision without the
planner saying its tasks again.

A store is told the changes in the order the hub made them (:meth:`RobotStore.apply`, a batch
applied as a whole) and hands every robot back at start-up (:meth:`RobotStore.load`). That is
the whole interface, so a database server can take the place of the two stores here:

* :class:`MemoryRobotStore` -- a dict; what the service uses without ``--state``;
* :class:`~slipkb.service.fleet.sqlite_store.SqliteRobotStore` -- one SQLite row per robot,
  each batch one committed transaction (``--state FILE``).

:func:`load_tasks` reads the JSON task file of earlier versions (``slipkb-robot-tasks/1``),
which the SQLite store imports once.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from slipkb.ontology.errors import KnowledgeBaseError, Problem

FORMAT = "slipkb-robot-tasks/1"


@dataclass(frozen=True)
class StoredCommand:
    """A motion commanded for a robot, as a store keeps it (the hub's ``Commanded``)."""

    motion: str
    duration: float  # s
    source: str
    #: Unix time it was issued (a replica that learns it later computes what is left).
    issued: float


@dataclass(frozen=True)
class StoredRobot:
    """One registered robot as a store keeps it."""

    robot: str
    #: Unix time of its registration.
    registered: float
    task: str | None = None
    command: StoredCommand | None = None
    #: The replica whose worker channel the robot's worker is on (None: none, or one process).
    worker: str | None = None


@dataclass(frozen=True)
class Registered:
    """A robot was registered (with no task yet)."""

    robot: str
    registered: float


@dataclass(frozen=True)
class TaskSet:
    """A robot's task context changed (the robot is registered, at ``registered``, if new)."""

    robot: str
    task: str
    registered: float


@dataclass(frozen=True)
class Removed:
    """A robot was removed, with its task."""

    robot: str


@dataclass(frozen=True)
class MotionCommanded:
    """A motion was commanded for a registered robot (``command``), or its command cancelled
    (None)."""

    robot: str
    command: StoredCommand | None


@dataclass(frozen=True)
class WorkerMoved:
    """A registered robot's worker attached to ``replica``, or left it.

    A worker that left ``replica`` clears the robot's replica only while it is still
    ``replica``: a worker that moved on says hello to the next replica before the first one
    notices the old connection is gone, and that later hello must stand.
    """

    robot: str
    replica: str
    attached: bool


Change = Registered | TaskSet | Removed | MotionCommanded | WorkerMoved


class RobotStore(Protocol):
    """What keeps the registered robots between runs of the service."""

    def load(self) -> list[StoredRobot]:
        """Every robot kept, in no particular order."""
        ...

    def apply(self, changes: Sequence[Change]) -> None:
        """Apply ``changes`` in order, all or none; durable once this returns.

        Raises:
            OSError | sqlite3.Error | StoreUnavailable: nothing of ``changes`` was kept.
        """
        ...

    def close(self) -> None:
        """Release the store (after the last :meth:`apply`)."""
        ...


class MemoryRobotStore:
    """A :class:`RobotStore` in this process only: a restart forgets every robot."""

    def __init__(self, robots: Sequence[StoredRobot] = ()) -> None:
        self._robots = {r.robot: r for r in robots}

    def load(self) -> list[StoredRobot]:
        return list(self._robots.values())

    def apply(self, changes: Sequence[Change]) -> None:
        for change in changes:
            if isinstance(change, Registered):
                if change.robot not in self._robots:
                    self._robots[change.robot] = StoredRobot(change.robot, change.registered)
            elif isinstance(change, TaskSet):
                old = self._robots.get(change.robot)
                registered = old.registered if old is not None else change.registered
                self._robots[change.robot] = (
                    StoredRobot(change.robot, registered, change.task) if old is None
                    else dataclasses.replace(old, task=change.task)
                )
            elif isinstance(change, Removed):
                self._robots.pop(change.robot, None)
            elif change.robot in self._robots:  # a command or a worker of a registered robot
                old = self._robots[change.robot]
                if isinstance(change, MotionCommanded):
                    self._robots[change.robot] = dataclasses.replace(old, command=change.command)
                elif change.attached:
                    self._robots[change.robot] = dataclasses.replace(old, worker=change.replica)
                elif old.worker == change.replica:
                    self._robots[change.robot] = dataclasses.replace(old, worker=None)

    def close(self) -> None:
        pass


def load_tasks(path: Path) -> dict[str, str]:
    """The tasks of the JSON task file ``path`` of earlier versions (empty when there is none).

    Raises:
        KnowledgeBaseError: the file exists but is not a task file (says where and why).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise KnowledgeBaseError(
            [Problem("state_file", f"cannot read it: {exc}", str(path))]
        ) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise KnowledgeBaseError(
            [Problem("state_file", f"not JSON: {exc.msg}", str(path), exc.lineno)]
        ) from exc
    tasks = data.get("tasks") if isinstance(data, dict) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != FORMAT
        or not isinstance(tasks, dict)
        or not all(isinstance(k, str) and isinstance(v, str) for k, v in tasks.items())
    ):
        raise KnowledgeBaseError(
            [
                Problem(
                    "state_file",
                    f'expected {{"format": "{FORMAT}", "tasks": {{robot: task}}}}',
                    str(path),
                )
            ]
        )
    return dict(tasks)
