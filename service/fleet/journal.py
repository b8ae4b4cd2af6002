"""The hub's changes on their way to the robot store, in order, off the event loop.

The hub changes a robot in memory at once (nothing it does awaits) and hands the change to
the :class:`Journal`; whoever answers for the change awaits :meth:`Journal.flush` before it
answers, so an acknowledged change is committed. With a store that writes to disk the
journal keeps one writer thread: one thread keeps the order of the changes (of every robot,
so of each robot's too), and it takes every change waiting at once as one transaction (group
commit), so a burst of changes shares one fsync instead of queueing behind one each. A
store in memory is applied inline, with no thread at all.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
from concurrent.futures import Future

from slipkb.service.fleet.robot_store import Change, RobotStore

log = logging.getLogger(__name__)

#: Changes committed in one transaction at most (a bound on one transaction's time).
MAX_BATCH = 512


class Journal:
    """Applies the hub's changes to ``store`` in the order they were made.

    Args:
        store: where the changes go.
        thread: apply them in a writer thread (a store on disk); False applies them at once,
            in the caller's thread (a store in memory, which cannot block).
    """

    def __init__(self, store: RobotStore, *, thread: bool) -> None:
        self.store = store
        self._last: Future[None] | None = None
        self._queue: queue.SimpleQueue[tuple[Change, Future[None]] | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        if thread:
            self._thread = threading.Thread(target=self._run, name="slipkb-robot-store",
                                            daemon=True)
            self._thread.start()

    def write(self, change: Change) -> None:
        """Queue ``change`` after every change written before it."""
        if self._thread is None:
            self.store.apply([change])
            return
        done: Future[None] = Future()
        self._last = done
        self._queue.put((change, done))

    async def flush(self) -> None:
        """Return once every change written so far is committed.

        Raises:
            OSError | sqlite3.Error | StoreUnavailable: the store could not commit the newest
                of them.
        """
        last = self._last
        if last is not None and not last.done():
            await asyncio.wrap_future(last)
        elif last is not None:
            last.result()

    def close(self) -> None:
        """Commit what is queued, stop the writer and close the store."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        self.store.close()

    def _run(self) -> None:
        stop = False
        while not stop:
            item = self._queue.get()
            batch = []
            while item is not None:
                batch.append(item)
                if len(batch) >= MAX_BATCH:
                    break
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
            stop = item is None
            if not batch:
                continue
            try:
                self.store.apply([change for change, _ in batch])
            except BaseException as exc:  # every waiter learns it; the next batch tries again
                log.exception("could not save %d robot change(s)", len(batch))
                for _, done in batch:
                    done.set_exception(exc)
                continue
            for _, done in batch:
                done.set_result(None)
