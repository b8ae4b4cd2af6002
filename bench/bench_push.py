"""Push latency: from a worker sending a motion-context change to it receiving the decision.

The server is a real ``slipkb serve`` subprocess (uvicorn, one worker, httptools/uvloop when
installed, ``SLIPKB_BENCH_ROUTES=1`` for the baseline). The load generator is this script, a
separate process: asyncio ``websockets`` clients (on uvloop when installed) acting as workers.

1. baseline: a bare WebSocket echo round trip on the same server (``/bench/echo``);
2. one robot: change context, wait for the decision, ack; ``--single`` times (target p99 2 ms);
3. echo fleet: the same load pattern as 4 (robots, rate, seconds, phases) against the bare
   echo route, the floor that server, load generator and machine give together;
4. ``--robots`` robots connected at once, each changing context ``--rate`` times a second for
   ``--seconds`` (target p99 15 ms), with every decision checked: one per change, numbered
   consecutively (``decision_seq``), in order, for the motion sent.

Every message is built and read with the protocol's own models (:mod:`slipkb.ontology.protocol`),
so the benchmark speaks exactly what a worker speaks.

Meanwhile a third process (the stall probe) sleeps 1 ms at a time and records every wake-up
that came more than 2 ms late: a pause of the whole machine (a virtual machine whose virtual
CPUs the host did not run) shows there, since that process does nothing else. Each late
decision (over 15 ms) is checked against those pauses, so a tail can be told apart from the
service's own (``late_less_machine_stalls``, ``p99_ms_less_machine_stalls``). The probe sees
the pauses of the virtual CPU it runs on, not those of the other one alone: what it explains
is a lower bound.

With ``--replicas N --store URL`` the server is N ``slipkb serve --store`` replicas on one
PostgreSQL database (a fresh one on the server ``URL`` names, dropped afterwards; without
``--store`` a throwaway cluster is started the way the tests start theirs): the robots are
spread over the replicas round-robin, their tasks are set through the first replica (each
replica learns them through the store), and the server CPU is the replicas' sum.

    python bench/bench_push.py [--single 2000] [--robots 100] [--rate 10] [--seconds 10]
    python bench/bench_push.py --replicas 3 --robots 1000 --rate 1 [--store postgresql://...]
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import contextlib
import gc
import json
import random
import signal
import statistics
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, Server, free_port, has_module, machine
from slipkb.ontology.protocol import Ack, DecisionMessage, Hello, MotionChange
from websockets.asyncio.client import connect

MOTIONS = ["hold", "move_base", "grasp", "move_arm", "release"]
SENSORS = ["tactile_sensor", "wrench_sensor"]


def percentiles(values_ms: list[float]) -> dict[str, float]:
    ordered = sorted(values_ms)
    if not ordered:
        return {"n": 0}

    def pick(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]

    return {
        "n": len(ordered),
        "p50_ms": pick(0.50),
        "p90_ms": pick(0.90),
        "p99_ms": pick(0.99),
        "max_ms": ordered[-1],
        "mean_ms": statistics.fmean(ordered),
    }


def put_task(url: str, robot: str, task: str) -> None:
    request = urllib.request.Request(
        f"{url}/v1/robots/{robot}/task",
        data=json.dumps({"task": task}).encode(),
        method="PUT",
        headers={"content-type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=5) as response:
        response.read()


def ack(message: DecisionMessage) -> str:
    return Ack(
        decision_seq=message.decision_seq,
        detector=message.detector.name if message.detector else None,
        controller=message.controller.name if message.controller else None,
    ).model_dump_json()


def hello(motion: str) -> str:
    return Hello(motion=motion, confidence=1.0, sensors=SENSORS).model_dump_json()


def motion(name: str) -> str:
    return MotionChange(motion=name, confidence=0.9).model_dump_json()


def decision(text: str | bytes) -> DecisionMessage:
    return DecisionMessage.model_validate_json(text)


async def baseline(ws_url: str, n: int) -> dict[str, float]:
    latencies = []
    async with connect(f"{ws_url}/bench/echo") as ws:
        for i in range(n + 50):
            t = time.perf_counter()
            await ws.send(motion(MOTIONS[i % len(MOTIONS)]))
            await ws.recv()
            if i >= 50:  # warm-up
                latencies.append((time.perf_counter() - t) * 1000)
    return percentiles(latencies)


async def single(url: str, ws_url: str, n: int) -> dict[str, float]:
    put_task(url, "solo", "carry")
    latencies = []
    async with connect(f"{ws_url}/v1/robots/solo/worker") as ws:
        await ws.send(hello(MOTIONS[0]))
        last = decision(await ws.recv())
        await ws.send(ack(last))
        for i in range(1, n + 51):
            t = time.perf_counter()
            await ws.send(motion(MOTIONS[i % len(MOTIONS)]))
            message = decision(await asyncio.wait_for(ws.recv(), 5))
            elapsed = (time.perf_counter() - t) * 1000
            if message.decision_seq != last.decision_seq + 1:
                raise SystemExit(f"solo: decision {message.decision_seq} after {last.decision_seq}")
            await ws.send(ack(message))
            last = message
            if i > 50:
                latencies.append(elapsed)
    return percentiles(latencies)


#: A decision later than this is checked against the machine's stalls (the fleet target).
LATE_MS = 15.0
#: A wake-up of the stall probe later than this counts as a pause of the machine.
STALL_MS = 2.0


def stall_probe(seconds: float) -> None:
    """Sleep 1 ms at a time until SIGINT (at most ``seconds``); print the late wake-ups as JSON.

    This runs in the probe process. Times are ``time.perf_counter()``, CLOCK_MONOTONIC on
    Linux: one clock for every process of the machine, so the load generator can compare its
    own times with these.
    """
    stalls: list[tuple[float, float]] = []
    end = time.perf_counter() + seconds
    print("ready", flush=True)
    try:
        while (before := time.perf_counter()) < end:
            time.sleep(0.001)
            late = time.perf_counter() - before - 0.001
            if late > STALL_MS / 1000:
                stalls.append((before + 0.001, late))
    except KeyboardInterrupt:
        pass  # the load generator is done: report
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print(json.dumps(stalls), flush=True)


class StallProbe:
    """The stall probe in its own process, for the duration of one measurement.

    Args:
        limit: seconds after which the probe ends by itself (should this process die first).
    """

    def __init__(self, limit: float) -> None:
        self.limit = limit

    def __enter__(self) -> StallProbe:
        self.stalls: list[tuple[float, float]] = []
        self._proc = subprocess.Popen(
            [sys.executable, __file__, "--stall-probe", str(self.limit)], stdout=subprocess.PIPE
        )
        assert self._proc.stdout is not None
        self._proc.stdout.readline()  # "ready": it is sleeping and watching from now on
        self.started = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.ended = time.perf_counter()
        self._proc.send_signal(signal.SIGINT)
        out, _ = self._proc.communicate(timeout=10)
        self.stalls = [
            (start, late)
            for start, late in json.loads(out or b"[]")
            if self.started <= start <= self.ended
        ]

    def summary(self) -> dict[str, Any]:
        wall = self.ended - self.started
        lost = sum(late for _, late in self.stalls)
        return {
            "stalls_over_2ms": len(self.stalls),
            "stalls_over_10ms": sum(1 for _, late in self.stalls if late > 0.010),
            "max_stall_ms": max((late for _, late in self.stalls), default=0.0) * 1000,
            "share_of_time_stalled": lost / wall if wall else 0.0,
        }

    def paused(self, sent: float, received: float) -> float:
        """Seconds of ``[sent, received]`` the machine was stalled, as the probe saw it."""
        starts = [start for start, _ in self.stalls]
        total = 0.0
        i = bisect.bisect_left(starts, received) - 1
        while i >= 0 and starts[i] + self.stalls[i][1] > sent:
            start, late = self.stalls[i]
            total += min(received, start + late) - max(sent, start)
            i -= 1
        return total


def attribute(flights: list[tuple[float, float]], probe: StallProbe) -> dict[str, Any]:
    """Late decisions against the machine's stalls during their flight.

    Without a stall of ``P`` ms during its flight a decision would have come at least ``P`` ms
    sooner, so ``latency - P`` bounds what the service and the load generator took themselves
    (from above: the backlog a stall leaves is still counted as theirs).
    """
    late = 0
    late_without = 0
    less_stalls = []
    for sent, received in flights:
        latency = (received - sent) * 1000
        own = latency - probe.paused(sent, received) * 1000
        less_stalls.append(own)
        if latency > LATE_MS:
            late += 1
            late_without += own > LATE_MS
    return {
        "late": late,
        "late_less_machine_stalls": late_without,
        "p99_ms_less_machine_stalls": percentiles(less_stalls).get("p99_ms"),
    }


async def echo_fleet(ws_urls: list[str], robots: int, rate: float,
                     seconds: float) -> dict[str, Any]:
    """The fleet's load pattern on the bare echo route: the floor under the fleet figure."""
    latencies: list[float] = []
    flights: list[tuple[float, float]] = []
    ready = asyncio.Event()
    connected = 0
    clock: dict[str, float] = {}

    async def robot(index: int) -> None:
        nonlocal connected
        async with connect(f"{ws_urls[index % len(ws_urls)]}/bench/echo") as ws:
            connected += 1
            if connected == robots:
                clock["start"] = time.perf_counter() + 0.5
                ready.set()
            await ready.wait()
            start = clock["start"]
            phase = random.Random(index).random() / rate  # the same phases as the fleet
            for k in range(int(rate * seconds)):
                delay = start + phase + k / rate - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                sent = time.perf_counter()
                await ws.send(motion(MOTIONS[(k + 1) % len(MOTIONS)]))
                await asyncio.wait_for(ws.recv(), 10)
                received = time.perf_counter()
                latencies.append((received - sent) * 1000)
                flights.append((sent, received))

    gc.collect()
    gc.disable()
    try:
        with StallProbe(seconds + 120) as probe:
            await asyncio.gather(*(robot(i) for i in range(robots)))
    finally:
        gc.enable()
    return {**percentiles(latencies), **attribute(flights, probe), "machine": probe.summary()}


async def fleet(ws_urls: list[str], robots: int, rate: float, seconds: float) -> dict[str, Any]:
    latencies: list[float] = []
    flights: list[tuple[float, float]] = []
    by_second: dict[int, list[float]] = {}
    problems: list[str] = []
    counts = {"sent": 0, "received": 0}

    ready = asyncio.Event()
    connected = 0
    clock: dict[str, float] = {}

    async def robot(index: int) -> None:
        nonlocal connected
        name = f"robot{index:03d}"
        sends: list[tuple[str, float]] = []  # FIFO of (motion, time sent)
        async with connect(f"{ws_urls[index % len(ws_urls)]}/v1/robots/{name}/worker") as ws:
            await ws.send(hello(MOTIONS[0]))
            first = decision(await ws.recv())
            await ws.send(ack(first))
            expected_seq = first.decision_seq + 1
            connected += 1
            if connected == robots:  # the clock starts once everyone is connected
                clock["start"] = time.perf_counter() + 0.5
                ready.set()
            await ready.wait()
            start = clock["start"]
            changes = int(rate * seconds)
            done = asyncio.Event()

            async def receiver() -> None:
                nonlocal expected_seq
                received = 0
                while received < changes:
                    message = decision(await asyncio.wait_for(ws.recv(), 10))
                    now = time.perf_counter()
                    if not sends:
                        problems.append(f"{name}: decision {message.decision_seq} with no change")
                        continue
                    sent_motion, sent_at = sends.pop(0)
                    if message.decision_seq != expected_seq:
                        problems.append(
                            f"{name}: decision {message.decision_seq}, expected {expected_seq}"
                        )
                    if message.motion != sent_motion:
                        problems.append(f"{name}: decision for {message.motion}, not {sent_motion}")
                    expected_seq = message.decision_seq + 1
                    latencies.append((now - sent_at) * 1000)
                    flights.append((sent_at, now))
                    second = int(sent_at - clock["start"])
                    by_second.setdefault(second, []).append(latencies[-1])
                    received += 1
                    counts["received"] += 1
                    await ws.send(ack(message))
                done.set()

            task = asyncio.create_task(receiver())
            phase = random.Random(index).random() / rate  # robots spread over the period
            for k in range(changes):
                due = start + phase + k / rate
                delay = due - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                name_k = MOTIONS[(k + 1) % len(MOTIONS)]
                sends.append((name_k, time.perf_counter()))
                await ws.send(motion(name_k))
                counts["sent"] += 1
            try:
                await asyncio.wait_for(done.wait(), 15)
            except TimeoutError:
                problems.append(f"{name}: {len(sends)} decisions never arrived")
            task.cancel()

    # The load generator's own garbage collection would show up as latency: off meanwhile.
    gc.collect()
    gc.disable()
    try:
        with StallProbe(seconds + 120) as probe:
            await asyncio.gather(*(robot(i) for i in range(robots)))
    finally:
        gc.enable()
    wall = time.perf_counter() - clock["start"]
    per_second = [round(percentiles(by_second[k])["p99_ms"], 3) for k in sorted(by_second)]
    return {
        **percentiles(latencies),
        "robots": robots,
        "rate_hz": rate,
        "seconds": seconds,
        "wall_s": wall,
        "changes_sent": counts["sent"],
        "decisions_received": counts["received"],
        "lost_or_out_of_order": len(problems),
        # Tails that come in bursts (another process took the CPUs) show here.
        "p99_ms_by_second": per_second,
        "p99_ms_median_second": statistics.median(per_second) if per_second else None,
        **attribute(flights, probe),
        "machine": probe.summary(),
        "problems": problems[:20],
    }


def server_histogram(url: str) -> dict[str, float]:
    with urllib.request.urlopen(url + "/metrics", timeout=5) as response:
        text = response.read().decode()
    buckets: dict[str, float] = {}
    count = 0.0
    for line in text.splitlines():
        if line.startswith("slipkb_push_latency_seconds_bucket"):
            le = line.split('le="')[1].split('"')[0]
            buckets[le] = float(line.rsplit(" ", 1)[1])
        elif line.startswith("slipkb_push_latency_seconds_count"):
            count = float(line.rsplit(" ", 1)[1])
    return {
        "count": count,
        "share_within_2ms": buckets.get("0.002", 0) / count if count else 0.0,
        "share_within_15ms": buckets.get("0.015", 0) / count if count else 0.0,
    }


def cpu_seconds(servers: list[Server]) -> float:
    return sum(server.cpu_seconds() for server in servers)


def wait_for_robots(servers: list[Server], robots: int, timeout: float = 120.0) -> float:
    """Seconds until every replica has every robot (learnt through the store)."""
    began = time.perf_counter()
    for server in servers:
        while True:
            with urllib.request.urlopen(server.url + "/v1/ready", timeout=5) as response:
                if json.load(response)["robots"] >= robots:
                    break
            if time.perf_counter() - began > timeout:
                raise SystemExit(f"{server.url} had not every robot after {timeout:g} s")
            time.sleep(0.05)
    return time.perf_counter() - began


async def run(args: argparse.Namespace, servers: list[Server]) -> dict[str, Any]:
    server = servers[0]
    ws_url = server.url.replace("http://", "ws://")
    ws_urls = [s.url.replace("http://", "ws://") for s in servers]
    base = await baseline(ws_url, args.single)
    print(f"baseline echo:  p50 {base['p50_ms']:.3f} ms  p99 {base['p99_ms']:.3f} ms", flush=True)
    solo = await single(server.url, ws_url, args.single)
    print(
        f"one robot:      p50 {solo['p50_ms']:.3f} ms  p99 {solo['p99_ms']:.3f} ms "
        f"(target p99 <= 2 ms; {solo['n']} changes)",
        flush=True,
    )
    server_cpu, began = cpu_seconds(servers), time.perf_counter()
    floor = await echo_fleet(ws_urls, args.robots, args.rate, args.seconds)
    echo_cpu = cpu_seconds(servers) - server_cpu
    floor["server_cpu_share"] = echo_cpu / (time.perf_counter() - began)
    floor["server_cpu_per_change_ms"] = echo_cpu * 1000 / floor["n"]
    print(
        f"echo fleet:     p50 {floor['p50_ms']:.3f} ms  p99 {floor['p99_ms']:.3f} ms "
        f"max {floor['max_ms']:.1f} ms (the fleet's load on the bare echo route; server CPU "
        f"{floor['server_cpu_share']:.0%} of a core); machine {_stalls(floor)}",
        flush=True,
    )
    for i in range(args.robots):
        put_task(server.url, f"robot{i:03d}", ["pick", "carry", "place", "hand_over"][i % 4])
    if len(servers) > 1:
        learnt = wait_for_robots(servers, args.robots + 1)  # and the single run's robot
        print(f"every replica had the {args.robots} robots {learnt:.2f} s after the last task "
              "was set (through the first replica)", flush=True)
    server_cpu, client_cpu = cpu_seconds(servers), time.process_time()
    many = await fleet(ws_urls, args.robots, args.rate, args.seconds)
    fleet_cpu = cpu_seconds(servers) - server_cpu
    many["server_cpu_share"] = fleet_cpu / many["wall_s"]
    many["server_cpu_per_change_ms"] = fleet_cpu * 1000 / max(1, many["changes_sent"])
    many["load_generator_cpu_share"] = (time.process_time() - client_cpu) / many["wall_s"]
    print(
        f"{args.robots} robots x {args.rate:g} Hz x {args.seconds:g} s: "
        f"p50 {many['p50_ms']:.3f} ms p99 {many['p99_ms']:.3f} ms max {many['max_ms']:.1f} ms "
        "(target p99 <= 15 ms); "
        f"{many['changes_sent']} changes, {many['decisions_received']} decisions, "
        f"{many['lost_or_out_of_order']} lost or out of order; p99 of each second "
        f"{many['p99_ms_by_second']}; CPU: server "
        f"{many['server_cpu_share']:.0%}, load generator {many['load_generator_cpu_share']:.0%} "
        "of a core",
        flush=True,
    )
    print(
        f"  machine {_stalls(many)}; {many['late']} decisions over {LATE_MS:g} ms, "
        f"{many['late_less_machine_stalls']} of them still over it less the machine's stalls "
        f"in their flight; p99 less the machine's stalls {many['p99_ms_less_machine_stalls']:.3f}"
        " ms",
        flush=True,
    )
    # The yardstick: what the server spends on one change against what the bare echo
    # of the same load costs it (a change is a frame in and one out there; here a change, its
    # decision and the worker's ack).
    ratio = many["server_cpu_per_change_ms"] / floor["server_cpu_per_change_ms"]
    print(
        f"  server CPU per change: {many['server_cpu_per_change_ms']:.3f} ms, echo "
        f"{floor['server_cpu_per_change_ms']:.3f} ms: {ratio:.2f}x the echo's (target <= 1.5x)",
        flush=True,
    )
    return {
        "baseline_echo": base,
        "one_robot": solo,
        "echo_fleet": floor,
        "fleet": many,
        "ratio_server_cpu_per_change_vs_echo": ratio,
    }


def _stalls(figures: dict[str, Any]) -> str:
    m = figures["machine"]
    return (
        f"stalled {m['share_of_time_stalled']:.1%} of the time ({m['stalls_over_2ms']} stalls "
        f"over 2 ms, {m['stalls_over_10ms']} over 10 ms, longest {m['max_stall_ms']:.1f} ms)"
    )


@contextlib.contextmanager
def fresh_store(server: str | None) -> Iterator[str]:
    """A fresh database for the replicas on ``server`` (or on a throwaway cluster), dropped
    (and the cluster stopped) afterwards."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    import tempfile

    from postgres import cluster, drop_database, fresh_database

    with contextlib.ExitStack() as stack:
        if server is None:
            # Not under a folder private to root: the cluster runs as postgres.
            started = stack.enter_context(
                cluster(Path(tempfile.mkdtemp(prefix="slipkb-bench-postgres-"))))
            server = started.url
        url = fresh_database(server)
        try:
            yield url
        finally:
            drop_database(server, url)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--single", type=int, default=2000, help="changes for one robot")
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--rate", type=float, default=10.0, help="changes per robot per second")
    parser.add_argument("--seconds", type=float, default=10.0, help="duration of the fleet run")
    parser.add_argument(
        "--ws", default="auto", help="the server's WebSocket implementation (slipkb serve --ws)"
    )
    parser.add_argument("--replicas", type=int, default=0,
                        help="N replicas on one PostgreSQL store (0: one server, embedded stores)")
    parser.add_argument("--store", default=None, metavar="URL",
                        help="with --replicas: a PostgreSQL server whose user may create a "
                        "database (default: a throwaway cluster started here)")
    parser.add_argument("--stall-probe", type=float, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.stall_probe is not None:  # the probe process (see StallProbe)
        stall_probe(args.stall_probe)
        return 0
    if has_module("uvloop"):
        import uvloop

        uvloop.install()
    extra = ["--ws", args.ws] if args.ws != "auto" else []
    env = {"SLIPKB_BENCH_ROUTES": "1"}
    with contextlib.ExitStack() as stack:
        servers: list[Server] = []
        if args.replicas:
            url = stack.enter_context(fresh_store(args.store))
            for i in range(args.replicas):
                # Started one after another: the first imports the knowledge base.
                servers.append(stack.enter_context(Server(
                    free_port(), env=env,
                    extra=[*extra, "--store", url, "--replica", f"bench-{i + 1}"])))
        else:
            servers.append(stack.enter_context(Server(free_port(), env=env, extra=extra)))
        figures = asyncio.run(run(args, servers))
        figures["server_histogram"] = server_histogram(servers[0].url)
        command = servers[0].command
    shape = (f"{args.replicas} replicas on one PostgreSQL store" if args.replicas
             else "one uvicorn worker, embedded stores")
    report = {
        "benchmark": "bench_push",
        "machine": machine(),
        "server": command + f"  (env SLIPKB_BENCH_ROUTES=1; {shape})",
        "replicas": args.replicas,
        "load_generator": "this script in its own process: asyncio websockets "
        + ("on uvloop" if has_module("uvloop") else "on asyncio"),
        "command": "python bench/bench_push.py " + " ".join(sys.argv[1:]),
        "targets": {"one_robot_p99_ms": 2.0, "fleet_p99_ms": 15.0},
        **figures,
        "ratio_one_robot_p50_vs_echo": figures["one_robot"]["p50_ms"]
        / figures["baseline_echo"]["p50_ms"],
        "ratio_fleet_p99_vs_echo_fleet": figures["fleet"]["p99_ms"]
        / figures["echo_fleet"]["p99_ms"],
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "bench_push.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    m = report["machine"]
    print(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}")
    print(f"server: {report['server']}")
    print(f"load generator: {report['load_generator']}")
    print(f"server-side histogram: {figures['server_histogram']}; wrote {path}")
    return 0 if figures["fleet"]["lost_or_out_of_order"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
