"""``slipkb serve --store URL --workers N``: N replicas on one port, one process each.

The parent binds the port once and forks the replicas, which accept on the same listening
socket (the kernel hands each connection to one of them). Each is a whole ``slipkb serve``
with its own name (``NAME-1`` ... ``NAME-N``) on the shared store; a worker's channel lands on
one of them and the others learn what they must through the store. The parent only
supervises: a replica that dies is started again after a second (its workers have moved to
the others meanwhile), and SIGINT or SIGTERM stops them all.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

#: Seconds before a replica that died is started again (a crash loop must not spin).
RESTART_SECONDS = 1.0


def serve_workers(
    settings: Any, workers: int, run: Callable[[Any, list[socket.socket]], None]
) -> int:
    """Run ``workers`` replicas of ``settings`` on one socket; returns the exit code."""
    from slipkb.service.http.server import bind_socket
    from slipkb.service.replicas.stores import default_name

    sock = bind_socket(settings.host, settings.port)
    sock.listen(2048)
    sock.set_inheritable(True)
    base = settings.replica or default_name(sock.getsockname()[1])
    children: dict[int, int] = {}  # pid -> replica number
    stopping = False

    def start(number: int) -> None:
        named = settings.model_copy(update={"replica": f"{base}-{number}"[:64],
                                            "port": sock.getsockname()[1]})
        pid = os.fork()
        if pid == 0:  # the replica
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            code = 0
            try:
                run(named, [sock])
            except BaseException:  # the child must never return into the parent's code
                import traceback

                traceback.print_exc()
                code = 1
            sys.stdout.flush()
            os._exit(code)
        children[pid] = number

    def stop(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        for pid in list(children):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    for number in range(1, workers + 1):
        start(number)
    print(f"slipkb serve: {workers} replicas ({base}-1 .. {base}-{workers}) on "
          f"{settings.host}:{sock.getsockname()[1]}", flush=True)
    while children:
        try:
            pid, status = os.wait()
        except ChildProcessError:
            break
        except InterruptedError:
            continue
        number = children.pop(pid, 0)
        if not number or stopping:
            continue
        print(f"slipkb serve: replica {base}-{number} ended ({_why(status)}); starting it "
              f"again in {RESTART_SECONDS:g} s", flush=True)
        time.sleep(RESTART_SECONDS)
        if not stopping:
            start(number)
    print("slipkb serve: stopped", flush=True)
    return 0


def _why(status: int) -> str:
    if os.WIFSIGNALED(status):
        return f"signal {signal.Signals(os.WTERMSIG(status)).name}"
    return f"exit code {os.WEXITSTATUS(status)}"
