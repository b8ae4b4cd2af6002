"""The robot store: what a task change costs at 10 to 10,000 robots, and SIGKILLs during them.

1. cost of a task change at 10, 100, 1,000 and 10,000 registered robots. One real
   ``slipkb serve --state DB --max-robots 20000`` subprocess per fleet size, all four running
   at once, their databases filled with the registered robots before they start (one
   transaction, so the set-up does not take 10,000 fsyncs). Then ``--rounds`` rounds; in each,
   every server in turn gets ``--changes`` task changes (``PUT /v1/robots/R/task``, a random
   robot, always a new task, one keep-alive connection, each answered only once committed),
   so the four sizes share the machine's moments. Reported per size: end-to-end latency per
   change (median, p90, over all rounds), the server's CPU per change (``/proc``), and the
   store's own commit per change measured in this process on a copy of the same database
   (``SqliteRobotStore.apply`` of one change, the sizes taking turns). Each as a ratio
   against 10 robots, and a growth exponent fitted to them (least squares of log cost on log
   robots: 0 = the same at every size, 1 = proportional to the fleet). For contrast the store
   of earlier versions: rewriting the JSON task file of N robots (written beside, fsync'd,
   renamed) per change.
2. crash durability: a planner sets tasks round after round (every robot the next task of a
   cycle, so a lost change shows as the task before) and registers a robot every 10 changes,
   while the service is killed with SIGKILL after a random (seeded) delay and restarted,
   ``--kills`` times. After every restart: every acknowledged task and registration is there
   (the one request in flight at the kill may or may not be); counted as lost otherwise.
   Afterwards the state directory must hold only the database and SQLite's own ``-wal``.
3. the stores side by side, in this process: SQLite (``SqliteRobotStore``) against PostgreSQL
   (``PostgresRobotStore``; ``--store URL``, or a throwaway cluster started here the way the
   tests start one) on a fleet of ``--fleet`` robots, a mix of task changes, commanded motions
   and worker moves. Batches of 1 (a lone change: a commit each) and of 512 (the journal's
   largest batch: what a store takes at saturation), the stores taking turns round after
   round. Reported per store and batch size: changes/s, wall time per change, this process's
   CPU per change (all of SQLite's work; PostgreSQL's client side) and, for a cluster started
   here, the PostgreSQL server's CPU per change (``/proc``).

The machine is shared (2 cores; other work runs beside it): the figures are noisy.

    python bench/bench_fleet_store.py [--changes 200] [--rounds 3] [--kills 50] [--seed 1]
        [--parts cost,crash,stores] [--store postgresql://...] [--fleet 1000]
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, Server, fit_exponent, free_port, machine
from slipkb.service.fleet.journal import MAX_BATCH
from slipkb.service.fleet.robot_store import (
    Change,
    MotionCommanded,
    Registered,
    RobotStore,
    StoredCommand,
    TaskSet,
    WorkerMoved,
)
from slipkb.service.fleet.sqlite_store import SqliteRobotStore
from slipkb.service.replicas.robot_store import PostgresRobotStore

SIZES = (10, 100, 1_000, 10_000)
TASKS = ("pick", "place", "carry", "hand_over")
CRASH_ROBOTS = [f"crash-{i}" for i in range(8)]


def robot(i: int) -> str:
    return f"robot-{i:05d}"


def fill(path: Path, n: int) -> None:
    store = SqliteRobotStore(path)
    try:
        store.apply([Registered(robot(i), 1.0) for i in range(n)])
    finally:
        store.close()


class Planner:
    """One keep-alive connection to a server; sets tasks and times each answer."""

    def __init__(self, port: int) -> None:
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)

    def put(self, path: str, body: dict[str, Any] | None = None) -> int:
        data = json.dumps(body).encode() if body is not None else None
        headers = {"Content-Type": "application/json"} if data is not None else {}
        self.conn.request("PUT", path, body=data, headers=headers)
        answer = self.conn.getresponse()
        answer.read()
        return answer.status

    def get(self, path: str) -> Any:
        self.conn.request("GET", path)
        answer = self.conn.getresponse()
        return json.loads(answer.read())

    def close(self) -> None:
        self.conn.close()



def store_commit_seconds(
    store: SqliteRobotStore, n: int, reps: int, rng: random.Random
) -> list[float]:
    """Seconds of each of ``reps`` committed task changes in ``store`` (n robots)."""
    times = []
    for k in range(reps):
        change = TaskSet(robot(rng.randrange(n)), TASKS[k % len(TASKS)], 1.0)
        began = time.perf_counter()
        store.apply([change])
        times.append(time.perf_counter() - began)
    return times


def json_rewrite_seconds(path: Path, tasks: dict[str, str], reps: int) -> list[float]:
    """Seconds of each of ``reps`` changes of the earlier store: the JSON file rewritten whole
    (written beside, fsync'd, renamed)."""
    times = []
    for k in range(reps):
        tasks[robot(k % len(tasks))] = TASKS[k % len(TASKS)]
        began = time.perf_counter()
        body = json.dumps({"format": "slipkb-robot-tasks/1", "tasks": dict(sorted(tasks.items()))},
                          indent=2)
        fd, tmp = tempfile.mkstemp(dir=path.parent)
        with os.fdopen(fd, "w") as out:
            out.write(body)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
        times.append(time.perf_counter() - began)
    return times


def in_process(folder: Path, rounds: int, rng: random.Random) -> dict[int, dict[str, float]]:
    """The store's commit and the JSON rewrite per change at every size, the sizes taking
    turns round after round (so they share the machine's moments); medians in seconds."""
    stores, commits, rewrites, tasks = {}, {n: [] for n in SIZES}, {n: [] for n in SIZES}, {}
    for n in SIZES:
        copy = folder / f"commit-{n}.sqlite3"
        shutil.copy(folder / f"robots-{n}.sqlite3", copy)
        stores[n] = SqliteRobotStore(copy)
        tasks[n] = {robot(i): "pick" for i in range(n)}
    try:
        # Not interleaved with the JSON rewrites: ext4's fsync also writes out other files'
        # dirty pages, so a rewrite just before would be paid by the next commit.
        for _ in range(rounds):
            for n in SIZES:
                commits[n] += store_commit_seconds(stores[n], n, 100, rng)
        for _ in range(rounds):
            for n in SIZES:
                rewrites[n] += json_rewrite_seconds(folder / f"tasks-{n}.json", tasks[n], 20)
    finally:
        for store in stores.values():
            store.close()
    return {n: {"commit": statistics.median(commits[n]), "json": statistics.median(rewrites[n])}
            for n in SIZES}


def part_cost(folder: Path, changes: int, rounds: int, rng: random.Random) -> dict[str, Any]:
    servers: dict[int, Server] = {}
    latencies: dict[int, list[float]] = {n: [] for n in SIZES}
    cpu: dict[int, float] = {n: 0.0 for n in SIZES}
    commands = {}
    try:
        for n in SIZES:
            db = folder / f"robots-{n}.sqlite3"
            fill(db, n)
            server = Server(free_port(), extra=["--state", str(db), "--max-robots", "20000"])
            server.start()
            servers[n] = server
            commands[n] = server.command
        for _ in range(rounds):
            for n in SIZES:
                # A new connection per turn: an idle keep-alive one is closed after 5 s.
                planner = Planner(servers[n].port)
                assert planner.get("/v1/ready")["robots"] == n  # and the connection is up
                before = servers[n].cpu_seconds()
                for k in range(changes):
                    name = robot(rng.randrange(n))
                    body = {"task": TASKS[(k + rng.randrange(1, 4)) % len(TASKS)]}
                    began = time.perf_counter()
                    status = planner.put(f"/v1/robots/{name}/task", body)
                    latencies[n].append(time.perf_counter() - began)
                    if status != 200:
                        raise SystemExit(f"{n} robots: PUT task -> {status}")
                cpu[n] += servers[n].cpu_seconds() - before
                planner.close()
    finally:
        for server in servers.values():
            server.__exit__()
    total = changes * rounds
    measured = in_process(folder, rounds, rng)
    rows = {}
    for n in SIZES:
        ordered = sorted(latencies[n])
        rows[n] = {
            "robots": n,
            "e2e_median_ms": statistics.median(ordered) * 1e3,
            "e2e_p90_ms": ordered[int(0.9 * (len(ordered) - 1))] * 1e3,
            "server_cpu_ms": cpu[n] / total * 1e3,
            "store_commit_ms": measured[n]["commit"] * 1e3,
            "json_rewrite_ms": measured[n]["json"] * 1e3,
        }
    report: dict[str, Any] = {"changes_per_size": total, "commands": commands, "sizes": []}
    for n in SIZES:
        row = rows[n]
        for key in ("e2e_median_ms", "server_cpu_ms", "store_commit_ms", "json_rewrite_ms"):
            row[key.replace("_ms", "_ratio")] = row[key] / rows[SIZES[0]][key]
        report["sizes"].append(row)
    for key in ("e2e_median_ms", "server_cpu_ms", "store_commit_ms", "json_rewrite_ms"):
        report[f"{key.replace('_ms', '')}_exponent"] = fit_exponent(
            list(SIZES), [rows[n][key] for n in SIZES]
        )
    return report


class CrashPlanner(threading.Thread):
    """Sets tasks round after round, registers a robot every 10 changes, until killed."""

    def __init__(self, port: int, step: int) -> None:
        super().__init__(daemon=True)
        self.port, self.step = port, step
        self.acked: dict[str, str] = {}
        self.registered: list[str] = []
        self.in_flight: tuple[str, str] | None = None
        self.refused: list[str] = []

    def run(self) -> None:
        planner = Planner(self.port)
        try:
            while True:
                name = CRASH_ROBOTS[self.step % len(CRASH_ROBOTS)]
                task = TASKS[(self.step // len(CRASH_ROBOTS)) % len(TASKS)]
                self.in_flight = (name, task)
                status = planner.put(f"/v1/robots/{name}/task", {"task": task})
                if status != 200:
                    self.refused.append(f"{name} {task}: {status}")
                    return
                self.acked[name] = task
                if self.step % 10 == 0:
                    self.in_flight = (f"reg-{self.step}", "")
                    if planner.put(f"/v1/robots/reg-{self.step}") == 201:
                        self.registered.append(f"reg-{self.step}")
                self.in_flight = None
                self.step += 1
        except (OSError, http.client.HTTPException):
            return  # killed
        finally:
            planner.close()


def listed(port: int) -> dict[str, str | None]:
    planner, out, after = Planner(port), {}, None
    try:
        while True:
            page = planner.get("/v1/robots?limit=1000" + (f"&after={after}" if after else ""))
            out.update({r["robot"]: r["task"] for r in page["robots"]})
            if (after := page["next"]) is None:
                return out
    finally:
        planner.close()


def part_crash(folder: Path, kills: int, rng: random.Random) -> dict[str, Any]:
    state = folder / "crash"
    state.mkdir()
    server = Server(free_port(), extra=["--state", str(state / "robots.sqlite3")])
    allowed: dict[str, set[str | None]] = {}
    registered: list[str] = []
    lost: list[str] = []
    acked = in_doubt = 0
    step = 0
    ready = []
    for life in range(kills + 1):
        ready.append(server.start())
        now = listed(server.port)
        for name, tasks in allowed.items():
            if now.get(name) not in tasks:
                lost.append(f"life {life}: {name} is {now.get(name)}, acknowledged {tasks}")
            else:
                allowed[name] = {now[name]}
        lost += [f"life {life}: registration {r}" for r in registered if r not in now]
        if life == kills:
            break
        planner = CrashPlanner(server.port, step)
        planner.start()
        time.sleep(rng.uniform(0.2, 1.0))
        server.kill()
        planner.join(30)
        if planner.refused:
            raise SystemExit(f"refused: {planner.refused}")
        acked += (planner.step - step) + len(planner.registered)
        allowed.update({name: {task} for name, task in planner.acked.items()})
        if planner.in_flight is not None:
            in_doubt += 1
            name, task = planner.in_flight
            if task:
                allowed.setdefault(name, {None}).add(task)
        registered += planner.registered
        step = planner.step + 1
    server.__exit__()
    leftovers = sorted(p.name for p in state.iterdir())
    return {
        "command": server.command,
        "kills": kills,
        "acknowledged_changes": acked,
        "in_flight_at_kill": in_doubt,
        "lost_acknowledged": len(lost),
        "lost": lost[:20],
        "files_left": leftovers,
        "stray_files": [f for f in leftovers if f not in {"robots.sqlite3", "robots.sqlite3-wal"}],
        "restart_ready_median_s": statistics.median(ready),
    }


def mixed_changes(n: int, fleet: int, rng: random.Random) -> list[Change]:
    """``n`` changes of random robots: mostly tasks, some commands and worker moves."""
    out: list[Change] = []
    for k in range(n):
        name, pick = robot(rng.randrange(fleet)), rng.random()
        if pick < 0.6:
            out.append(TaskSet(name, TASKS[k % len(TASKS)], 1.0))
        elif pick < 0.85:
            out.append(MotionCommanded(name, StoredCommand("carry", 2.0, "planner", time.time())
                                       if k % 2 else None))
        else:
            out.append(WorkerMoved(name, f"replica-{k % 3}", attached=True))
    return out


def server_cpu_seconds(data: Path) -> float:
    """CPU seconds of the PostgreSQL cluster in ``data`` (postmaster and its children)."""
    postmaster = int((data / "postmaster.pid").read_text().split()[0])
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile
        pid, ppid = int(stat.parent.name), int(fields[1])
        if postmaster in (pid, ppid):
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def part_stores(folder: Path, url: str | None, fleet: int, rounds: int,
                rng: random.Random) -> dict[str, Any]:
    """Changes/s and cost per change of each store, batches of 1 and of ``MAX_BATCH``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from postgres import Cluster

    started: Cluster | None = None
    if url is None:
        started = Cluster(folder / "postgres")
        started.init()
        started.start()
        url = started.url
    stores: dict[str, RobotStore] = {}
    try:
        stores["sqlite"] = SqliteRobotStore(folder / "stores.sqlite3")
        stores["postgresql"] = PostgresRobotStore(url, "bench")
        registered = [Registered(robot(i), 1.0) for i in range(fleet)]
        for store in stores.values():
            store.apply(registered)
        # (store, batch) -> [wall s, this process's CPU s, server CPU s, changes]
        sums = {(name, batch): [0.0, 0.0, 0.0, 0] for name in stores for batch in (1, MAX_BATCH)}
        for _ in range(rounds):
            for batch, count in ((1, 200), (MAX_BATCH, 20)):
                for name, store in stores.items():
                    batches = [mixed_changes(batch, fleet, rng) for _ in range(count)]
                    data = started.data if started is not None and name == "postgresql" \
                        else None
                    server0 = server_cpu_seconds(data) if data is not None else 0.0
                    cpu0, wall0 = time.process_time(), time.perf_counter()
                    for changes in batches:
                        store.apply(changes)
                    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
                    figures = sums[(name, batch)]
                    figures[0] += wall
                    figures[1] += cpu
                    if data is not None:
                        figures[2] += server_cpu_seconds(data) - server0
                    figures[3] += batch * count
    finally:
        for store in stores.values():
            store.close()
        if started is not None:
            started.stop("fast")
    rows = []
    for (name, batch), (wall, cpu, server_cpu, changes) in sums.items():
        rows.append({
            "store": name, "batch": batch, "changes": changes,
            "changes_per_s": changes / wall,
            "wall_us_per_change": wall / changes * 1e6,
            "process_cpu_us_per_change": cpu / changes * 1e6,
            "server_cpu_us_per_change": (server_cpu / changes * 1e6
                                         if started is not None and name == "postgresql"
                                         else None),
        })
    return {"postgresql": "cluster started here" if started is not None else "given --store",
            "fleet": fleet, "rounds": rounds, "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--changes", type=int, default=200, help="task changes per size per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--parts", default="cost,crash,stores",
                        help="which parts to run, comma-separated (cost, crash, stores)")
    parser.add_argument("--store", default=None, metavar="URL",
                        help="the PostgreSQL database of part 3 (default: a throwaway cluster)")
    parser.add_argument("--fleet", type=int, default=1000, help="robots of part 3")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    if unknown := parts - {"cost", "crash", "stores"}:
        parser.error(f"unknown parts {sorted(unknown)}: choose from cost, crash, stores")
    rng = random.Random(args.seed)
    report: dict[str, Any] = {"machine": machine(), "args": vars(args)}
    # Not under a folder private to root: a cluster started here runs as postgres.
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        folder = Path(tmp)
        os.chmod(folder, 0o755)
        if "cost" in parts:
            report["cost"] = print_cost(part_cost(folder, args.changes, args.rounds, rng))
        if "crash" in parts:
            report["crash"] = print_crash(part_crash(folder, args.kills, rng))
        if "stores" in parts:
            report["stores"] = print_stores(part_stores(folder, args.store, args.fleet,
                                                        args.rounds, rng))
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("bench_fleet_store.json" if parts == {"cost", "crash", "stores"}
                      else f"bench_fleet_store_{'_'.join(sorted(parts))}.json")
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")


def print_cost(cost: dict[str, Any]) -> dict[str, Any]:
    print("task change by registered robots (ratio against 10):")
    print(f"{'robots':>7} {'e2e med ms':>11} {'p90 ms':>7} {'cpu ms':>7} {'commit ms':>10} "
          f"{'json ms':>8}   ratios e2e/cpu/commit/json")
    for row in cost["sizes"]:
        print(f"{row['robots']:>7} {row['e2e_median_ms']:>11.2f} {row['e2e_p90_ms']:>7.2f} "
              f"{row['server_cpu_ms']:>7.2f} {row['store_commit_ms']:>10.2f} "
              f"{row['json_rewrite_ms']:>8.2f}   {row['e2e_median_ratio']:.2f} / "
              f"{row['server_cpu_ratio']:.2f} / {row['store_commit_ratio']:.2f} / "
              f"{row['json_rewrite_ratio']:.2f}")
    print(f"growth exponents: e2e {cost['e2e_median_exponent']:.3f}, server cpu "
          f"{cost['server_cpu_exponent']:.3f}, store commit "
          f"{cost['store_commit_exponent']:.3f}, json rewrite "
          f"{cost['json_rewrite_exponent']:.3f}", flush=True)
    return cost


def print_crash(crash: dict[str, Any]) -> dict[str, Any]:
    print(f"crash: {crash['kills']} SIGKILLs, {crash['acknowledged_changes']} acknowledged "
          f"changes, {crash['lost_acknowledged']} lost, {crash['in_flight_at_kill']} in "
          f"flight at a kill; files left {crash['files_left']}; restart ready median "
          f"{crash['restart_ready_median_s']:.2f} s", flush=True)
    return crash


def print_stores(stores: dict[str, Any]) -> dict[str, Any]:
    print(f"stores side by side ({stores['fleet']} robots; PostgreSQL: {stores['postgresql']}):")
    print(f"{'store':>11} {'batch':>6} {'changes/s':>10} {'wall us':>8} {'cpu us':>7} "
          f"{'server us':>10}")
    for row in stores["rows"]:
        server = row["server_cpu_us_per_change"]
        print(f"{row['store']:>11} {row['batch']:>6} {row['changes_per_s']:>10.0f} "
              f"{row['wall_us_per_change']:>8.1f} {row['process_cpu_us_per_change']:>7.1f} "
              f"{'-' if server is None else f'{server:.1f}':>10}", flush=True)
    return stores


if __name__ == "__main__":
    main()
