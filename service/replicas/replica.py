"""This process as one replica: the other replicas' news applied to its hub and editor.

What another replica commits arrives as news on the bus (:mod:`.bus`), in the listener's
thread; the rows are read there (blocking is fine off the event loop) and the change is
applied on the event loop, where the hub lives, in the order the news came:

* ``robots`` -- rows of robots changed (registered, task, commanded motion, removed, worker
  moved): each robot's stored state is applied (:meth:`Hub.apply_stored`), so a task set
  through replica A reaches the worker on replica B;
* ``revision`` -- a knowledge-base revision was committed: its files are loaded into a
  snapshot (from the disk cache of checked knowledge bases when another replica on this
  machine loaded it already) and swapped in for every robot at once, so no decision here
  mixes two revisions, and revision N is served only once it is committed;
* ``strategy`` -- the fleet's selection strategy was swapped;
* ``tokens`` -- a token was added or revoked.

This replica's own news come back too and are applied like any other: the rows equal what
it holds, so nothing changes, and a change of its own that another replica overwrote a
moment later ends up as the store has it.

After the store was lost and is back, everything is read again (:meth:`catch_up`).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from slipkb.ontology.errors import SlipkbError
from slipkb.ontology.events import RevisionEvent
from slipkb.ontology.model import Decider
from slipkb.service.fleet.hub import Hub
from slipkb.service.fleet.robot_store import StoredRobot
from slipkb.service.replicas.bus import Bus, News
from slipkb.service.replicas.database import StoreUnavailable
from slipkb.service.replicas.revision_store import PostgresRevisionStore
from slipkb.service.replicas.robot_store import PostgresRobotStore
from slipkb.service.replicas.strategy import SharedStrategy

log = logging.getLogger(__name__)

#: A robot registered here this recently is kept by a catch-up that does not see it yet
#: (its row may be on its way to the store).
_IN_FLIGHT_SECONDS = 5.0


class Reloadable(Protocol):
    def reload(self) -> object: ...


class Replica:
    """Applies the other replicas' news to ``hub`` (see the module).

    Args:
        name: this replica's name.
        url: the shared store.
        hub: this process's robots.
        loop: the event loop the hub runs on.
        robots: the shared robot store (read in the listener's thread).
        revisions: the shared history (None: no edits in this deployment).
        load_revision: the snapshot of revision ``n`` (called in the listener's thread).
        strategy: the fleet's shared strategy.
        tokens: reloaded on ``tokens`` news (None: no tokens).
        public_url: where this replica answers, shown to the others.
    """

    def __init__(
        self,
        name: str,
        url: str,
        hub: Hub,
        loop: asyncio.AbstractEventLoop,
        *,
        robots: PostgresRobotStore,
        revisions: PostgresRevisionStore | None,
        load_revision: Callable[[int], Decider],
        strategy: SharedStrategy,
        tokens: Reloadable | None = None,
        public_url: str | None = None,
    ) -> None:
        self.name, self.url = name, url
        self._hub, self._loop = hub, loop
        self._robots, self._revisions = robots, revisions
        self._load_revision = load_revision
        self._strategy, self._tokens = strategy, tokens
        self.bus = Bus(url, name, deliver=self._news, on_state=self._state,
                       on_gone=self._gone, public_url=public_url)
        self._gone_seen: frozenset[str] = frozenset()
        #: Revisions this replica could not serve (a robot here is in a context it lacks).
        self.refused: dict[int, str] = {}

    @property
    def available(self) -> bool:
        """Whether the shared store is reachable now (writes are refused while it is not)."""
        return self.bus.available

    def start(self) -> None:
        self.bus.start()

    def close(self) -> None:
        self.bus.close()

    # --- in the listener's thread --------------------------------------------------------------

    def _state(self, up: bool) -> None:
        if up:
            self.catch_up()

    def _gone(self, replicas: frozenset[str]) -> None:
        if replicas != self._gone_seen:
            self._gone_seen = replicas
            if replicas:
                log.warning("replicas not seen for a while (their workers shown as gone): %s",
                            ", ".join(sorted(replicas)))
                self._on_loop(self._hub.forget_workers_of, replicas)

    def _news(self, news: News) -> None:
        kind = news.get("kind")
        try:
            if kind == "robots":
                names = news.get("robots")
                if news.get("all") or not isinstance(names, list):
                    self.catch_up()
                else:
                    rows = self._robots.read([str(n) for n in names])
                    self._on_loop(self._apply_robots, rows)
            elif kind == "revision":
                self._revision(int(news.get("number") or 0) or None)
            elif kind == "strategy":
                strategy = news.get("strategy") or self._strategy.get()
                if strategy:
                    self._on_loop(self._swap_strategy, str(strategy))
            elif kind == "tokens" and self._tokens is not None:
                self._tokens.reload()
        except StoreUnavailable as exc:
            # The bus notices too and catches up once the store is back.
            log.warning("could not read the news %s: %s", kind, exc)

    def catch_up(self) -> None:
        """Read everything again: every robot, the newest revision, the strategy.

        Raises:
            StoreUnavailable: the store went away meanwhile (the bus tries again).
        """
        started = time.time()
        try:
            rows = {r.robot: r for r in self._robots.load()}
            strategy = self._strategy.get()
            if self._tokens is not None:
                self._tokens.reload()  # a token removed while this replica was cut off
            self._on_loop(self._apply_all, rows, started)
            self._revision(None)
        except StoreUnavailable as exc:
            log.warning("could not catch up with the shared store: %s", exc)
            raise
        if strategy:
            self._on_loop(self._swap_strategy, strategy)

    def _revision(self, number: int | None) -> None:
        if self._revisions is None:
            return
        self._revisions.refresh()  # the shared history learns what the others committed
        head = self._revisions.head() if number is None else self._revisions.get(number)
        current = self._hub.snapshot.kb_revision or 0
        if head.number <= current:
            return
        # Only the newest is loaded: one that came after the news loads it here already.
        head = self._revisions.head()
        try:
            snapshot = self._load_revision(head.number)
        except SlipkbError as exc:
            self.refused[head.number] = str(exc)
            log.error("revision %d cannot be served here: %s", head.number, exc)
            return
        self._on_loop(self._swap_revision, snapshot, head.to_json())

    def _on_loop(self, function: Callable[..., None], *args: object) -> None:
        def run() -> None:
            try:
                function(*args)
            except Exception:
                log.exception("could not apply another replica's change")

        self._loop.call_soon_threadsafe(run)

    # --- on the event loop ---------------------------------------------------------------------

    def _apply_robots(self, rows: Mapping[str, StoredRobot | None]) -> None:
        for name, stored in rows.items():
            self._hub.apply_stored(name, stored)

    def _apply_all(self, rows: Mapping[str, StoredRobot], started: float) -> None:
        for name, stored in rows.items():
            self._hub.apply_stored(name, stored)
        for state in self._hub.robots():
            recent = state.registered is not None and state.registered > (
                started - _IN_FLIGHT_SECONDS)
            if state.name not in rows and not recent:
                self._hub.apply_stored(state.name, None)

    def _swap_revision(self, snapshot: Decider, revision: dict[str, Any]) -> None:
        current = self._hub.snapshot
        if (current.kb_revision or 0) >= (snapshot.kb_revision or 0):
            return  # a newer one came first
        try:
            pushed = self._hub.swap_snapshot(snapshot)
        except SlipkbError as exc:
            number = int(snapshot.kb_revision or 0)
            self.refused[number] = str(exc)
            log.error("revision %d cannot be served here: %s", number, exc)
            return
        self.refused.pop(int(snapshot.kb_revision or 0), None)
        log.info("revision %s from another replica (%s)", snapshot.kb_revision,
                 snapshot.kb_hash)
        self._hub.announce("revision", RevisionEvent(
            applied=True, dry_run=False, kb_revision=snapshot.kb_revision,
            kb_hash=snapshot.kb_hash, previous={"kb_revision": current.kb_revision,
                                                 "kb_hash": current.kb_hash},
            revision=revision, impact={}, pushed=list(pushed),
        ).payload())

    def _swap_strategy(self, strategy: str) -> None:
        if strategy != self._hub.strategy:
            try:
                self._hub.set_strategy(strategy)
            except SlipkbError as exc:
                log.error("strategy %r from another replica cannot be used here: %s",
                          strategy, exc)
