"""Opening everything a replica keeps in the shared store, in one place.

A replica keeps in PostgreSQL what another replica must see: the robots (registrations,
tasks, commanded motions, which replica holds each worker), the knowledge base's revisions
with their files, and the fleet's strategy. What only this process needs -- the decision
tables, the disk cache of checked knowledge bases, the worker channels -- stays local.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from pathlib import Path

from slipkb.ontology.model import Decider
from slipkb.service.editing.editor import Gate
from slipkb.service.editing.history import snapshot_of
from slipkb.service.engine.limits import EngineLimits
from slipkb.service.replicas.history import open_shared_history
from slipkb.service.replicas.revision_store import PostgresRevisionStore
from slipkb.service.replicas.robot_store import PostgresRobotStore
from slipkb.service.replicas.strategy import SharedStrategy


@dataclass
class SharedStores:
    """The shared stores of replica ``replica`` on ``url``, open."""

    url: str
    replica: str
    robots: PostgresRobotStore
    revisions: PostgresRevisionStore
    #: The newest revision's snapshot at the time of opening.
    snapshot: Decider
    strategy: SharedStrategy
    limits: EngineLimits | None = None

    def load_revision(self, number: int) -> Decider:
        """The snapshot of revision ``number`` (checked when it was committed; a content a
        replica on this machine loaded already comes from the disk cache)."""
        return snapshot_of(self.revisions.files(number), self.limits).at_revision(number)

    def close(self) -> None:
        self.revisions.close()


def default_name(port: int) -> str:
    """A replica's name when none is given: ``HOST-PORT``."""
    return f"{socket.gethostname()}-{port}"[:64]


def open_shared(
    url: str, replica: str, kb_dir: Path | None, gate: Gate, limits: EngineLimits | None
) -> SharedStores:
    """Open (and on an empty database, create) the shared stores of ``url``.

    An empty database gets ``kb_dir`` (or the packaged knowledge base) as revision 1, once
    it passes ``gate``; a database with revisions serves its newest.

    Raises:
        StoreUnavailable: the store cannot be reached or is of a newer slipkb.
        KnowledgeBaseError: the first revision fails the gate.
    """
    strategy = SharedStrategy(url, replica)
    revisions, snapshot = open_shared_history(url, replica, kb_dir, gate, limits=limits)
    assert isinstance(revisions, PostgresRevisionStore)
    try:
        robots = PostgresRobotStore(url, replica)
    except BaseException:
        revisions.close()
        raise
    return SharedStores(url, replica, robots, revisions, snapshot, strategy, limits)
