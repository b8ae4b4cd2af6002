"""Untrusted work (grounding and solving uploaded rules, parsing uploaded Turtle) in a child
process with a budget: wall-clock time, CPU time and address space.

clingo cannot interrupt grounding and rdflib cannot interrupt parsing, so a bound set in
this process could only abandon a thread that goes on eating memory and CPU; a child can be
killed. :class:`Sandbox` keeps one warm child (spawning an interpreter and importing rdflib,
pySHACL and clingo costs seconds) and runs one job at a time in it:

* **wall clock**: the parent waits for the answer at most ``wall_seconds``, then kills the
  child (``SIGKILL``) and starts a new one for the next job;
* **CPU**: before each job the child sets its soft ``RLIMIT_CPU`` to the CPU time it has used
  so far plus ``cpu_seconds`` (the limit counts the process's whole life, not one job); the
  kernel ends it with ``SIGXCPU`` when over;
* **memory**: ``RLIMIT_AS`` (``memory_bytes``), set once when the child starts, so an
  allocation over it fails (``MemoryError``, clingo's ``bad_alloc``); the child then exits
  with :data:`OUT_OF_MEMORY`, and its memory goes with it;
* **priority**: the child runs at ``nice`` ``niceness``, so the service's decisions and
  pushes get the cores first.

A job that goes over its budget is refused with a :class:`KnowledgeBaseError` of check
``sandbox`` that names what was running (the last :func:`stage` the child reported, e.g.
``grounding rules/bomb.lp``) and the budget: ``grounding rules/bomb.lp took more than 30 s:
refused; nothing changed``. A child that died any other way is replaced too.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import math
import os
import resource
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

from slipkb.ontology.errors import KnowledgeBaseError, Problem

log = logging.getLogger(__name__)

GIB = 1024**3

#: Seconds a new child may take to start and import :attr:`Sandbox.warm` (not a job's).
STARTUP_SECONDS = 120.0

#: The child's exit code when a job ran out of its address space.
OUT_OF_MEMORY = 86

#: Nothing changed: every refusal says so, since the caller keeps what it served.
NOTHING_CHANGED = "refused; nothing changed"


@dataclass(frozen=True)
class SandboxLimits:
    """One job's budget in the sandbox (settings ``sandbox_*`` of ``slipkb serve``).

    The defaults fit a 2-core, 24 GB machine: the paper's knowledge base needs about a second
    and 300 MB; HermiT's Java process (owlready2 gives it a 2000 MB heap, and inherits the
    address-space limit) needs the memory budget to stay above about 3 GiB.

    Attributes:
        wall_seconds: Wall-clock seconds one job may take.
        cpu_seconds: CPU seconds one job may use.
        memory_bytes: Address space of the child (``RLIMIT_AS``), in bytes.
        niceness: How much lower than the service the child runs.
    """

    wall_seconds: float = 30.0
    cpu_seconds: float = 30.0
    memory_bytes: int = 4 * GIB
    niceness: int = 10


def describe_bytes(n: int) -> str:
    """``4 GiB``, ``1.5 GiB``, ``512 MiB``: how a refusal states a memory budget."""
    for unit, size in (("GiB", GIB), ("MiB", 1024**2)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n} bytes"


@dataclass
class _Child:
    process: BaseProcess
    conn: Connection
    ready: bool = False  # it said it imported what it warms up with


class Sandbox:
    """One warm child process that runs jobs under :class:`SandboxLimits`.

    Jobs are module-level functions and plain (picklable) arguments; what a job returns is
    sent back pickled, and a :class:`~slipkb.ontology.errors.SlipkbError` it raises is
    raised here. Thread-safe: jobs wait for each other.
    """

    def __init__(
        self,
        limits: SandboxLimits | None = None,
        *,
        warm: tuple[str, ...] = (),
        spare: bool = False,
    ) -> None:
        self.limits = limits or SandboxLimits()
        #: Modules a new child imports before it takes a job, so that a job's budget is
        #: spent on the job, not on importing rdflib or pySHACL.
        self.warm = warm
        #: Keep a second child warm, so that the job after a refusal does not wait for a new
        #: interpreter to start (seconds at lower priority on a busy machine): bombs sent back
        #: to back are each refused within their budget.
        self.spare = spare
        self._lock = threading.Lock()
        self._child: _Child | None = None
        self._spare: _Child | None = None
        #: Children started so far (a replaced child counts): what the tests look at.
        self.started = 0

    @property
    def pid(self) -> int | None:
        """The current child's process id (None before the first job)."""
        return self._child.process.pid if self._child is not None else None

    @property
    def spare_pid(self) -> int | None:
        """The spare child's process id (None without one)."""
        return self._spare.process.pid if self._spare is not None else None

    def run(self, job: Callable[..., Any], *args: Any, what: str) -> Any:
        """Run ``job(*args)`` in the child and return its result.

        Args:
            job: A module-level function (it is pickled by name).
            args: Its arguments (pickled).
            what: What the job does, for a refusal when the child reported no stage
                (``checking the knowledge base``).

        Raises:
            KnowledgeBaseError: over the wall-clock, CPU or memory budget (check
                ``sandbox``), or the child died; and what ``job`` raised.
        """
        with self._lock:
            conn = self._ensure()
            started = time.monotonic()
            deadline = started + self.limits.wall_seconds
            stage_now = what
            kind, value = "", None
            try:
                conn.send((job, args))
                while True:
                    if not conn.poll(max(0.0, deadline - time.monotonic())):
                        self._replace()
                        raise self._refusal(
                            f"{stage_now} took more than {self.limits.wall_seconds:g} s"
                        )
                    kind, value = conn.recv()
                    if kind == "stage":
                        stage_now = value
                        continue
                    break
            except (EOFError, OSError):
                raise self._died(stage_now) from None
            if kind == "replace":  # finished, but left a grounding thread running
                self._replace()
                kind, value = value
            if self.spare and self._spare is None:
                self._spare = self._spawn()  # warms up between jobs, not during this one
            if kind == "error":
                raise value
            return value

    def start(self) -> None:
        """Start the child now, to warm up, rather than with the first job (the spare is
        started after the first job: two interpreters importing at once would delay it)."""
        with self._lock:
            if self._child is None:
                self._child = self._spawn()

    def close(self) -> None:
        """Stop the children (started again by the next job)."""
        with self._lock:
            for child in (self._child, self._spare):
                if child is not None:
                    with contextlib.suppress(OSError):
                        child.conn.send(None)  # "no more jobs": it exits by itself
            for child in (self._child, self._spare):
                if child is not None:
                    child.process.join(2.0)
            self._kill()

    # --- the parent's side ---------------------------------------------------------------------

    def _ensure(self) -> Connection:
        child = self._child
        if child is None or not child.process.is_alive():
            self._discard(child)
            child, self._spare = self._spare or self._spawn(), None
            self._child = child
        if not child.ready:
            # Starting and importing are not the job's: its clock starts once this is done.
            try:
                if not child.conn.poll(STARTUP_SECONDS):
                    raise EOFError
                child.conn.recv()
            except (EOFError, OSError):
                self._discard(child)
                self._child = None
                raise KnowledgeBaseError([Problem(
                    "sandbox", f"the process that checks the knowledge base did not start "
                    f"within {STARTUP_SECONDS:g} s: {NOTHING_CHANGED}",
                )]) from None
            child.ready = True
        return child.conn

    def _spawn(self) -> _Child:
        # spawn, not fork: the service has threads (and an event loop) not to copy.
        context = get_context("spawn")
        parent, end = context.Pipe()
        process = context.Process(
            target=_child_main, args=(end, self.limits, self.warm), name="slipkb-sandbox",
            daemon=True,
        )
        process.start()
        end.close()
        self.started += 1
        return _Child(process, parent)

    def _replace(self) -> None:
        """Kill the child; the spare (warm already) or a new one takes the next job."""
        self._discard(self._child)
        self._child, self._spare = self._spare, None
        if self._child is None:
            self._child = self._spawn()  # starts warming now, not when the next job comes
        elif self.spare:
            self._spare = self._spawn()  # the next bomb finds a warm child too

    def _kill(self) -> None:
        for child in (self._child, self._spare):
            self._discard(child)
        self._child = self._spare = None

    @staticmethod
    def _discard(child: _Child | None) -> None:
        if child is None:
            return
        child.conn.close()
        if child.process.is_alive():
            pid = child.process.pid
            try:
                if pid is not None and os.getpgid(pid) == pid:
                    os.killpg(pid, signal.SIGKILL)  # with what it started (HermiT's Java)
                else:
                    child.process.kill()  # not its own group yet: nothing started either
            except ProcessLookupError:
                pass  # gone meanwhile
        child.process.join(5.0)

    def _died(self, stage_now: str) -> KnowledgeBaseError:
        code = None
        if self._child is not None:
            self._child.process.join(5.0)
            code = self._child.process.exitcode
        self._replace()
        if code == OUT_OF_MEMORY:
            return self._refusal(
                f"{stage_now} needed more than {describe_bytes(self.limits.memory_bytes)}"
            )
        if code == -signal.SIGXCPU or code == -signal.SIGKILL:
            # SIGKILL without our kill: the kernel's hard CPU limit or its OOM killer.
            return self._refusal(f"{stage_now} used more than {self.limits.cpu_seconds:g} s of CPU"
                                 if code == -signal.SIGXCPU else
                                 f"{stage_now} was killed by the system (out of memory?)")
        return KnowledgeBaseError([Problem(
            "sandbox", f"the process that checks the knowledge base died during {stage_now} "
            f"(exit code {code}): {NOTHING_CHANGED}; the next check starts a new one",
        )])

    @staticmethod
    def _refusal(what: str) -> KnowledgeBaseError:
        return KnowledgeBaseError([Problem("sandbox", f"{what}: {NOTHING_CHANGED}")])


# --- the child's side ----------------------------------------------------------------------------

#: The pipe to the parent while a job runs in this (child) process; None elsewhere.
_REPORT: Connection | None = None


def stage(text: str) -> None:
    """Say what the job is doing now (``grounding rules/x.lp``), so that a refusal names it.

    A no-op outside the sandbox's child: callers need not know where they run.
    """
    if _REPORT is not None:
        _REPORT.send(("stage", text))


def _child_main(conn: Connection, limits: SandboxLimits, warm: tuple[str, ...]) -> None:
    global _REPORT
    # Its own process group: a kill of the child reaches what it started (HermiT's Java).
    os.setpgid(0, 0)
    os.nice(limits.niceness)
    resource.setrlimit(resource.RLIMIT_AS, (limits.memory_bytes, limits.memory_bytes))
    # HermiT's JVM inherits the address-space limit; with glibc's default of one malloc arena
    # per thread (64 MiB of address space each) its compiler threads ran out of it at 4 GiB.
    os.environ["MALLOC_ARENA_MAX"] = "2"
    for module in warm:
        importlib.import_module(module)
    conn.send(("ready", None))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        if message is None:
            os._exit(0)
        job, args = message
        _cpu_budget(limits.cpu_seconds)
        _REPORT = conn
        try:
            answer: tuple[str, Any] = ("ok", job(*args))
        except MemoryError:
            # Said by the exit code alone: with the address space full even pickling a reply
            # can fail. What the failed allocation left (clingo's half-built ground program,
            # held by the traceback) goes with the process; os._exit, since exit handlers
            # would wait for grounding threads.
            os._exit(OUT_OF_MEMORY)
        except Exception as exc:  # handed to the parent, raised there
            if isinstance(exc, SystemError | RuntimeError) and _nearly_full(limits):
                # With the address space full, an allocation outside Python's own (a thread's
                # local storage, a C extension's buffer) fails as one of these instead.
                os._exit(OUT_OF_MEMORY)
            answer = ("error", exc)
        finally:
            _REPORT = None
        from slipkb.service.engine.asp import grounding_abandoned

        if grounding_abandoned():
            # A grounding past its budget still runs in a thread here: this child must go.
            conn.send(("replace", answer))
            os._exit(0)
        try:
            conn.send(answer)
        except Exception as exc:  # an answer or error that does not pickle
            conn.send(("error", KnowledgeBaseError([Problem("sandbox", f"{exc}")])))


def _nearly_full(limits: SandboxLimits) -> bool:
    """Whether this process's address space is within 10 % of its limit (Linux's statm)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as statm:
            pages = int(statm.read().split()[0])
    except (OSError, ValueError, IndexError):
        return False
    return pages * resource.getpagesize() > 0.9 * limits.memory_bytes


def _cpu_budget(seconds: float) -> None:
    """Soft ``RLIMIT_CPU`` at the CPU time used so far plus ``seconds`` (whole seconds)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    used = usage.ru_utime + usage.ru_stime
    _soft, hard = resource.getrlimit(resource.RLIMIT_CPU)
    soft = math.ceil(used + seconds)
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))
