"""Knowledge-base revisions on a long history: the shared store (PostgreSQL) beside the
embedded git history, at 10 to ``--revisions`` revisions.

Both stores grow one history each, in this process, one changed file per revision (a rule
file of the packaged knowledge base, a new line each time). At each length of
:data:`LENGTHS` (up to ``--revisions``) they are measured in turns:

1. a commit: the median of ``--probe`` commits (``RevisionStore.commit``: prepare and publish;
   for PostgreSQL one transaction with the compare-and-set, the blob, the tree copied from the
   parent on the server, and the news);
2. a replica starting on that history: ``PostgresRevisionStore.open`` (it reads every
   revision's row once) against ``GitRevisionStore.read`` (which walks ``main``); the median
   of 3;
3. the export (PostgreSQL only): ``slipkb kb export`` of the one revision a mirror lacks
   (after a first export brought it up to that length, not timed).

Each is given as a ratio against the shortest history, with the growth exponent fitted over
the lengths (least squares of log cost on log revisions: 0 = the same at every length, 1 =
proportional to the history). The machine is shared (2 cores): the figures are noisy, the
ratios less so.

    python bench/bench_revisions.py [--revisions 2000] [--probe 20] [--store postgresql://...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import copy_kb, fit_exponent, machine, write_results
from slipkb.service.kb.revisions import GitRevisionStore, RevisionStore, kb_files
from slipkb.service.replicas.export import export
from slipkb.service.replicas.revision_store import PostgresRevisionStore

#: The history lengths measured (those up to ``--revisions``).
LENGTHS = (10, 100, 1000, 2000, 5000)
#: The file each revision changes.
CHANGED = "rules/bench_note.lp"


def _median_ms(work: Callable[[], object], times: int) -> float:
    took = []
    for _ in range(times):
        began = time.perf_counter()
        work()
        took.append(time.perf_counter() - began)
    return statistics.median(took) * 1000


class History:
    """One store's history and how far it has grown."""

    def __init__(self, name: str, store: RevisionStore, reopen: Callable[[], RevisionStore]):
        self.name, self.store, self.reopen = name, store, reopen
        self.lines: list[bytes] = []

    def grow_to(self, length: int) -> None:
        while self.store.count() < length:
            self.commit()

    def commit(self) -> None:
        head = self.store.count()
        self.lines.append(f"% revision {head + 1}\n".encode())
        self.store.commit({CHANGED: b"".join(self.lines[-50:])}, expect=head,
                          kb_hash=f"h{head + 1}", author="bench", message=f"note {head + 1}")

    def open_once(self) -> None:
        self.reopen().close()


def run(revisions: int, probe: int, url: str, folder: Path) -> dict[str, Any]:
    lengths = [n for n in LENGTHS if n <= revisions] or [revisions]
    kb = copy_kb(folder / "git")
    git = GitRevisionStore.open(kb, kb_hash="first")
    shared = PostgresRevisionStore.open(url, "bench")
    shared.commit(kb_files(copy_kb(folder / "files")), expect=0, kb_hash="first",
                  author="bench", message="revision 1")
    histories = [
        History("git", git, lambda: GitRevisionStore.read(kb)),
        History("postgresql", shared, lambda: PostgresRevisionStore.open(url, "reader")),
    ]
    mirror = folder / "mirror"
    rows: list[dict[str, Any]] = []
    try:
        for length in lengths:
            for history in histories:
                history.grow_to(length - probe if length > probe else 1)
            row: dict[str, Any] = {"revisions": length}
            for history in histories:
                row[f"{history.name}_commit_ms"] = _median_ms(history.commit, probe)
            for history in histories:
                row[f"{history.name}_open_ms"] = _median_ms(history.open_once, 3)
            export(url, mirror)  # up to this length, not timed
            shared.commit({CHANGED: f"% one more at {length}\n".encode()},
                          expect=shared.count(), kb_hash=f"x{length}", author="bench",
                          message="one more")
            row["postgresql_export_one_ms"] = _median_ms(lambda: export(url, mirror), 1)
            rows.append(row)
            print(f"{length:>6} revisions: commit git {row['git_commit_ms']:.2f} ms, "
                  f"postgresql {row['postgresql_commit_ms']:.2f} ms; a replica starting "
                  f"git {row['git_open_ms']:.1f} ms, postgresql {row['postgresql_open_ms']:.1f}"
                  f" ms; export of one new revision {row['postgresql_export_one_ms']:.1f} ms",
                  flush=True)
    finally:
        git.close()
        shared.close()
    report: dict[str, Any] = {"lengths": rows}
    if len(rows) > 1:
        for key in [k for k in rows[0] if k != "revisions"]:
            report[f"{key.removesuffix('_ms')}_exponent"] = round(fit_exponent(
                [r["revisions"] for r in rows], [r[key] for r in rows]), 3)
            report[f"{key.removesuffix('_ms')}_ratio_longest_vs_shortest"] = round(
                rows[-1][key] / rows[0][key], 2)
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revisions", type=int, default=2000, help="the longest history")
    parser.add_argument("--probe", type=int, default=20,
                        help="commits timed at each length (part of the history)")
    parser.add_argument("--store", default=None, metavar="URL",
                        help="a PostgreSQL server whose user may create databases (default: a "
                        "throwaway cluster started here)")
    args = parser.parse_args()
    if args.revisions < 2 or args.probe < 1:
        parser.error("--revisions must be at least 2 and --probe at least 1")
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from postgres import Cluster, drop_database, fresh_database

    report: dict[str, Any] = {"machine": machine(), "args": vars(args)}
    # Not under a folder private to root: a cluster started here runs as postgres.
    with tempfile.TemporaryDirectory(prefix="bench-revisions-") as tmp:
        folder = Path(tmp)
        os.chmod(folder, 0o755)
        started = None
        server = args.store
        if server is None:
            started = Cluster(folder / "postgres")
            started.init()
            started.start()
            server = started.url
        url = fresh_database(server)
        try:
            report.update(run(args.revisions, args.probe, url, folder))
        finally:
            drop_database(server, url)
            if started is not None:
                started.stop("immediate")
    for key in sorted(k for k in report if k.endswith("_exponent")):
        name = key.removesuffix("_exponent")
        print(f"growth exponent {name}: {report[key]:.3f} (longest / shortest: "
              f"{report[f'{name}_ratio_longest_vs_shortest']}x)")
    write_results("bench_revisions", report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
