"""A throwaway PostgreSQL server for the tests of the shared store, on a free loopback port.

``python tests/postgres.py start DIR`` (what ``.ci/run`` does) makes a cluster in ``DIR`` with
Debian's ``initdb`` and starts it with ``pg_ctl``, as the ``postgres`` user when run as root
(PostgreSQL refuses to run as root), and prints its URL; ``stop DIR`` stops it. The tests use
the server named by ``SLIPKB_TEST_POSTGRES`` (a URL whose user may create databases); without
it they start one of their own where the binaries are installed, and each test gets a fresh
database (:func:`fresh_database`). Where PostgreSQL is not installed the tests are skipped
with the command that installs it, or fail under ``SLIPKB_INTEROP=required``.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

INSTALL = "sudo apt-get install postgresql"
USER = "slipkb"


def binaries() -> Path | None:
    """The folder of ``initdb`` and ``pg_ctl`` (Debian keeps them off PATH), or None."""
    found = shutil.which("pg_ctl")
    if found:
        return Path(os.path.realpath(found)).parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"),
                      key=lambda p: int(Path(p).parent.parent.name))
    return Path(versions[-1]).parent if versions else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _as_server_user(argv: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return argv
    return ["runuser", "-u", "postgres", "--", *argv]


class Cluster:
    """One PostgreSQL cluster in ``folder`` (``data/``, its socket and log beside it)."""

    def __init__(self, folder: Path, port: int | None = None) -> None:
        self.folder = folder
        self.data = folder / "data"
        self.port = port or _free_port()
        self.bin = binaries()
        if self.bin is None:
            raise FileNotFoundError(f"PostgreSQL is not installed; install it with: {INSTALL}")

    @property
    def url(self) -> str:
        return f"postgresql://{USER}@127.0.0.1:{self.port}/postgres"

    def init(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        if os.geteuid() == 0:
            shutil.chown(self.folder, "postgres", "postgres")
        self._run(["initdb", "-D", str(self.data), "-U", USER, "--auth=trust", "-E", "UTF8",
                   "--locale=C", "--no-sync"])

    def start(self) -> None:
        options = (f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.folder} "
                   "-c max_connections=200 -c fsync=on")
        self._run(["pg_ctl", "-D", str(self.data), "-l", str(self.folder / "log"), "-o",
                   options, "-w", "-t", "30", "start"])

    def stop(self, mode: str = "fast") -> None:
        self._run(["pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop"], check=False)

    def _run(self, argv: list[str], check: bool = True) -> None:
        assert self.bin is not None
        command = _as_server_user([str(self.bin / argv[0]), *argv[1:]])
        done = subprocess.run(command, capture_output=True, text=True, cwd=self.folder)
        if check and done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv[:1])} failed: {done.stdout}{done.stderr}")


def fresh_database(server: str) -> str:
    """A new, empty database on ``server`` (a URL), and its URL."""
    import psycopg

    name = "t_" + uuid.uuid4().hex[:16]
    with psycopg.connect(server, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return server.rsplit("/", 1)[0] + "/" + name


def drop_database(server: str, url: str) -> None:
    import psycopg

    name = url.rsplit("/", 1)[1]
    with psycopg.connect(server, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@contextmanager
def cluster(folder: Path) -> Iterator[Cluster]:
    """A started cluster in ``folder``, stopped (immediately) and removed afterwards."""
    made = Cluster(folder)
    made.init()
    made.start()
    try:
        yield made
    finally:
        made.stop("immediate")
        shutil.rmtree(folder, ignore_errors=True)


# The fixtures: import them into a test module (``from postgres import postgres_url``).
import pytest  # noqa: E402 -- the command above runs without pytest too


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[str]:
    """A server URL whose user may create databases: ``SLIPKB_TEST_POSTGRES``'s, or a cluster
    started for this test process."""
    given = os.environ.get("SLIPKB_TEST_POSTGRES")
    if given:
        yield given
        return
    if binaries() is None:
        from interop import missing

        missing("PostgreSQL", INSTALL)
    # Not under pytest's folder: its parents are private to root, and the server's user must
    # reach its own folder.
    import tempfile

    with cluster(Path(tempfile.mkdtemp(prefix="slipkb-postgres-"))) as made:
        yield made.url


@pytest.fixture
def postgres_url(postgres_server: str) -> Iterator[str]:
    """A fresh, empty database for one test, dropped after it."""
    url = fresh_database(postgres_server)
    try:
        yield url
    finally:
        drop_database(postgres_server, url)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("start", "stop"):
        print("usage: python tests/postgres.py start|stop DIR", file=sys.stderr)
        return 2
    made = Cluster(Path(argv[1]).resolve(),
                   port=int((Path(argv[1]) / "port").read_text()) if argv[0] == "stop" else None)
    if argv[0] == "stop":
        made.stop()
        return 0
    made.init()
    made.start()
    (made.folder / "port").write_text(str(made.port))
    print(made.url)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
