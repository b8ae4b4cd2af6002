"""Running the service on uvicorn: one server for ``slipkb serve``, ``slipkb demo`` and tests.

:class:`Server` builds the app (:func:`slipkb.service.http.app.create_app`) and uvicorn's
``Config`` from :class:`~slipkb.service.http.settings.Settings`; ``Server(...).run()`` blocks
the calling thread until the service stops. In the main thread it takes SIGINT and SIGTERM;
:class:`ServiceThread` runs it in a daemon thread on a socket bound before the thread starts
(so the port is known at once), and stops it with :meth:`ServiceThread.stop`.

Only the CLI and the tests import this module: the rest of the service never needs to know
which web server runs it.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import TypeVar

import uvicorn
from slipkb.ontology.errors import SlipkbError
from slipkb.ontology.model import Decider
from slipkb.service.editing.editor import History
from slipkb.service.fleet.hub import Hub
from slipkb.service.http.app import SnapshotLoader, create_app, default_loader
from slipkb.service.http.settings import Settings

#: Called once the server listens, with the address it is bound to (the real port for port 0).
ReadyCallback = Callable[[str, int], None]

HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)

T = TypeVar("T")


def is_loopback(host: str) -> bool:
    """Whether ``host`` is an address of this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a name could resolve to anything: not known to be loopback


def check_exposure(settings: Settings) -> None:
    """Refuse to listen beyond loopback without tokens: there every caller may do everything.

    Raises:
        SlipkbError: ``settings.host`` is not loopback and no tokens are configured (neither
            a tokens file nor the shared store's tokens).
    """
    if settings.tokens_file is None and not settings.tokens_in_store and not is_loopback(
        settings.host
    ):
        raise SlipkbError(
            f"refusing to listen on {settings.host} without tokens: anyone who reaches it could "
            "set tasks, swap the strategy and take over workers. Create tokens (slipkb token "
            "add --tokens FILE ...) and start with --tokens FILE (SLIPKB_TOKENS_FILE), or with "
            "--store URL take them from the shared store (slipkb token add --store URL ...; "
            "--tokens-in-store), or listen on 127.0.0.1"
        )


#: The names a browser on this machine uses for a loopback service (``Host`` without port).
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


def guard_hosts(settings: Settings) -> Settings:
    """Without tokens, answer only to loopback names (unless ``allowed_hosts`` is set).

    Every local caller may do everything there, and a browser is a local caller: a page on
    another site whose name it re-points at 127.0.0.1 (DNS rebinding) would reach the service
    as a same-origin page. Its requests carry its own name as ``Host``, and are refused.
    """
    if (settings.tokens_file is not None or settings.tokens_in_store
            or settings.allowed_hosts is not None):
        return settings
    hosts = sorted({*LOOPBACK_HOSTS, settings.host.strip("[]").lower()})
    return settings.model_copy(update={"allowed_hosts": hosts})


@dataclass(frozen=True)
class ServerOptions:
    """How uvicorn runs the app: the choices that are not settings of the service.

    The defaults are ``slipkb serve``'s (its ``--http``, ``--loop``, ``--ws``, ``--log-level``).
    """

    http: str = "auto"  # auto, h11 or httptools
    loop: str = "auto"  # auto, asyncio or uvloop
    ws: str = "auto"  # auto, websockets, websockets-sansio or wsproto
    log_level: str = "warning"
    #: Seconds the shutdown waits for open connections before cancelling their tasks.
    timeout_graceful_shutdown: int = 5
    #: Pings keep a worker's WebSocket alive through idle minutes and find dead peers.
    ws_ping_interval: float | None = 20.0
    #: TLS: uvicorn serves https/wss with this certificate (PEM) and key.
    ssl_certfile: str | None = None
    ssl_keyfile: str | None = None
    #: Proxies whose X-Forwarded-For/-Proto are believed (uvicorn's --forwarded-allow-ips).
    forwarded_allow_ips: str | None = None
    #: permessage-deflate on WebSockets. Off: a worker's frames are a few hundred bytes of
    #: JSON, which deflate hardly shrinks, and compressing and inflating each one was a large
    #: part of the server's CPU per push (bench/bench_push.py; README, Speed).
    ws_per_message_deflate: bool = False


class Server(uvicorn.Server):
    """uvicorn's server for the slipkb app.

    SIGINT and SIGTERM (main thread only) are taken with the event loop's
    ``add_signal_handler``, so they run as loop callbacks, not at an arbitrary point of the
    thread. The first closes the hub, which ends event streams and worker connections, so the
    graceful shutdown does not wait for clients that would never leave on their own; a second
    SIGINT stops waiting for anyone. Unlike plain uvicorn the signal is not re-raised after the
    shutdown, so a stopped service exits with code 0.

    Attributes:
        app: the FastAPI app.
        received: the signals that asked the server to stop, in order.
    """

    def __init__(
        self,
        settings: Settings,
        *,
        loader: SnapshotLoader | None = None,
        snapshot: Decider | None = None,
        history: History | None = None,
        options: ServerOptions | None = None,
        on_ready: ReadyCallback | None = None,
    ) -> None:
        """Build the app and the server; nothing is loaded or bound yet.

        Args:
            settings: the service's settings (host, port, knowledge base, ...).
            loader: loads a knowledge base (start-up and ``POST /v1/kb/reload``); default
                ``slipkb.service.engine.snapshot.load_snapshot``.
            snapshot: a knowledge base already loaded and checked: start-up takes it instead of
                loading again; a reload still reads the files through ``loader``.
            history: the knowledge base's history, opened already, and the snapshot of its
                newest revision (:func:`slipkb.service.editing.editor.open_history`).
            options: uvicorn's choices (default :class:`ServerOptions`).
            on_ready: called with the bound host and port once the server listens.
        """
        opts = options or ServerOptions()
        check_exposure(settings)
        settings = guard_hosts(settings)
        # The default loader's reloads are checked in the sandbox first; a loader given is
        # the caller's own (a test's) and is used as it is.
        sandboxed = loader is None
        if snapshot is not None:
            loader = _first_then(snapshot, loader or default_loader(settings))
        self.app = create_app(settings, loader=loader, history=history,
                              sandboxed_reload=sandboxed)
        config = uvicorn.Config(
            self.app,
            host=settings.host,
            port=settings.port,
            http=opts.http,
            loop=opts.loop,
            ws=opts.ws,
            ws_max_size=settings.max_body_bytes,  # a worker's message is small; refuse floods
            log_level=opts.log_level,
            lifespan="on",
            timeout_graceful_shutdown=opts.timeout_graceful_shutdown,
            ws_ping_interval=opts.ws_ping_interval,
            ssl_certfile=opts.ssl_certfile,
            ssl_keyfile=opts.ssl_keyfile,
            forwarded_allow_ips=opts.forwarded_allow_ips,
            ws_per_message_deflate=opts.ws_per_message_deflate,
        )
        super().__init__(config)
        self.received: list[signal.Signals] = []
        self._on_ready = on_ready
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def hub(self) -> Hub | None:
        """The robots' hub; None before start-up."""
        hub: Hub | None = self.app.state.runtime.hub
        return hub

    def call_on_hub(self, fn: Callable[[Hub], T], timeout: float = 5.0) -> T:
        """Run ``fn(hub)`` on the server's event loop, where the hub lives, from another thread
        (the hub has no locks); returns what ``fn`` returns, or raises what it raises.

        Raises:
            RuntimeError: the server is not running (before start-up or after it stopped).
            TimeoutError: ``fn`` did not run within ``timeout`` seconds.
        """
        loop, hub = self._loop, self.hub
        if loop is None or not loop.is_running() or hub is None:
            raise RuntimeError("the server is not running: there is no hub to call")

        async def call() -> T:
            return fn(hub)

        return asyncio.run_coroutine_threadsafe(call(), loop).result(timeout)

    def request_stop(self) -> None:
        """Ask the server to stop, from any thread; :meth:`run` then returns."""
        loop = self._loop
        if loop is not None and loop.is_running():
            # The hub belongs to the server's event loop: close it there.
            with contextlib.suppress(RuntimeError):  # the loop closed in between: nothing left
                loop.call_soon_threadsafe(self._close_hub)
        self.should_exit = True

    # --- uvicorn's hooks ---------------------------------------------------------------------

    async def serve(self, sockets: list[socket.socket] | None = None) -> None:
        self._loop = asyncio.get_running_loop()
        await super().serve(sockets)

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        if self.started and self._on_ready is not None:
            host, port = self.servers[0].sockets[0].getsockname()[:2]
            self._on_ready(str(host), int(port))

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            # Only the main thread receives signals; a thread's owner calls request_stop.
            yield
            return
        loop = asyncio.get_running_loop()
        for sig in HANDLED_SIGNALS:
            loop.add_signal_handler(sig, self.handle_exit, sig, None)
        try:
            yield
        finally:
            for sig in HANDLED_SIGNALS:
                loop.remove_signal_handler(sig)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self.received.append(signal.Signals(sig))
        self._close_hub()
        if self.should_exit and sig == signal.SIGINT:
            self.force_exit = True  # a second Ctrl-C: stop waiting for anyone
        self.should_exit = True

    def _close_hub(self) -> None:
        hub = self.hub
        if hub is not None:
            hub.close()


class ServiceThread:
    """A :class:`Server` in a daemon thread, on a socket bound when this object is made.

    >>> with ServiceThread(Settings(port=0), snapshot=snapshot) as service:
    ...     PlannerClient(service.url).ready()

    Attributes:
        server: the server (its ``app``, ``hub``, ``started``).
        host: the bound address.
        port: the bound port (a free one if ``settings.port`` is 0).
        url: ``http://host:port``.
    """

    def __init__(
        self,
        settings: Settings,
        *,
        loader: SnapshotLoader | None = None,
        snapshot: Decider | None = None,
        options: ServerOptions | None = None,
        on_ready: ReadyCallback | None = None,
    ) -> None:
        """Bind the socket and build the server (arguments as for :class:`Server`)."""
        self._sock = bind_socket(settings.host, settings.port)
        self.host, self.port = self._sock.getsockname()[:2]
        self.url = f"http://{self.host}:{self.port}"
        self._ready = threading.Event()

        def ready(host: str, port: int) -> None:
            # The caller's callback first: start() returns once the event is set, and what
            # the callback did must be visible by then.
            if on_ready is not None:
                on_ready(host, port)
            self._ready.set()

        # The settings name the port really bound, so what the app reports is where it is.
        bound = settings.model_copy(update={"host": self.host, "port": self.port})
        self.server = Server(
            bound, loader=loader, snapshot=snapshot, options=options, on_ready=ready
        )
        self._thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self._sock]}, daemon=True
        )

    def start(self, timeout: float = 10.0) -> None:
        """Start the thread and wait until the server listens.

        Raises:
            RuntimeError: the server ended or did not listen within ``timeout`` seconds.
        """
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.02):
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the service did not start on {self.url}")

    def stop(self, timeout: float = 5.0) -> None:
        """End the event streams and worker connections, stop the server, close the socket."""
        self.server.request_stop()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)
        self._sock.close()

    def __enter__(self) -> ServiceThread:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def bind_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port`` (port 0: a free one), for ``Server.run(sockets=...)``.

    IPv4 and IPv6 hosts both work; ``SO_REUSEADDR`` lets a restarted service take its port
    while old connections linger in TIME_WAIT.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def _first_then(snapshot: Decider, loader: SnapshotLoader) -> SnapshotLoader:
    """A loader that returns ``snapshot`` once (start-up), then loads from disk each time."""
    pending = [snapshot]

    def load(kb_dir: Path | None) -> Decider:
        # Only start-up takes the snapshot given; POST /v1/kb/reload must read the edited
        # files from disk again.
        if pending:
            return pending.pop()
        return loader(kb_dir)

    return load
