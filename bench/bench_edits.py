"""Live edits of the knowledge base: edit to acknowledged decision, decide p99 under edits, crashes.

The server is a real ``slipkb serve --kb DIR`` subprocess (uvicorn, one worker, httptools and
uvloop when installed) on a copy of the packaged knowledge base in a temporary folder, which it
keeps as a git history of revisions. Writes are real HTTP requests from this process
(``http.client``, one keep-alive connection); the worker is an asyncio ``websockets`` client in
a thread of this process that speaks the worker protocol (:mod:`slipkb.ontology.protocol`) and
acknowledges every decision, as ``bench_push.py``'s robots do.

1. ranking change -> acknowledged new decision: robot ``bench`` works in motion context
   ``move_arm`` on task ``hand_over`` (no decision case pins that pair); each change swaps the
   ranks of the tactile and the combined detector for ``move_arm`` (``POST /v1/kb/changes``),
   so the worker's detector switches every time. Timed from sending the write to the worker's
   ack of a decision with the new detector; ``--reps`` changes, alternating, with the OWL check
   (HermiT) off and, where Java is, on (two server runs). Target: median and p95 < 1 s with the
   OWL check off.
2. decide p99 under edits: ``wrk`` (one thread, ``--concurrency`` keep-alive connections,
   ``bench_service.py``'s bodies) on ``POST /v1/decide`` for ``--duration`` s, idle and then
   while a thread applies the same ranking changes back to back; ``--rounds`` of each,
   alternating, median kept. Target: p99 under edits <= 2 x idle.
3. crash durability: a writer puts ``rules/bench_marker.lp`` with a counter (``% n``) again
   and again while the service is killed with SIGKILL after a random (seeded) delay and
   restarted, ``--kills`` times. A write that got no answer is retried with the same content
   unless it is in the history already (a client's retry). Afterwards: every acknowledged
   change is the revision it was acknowledged as, every counter committed is in the history
   exactly once and in order, the working tree equals the newest revision after every restart
   (``git status``, and ``GitRevisionStore``), the service was ready after every restart, and
   ``git log`` and ``git fsck`` read the whole history.

The machine is shared (2 cores; other work runs beside it): the figures are noisy.

    python bench/bench_edits.py [--reps 20] [--owl-reps 10] [--duration 5] [--rounds 3]
                                [--concurrency 1] [--kills 50] [--seed 1]
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, NotReady, Server, copy_kb, free_port, machine
from bench_service import lua_script, run_wrk
from slipkb.ontology.protocol import Ack, DecisionMessage, Hello
from slipkb.service.kb.revisions import GitRevisionStore
from websockets.asyncio.client import connect

ROBOT = "bench"
MOTION, TASK = "move_arm", "hand_over"
SENSORS = ["tactile_sensor", "wrench_sensor"]
TACTILE, COMBINED = "tactile_slip_detector", "combined_slip_detector"
MARKER = "rules/bench_marker.lp"


def ranking(first: str, second: str) -> bytes:
    """The change that ranks ``first`` 1 and ``second`` 2 for ``move_arm``."""
    return json.dumps({"changes": [
        {"op": "set_detector_rank", "detector": first, "motion": MOTION, "rank": 1},
        {"op": "set_detector_rank", "detector": second, "motion": MOTION, "rank": 2},
    ]}).encode()


#: The two states a change alternates between: (body, the detector robot bench then gets).
STATES = [(ranking(TACTILE, COMBINED), TACTILE), (ranking(COMBINED, TACTILE), COMBINED)]



def spread(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    if not ordered:
        return {"n": 0}

    def pick(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]

    return {"n": len(ordered), "median": statistics.median(ordered), "p95": pick(0.95),
            "max": ordered[-1], "min": ordered[0]}


class Http:
    """One keep-alive HTTP/1.1 connection to the service."""

    def __init__(self, port: int, timeout: float = 60.0) -> None:
        self._conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
        self._conn.request(method, path, body=body, headers=headers or {})
        response = self._conn.getresponse()
        data = response.read()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, data

    def json(self, method: str, path: str, body: Any = None,
             headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], Any]:
        raw = None if body is None else body if isinstance(body, bytes) else json.dumps(
            body).encode()
        status, head, data = self.request(
            method, path, raw, {"content-type": "application/json", **(headers or {})})
        return status, head, json.loads(data) if data else None

    def etag(self) -> str:
        status, head, _ = self.request("GET", "/v1/kb")
        if status != 200:
            raise SystemExit(f"GET /v1/kb: {status} (is the history on?)")
        return head["etag"]

    def close(self) -> None:
        self._conn.close()


class Worker:
    """A detector worker in a thread: hello in ``move_arm``, then an ack for every decision.

    ``acks`` holds (time acknowledged, detector, decision_seq), in order.
    """

    def __init__(self, port: int) -> None:
        self.url = f"ws://127.0.0.1:{port}/v1/robots/{ROBOT}/worker"
        self.acks: list[tuple[float, str | None, int]] = []
        self._changed = threading.Condition()
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=asyncio.run, args=(self._run(),), daemon=True)

    def __enter__(self) -> Worker:
        self._thread.start()
        self.wait(lambda a: True, 0, 10)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)

    async def _run(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        async with connect(self.url) as ws:
            await ws.send(Hello(motion=MOTION, confidence=1.0, sensors=SENSORS).model_dump_json())

            async def receive() -> None:
                async for text in ws:
                    message = DecisionMessage.model_validate_json(text)
                    detector = message.detector.name if message.detector else None
                    await ws.send(Ack(
                        decision_seq=message.decision_seq, detector=detector,
                        controller=message.controller.name if message.controller else None,
                    ).model_dump_json())
                    now = time.perf_counter()
                    with self._changed:
                        self.acks.append((now, detector, message.decision_seq))
                        self._changed.notify_all()

            task = asyncio.create_task(receive())
            await self._stop.wait()
            task.cancel()

    def wait(self, match: Callable[[tuple[float, str | None, int]], bool], start: int,
             timeout: float) -> tuple[float, str | None, int]:
        """The first ack from index ``start`` on that ``match``es (waits up to ``timeout``)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for ack in self.acks[start:]:
                    if match(ack):
                        return ack
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SystemExit(f"the worker acknowledged no matching decision in {timeout} s")
                self._changed.wait(left)


def serve(kb: Path, *, owl: bool) -> Server:
    return Server(free_port(), env={"SLIPKB_OWL_CHECK": "true" if owl else "false"},
                  extra=["--kb", str(kb)])


def change(client: Http, etag: str, body: bytes) -> tuple[str, dict[str, Any]]:
    status, head, answer = client.json("POST", "/v1/kb/changes", body, {"If-Match": etag})
    if status != 200:
        raise SystemExit(f"POST /v1/kb/changes: {status} {answer}")
    return head["etag"], answer


# --- 1. ranking change -> acknowledged decision ---------------------------------------------


def edit_to_ack(tmp: Path, reps: int, *, owl: bool) -> dict[str, Any]:
    kb = copy_kb(tmp / ("owl" if owl else "plain"))
    server = serve(kb, owl=owl)
    ready = server.start()
    try:
        client = Http(server.port)
        status, _, _ = client.json("PUT", f"/v1/robots/{ROBOT}/task", {"task": TASK})
        if status != 200:
            raise SystemExit(f"PUT task: {status}")
        to_ack, to_answer = [], []
        with Worker(server.port) as worker:
            first = worker.acks[0][1]
            if first != COMBINED:
                raise SystemExit(f"robot {ROBOT} starts with {first}, expected {COMBINED}")
            etag = client.etag()
            for i in range(reps + 1):  # the first is a warm-up
                body, detector = STATES[i % 2]
                seen = len(worker.acks)
                sent = time.perf_counter()
                etag, answer = change(client, etag, body)
                answered = time.perf_counter()
                acked, _, _ = worker.wait(lambda a, d=detector: a[1] == d, seen, 60)
                if ROBOT not in answer["pushed"]:
                    raise SystemExit(f"revision {answer['kb_revision']} pushed nothing to {ROBOT}")
                _, _, robot = client.json("GET", f"/v1/robots/{ROBOT}")
                if robot["acknowledged"]["detector"] != detector:
                    raise SystemExit(f"the service has {robot['acknowledged']} acknowledged")
                if i:
                    to_ack.append(acked - sent)
                    to_answer.append(answered - sent)
        client.close()
    finally:
        server.__exit__()
    return {
        "owl_check": owl, "server": server.command, "ready_s": ready, "changes": reps,
        "write_to_ack_s": spread(to_ack), "write_to_response_s": spread(to_answer),
    }


# --- 2. decide p99 under edits --------------------------------------------------------------


class EditLoop:
    """Applies the two ranking changes back to back in a thread until stopped."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.applied = 0
        self.seconds: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> EditLoop:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(120)

    def _run(self) -> None:
        client = Http(self.port)
        etag = client.etag()
        while not self._stop.is_set():
            began = time.perf_counter()
            etag, _ = change(client, etag, STATES[self.applied % 2][0])
            self.seconds.append(time.perf_counter() - began)
            self.applied += 1
        client.close()


def decide_under_edits(tmp: Path, duration: int, rounds: int, concurrency: int
                       ) -> dict[str, Any]:
    if shutil.which("wrk") is None:
        return {"skipped": "wrk is not installed (apt-get install -y wrk)"}
    kb = copy_kb(tmp / "decide")
    script = tmp / "post.lua"
    script.write_text(lua_script())
    server = serve(kb, owl=False)
    server.start()
    url = server.url + "/v1/decide"
    runs: dict[str, list[dict[str, Any]]] = {"idle": [], "edits": []}
    applied, edit_seconds = 0, []
    try:
        run_wrk(url, script, concurrency, 1)  # warm-up
        for _ in range(rounds):
            runs["idle"].append(run_wrk(url, script, concurrency, duration))
            with EditLoop(server.port) as loop:
                runs["edits"].append(run_wrk(url, script, concurrency, duration))
            applied += loop.applied
            edit_seconds += loop.seconds
    finally:
        server.__exit__()
    idle = statistics.median(r["p99_ms"] for r in runs["idle"])
    edits = statistics.median(r["p99_ms"] for r in runs["edits"])
    return {
        "server": server.command, "concurrency": concurrency, "duration_s": duration,
        "rounds": rounds, "idle": runs["idle"], "edits": runs["edits"],
        "p99_ms_idle": idle, "p99_ms_edits": edits, "ratio": edits / idle,
        "edits_applied": applied, "edit_s": spread(edit_seconds),
        "errors": sum(r["socket_errors"] + r["non2xx"] for rs in runs.values() for r in rs),
    }


# --- 3. crash durability --------------------------------------------------------------------


def marker(n: int) -> bytes:
    return f"% bench_edits crash loop, write {n}\n".encode()


class Writer:
    """Writes the marker with counters from ``n`` on until the service goes away.

    A write without an answer is retried with the same content, unless the file already has it
    (then it was committed, just not acknowledged). ``acked`` holds (n, revision, kb_hash).
    """

    def __init__(self, port: int, n: int) -> None:
        self.port, self.n = port, n
        self.acked: list[tuple[int, int, str]] = []
        self.failures: list[str] = []
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self) -> None:
        self._thread.join(60)

    def _run(self) -> None:
        client = Http(self.port, timeout=30)
        try:
            status, head, body = client.request("GET", f"/v1/kb/files/{MARKER}")
            if status == 200 and body == marker(self.n):
                self.n += 1  # the unanswered write of the last life was committed
            elif status not in (200, 404):
                self.failures.append(f"GET {MARKER}: {status} {body[:300]!r}")
                return
            etag = head["etag"] if status == 200 else client.etag()
            while True:
                status, head, body = client.request(
                    "PUT", f"/v1/kb/files/{MARKER}", marker(self.n), {"If-Match": etag})
                if status != 200:
                    self.failures.append(f"PUT {MARKER} (write {self.n}): {status} "
                                         f"{body[:300]!r}")
                    return
                answer = json.loads(body)
                self.acked.append((self.n, answer["kb_revision"], answer["kb_hash"]))
                etag = head["etag"]
                self.n += 1
        except (OSError, http.client.HTTPException):
            return  # killed: the service is gone
        finally:
            client.close()


def tree_problems(kb: Path) -> list[str]:
    """How the working tree differs from the newest revision (none after a repair)."""
    problems = []
    if shutil.which("git"):
        status = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(kb), "status", "--porcelain",
             "--untracked-files=no"], capture_output=True, text=True, check=False)
        if status.returncode != 0 or status.stdout.strip():
            problems.append(f"git status: {status.returncode} {status.stdout.strip()}"
                            f"{status.stderr.strip()}"[:500])
    store = GitRevisionStore.read(kb)
    try:
        changed = store.working_changes()
        if changed:
            problems.append(f"working tree differs from revision {store.head().number}: "
                            f"{sorted(changed)}")
        head = store.head()
        if head.author == "disk":  # the service found the files half-written and took them
            problems.append(f"revision {head.number} was taken from the disk: {head.message}")
    finally:
        store.close()
    return problems


def history_problems(kb: Path, acked: list[tuple[int, int, str]]
                     ) -> tuple[list[str], int, int]:
    """Every acknowledged write where it was acknowledged; every counter once, in order.

    Returns the problems, the newest revision and how many writes the history holds.
    """
    problems = []
    store = GitRevisionStore.read(kb)
    try:
        head = store.head().number
        counters = []
        for number in range(1, head + 1):
            content = store.files(number).get(MARKER)
            if content is not None:
                counters.append(int(content.decode().rsplit(" ", 1)[1]))
        if counters != list(range(1, len(counters) + 1)):
            problems.append(f"counters in the history are not 1..{len(counters)}: {counters}")
        for n, number, kb_hash in acked:
            if number > head:
                problems.append(f"write {n}, acknowledged as revision {number}, is lost "
                                f"(head {head})")
                continue
            revision = store.get(number)
            if store.files(number).get(MARKER) != marker(n) or revision.kb_hash != kb_hash:
                problems.append(f"revision {number} is not write {n} as acknowledged")
    finally:
        store.close()
    if shutil.which("git"):
        for args in (["log", "--format=%H"], ["fsck", "--no-dangling"]):
            run = subprocess.run(["git", "-C", str(kb), *args], capture_output=True, text=True,
                                 check=False)
            if run.returncode != 0:
                problems.append(f"git {' '.join(args)}: {run.returncode} {run.stderr[:500]}")
            elif args[0] == "log" and len(run.stdout.split()) != head:
                problems.append(f"git log reads {len(run.stdout.split())} commits, not {head}")
    return problems, head, len(counters)


def crash_loop(tmp: Path, kills: int, seed: int, max_delay: float) -> dict[str, Any]:
    rng = random.Random(seed)
    kb = copy_kb(tmp / "crash")
    server = serve(kb, owl=False)
    acked: list[tuple[int, int, str]] = []
    failures: list[str] = []
    ready: list[float] = []
    n = 1
    for life in range(kills + 1):
        try:
            ready.append(server.start())
        except NotReady as exc:
            failures.append(f"start {life}: {exc}"[:2000])
            break
        problems = tree_problems(kb)
        failures += [f"after restart {life}: {p}" for p in problems]
        if life == kills:
            break
        writer = Writer(server.port, n)
        writer.start()
        time.sleep(rng.uniform(0.0, max_delay))
        server.kill()
        writer.join()
        acked += writer.acked
        failures += writer.failures
        n = writer.n
        if life % 10 == 9:
            print(f"  {life + 1} kills, {len(acked)} writes acknowledged", flush=True)
    if server.proc is not None and server.proc.poll() is None:
        server.__exit__()
    problems, head, committed = history_problems(kb, acked)
    failures += problems
    return {
        "server": server.command, "kills": kills, "seed": seed, "max_delay_s": max_delay,
        "restarts": len(ready) - 1, "acknowledged": len(acked), "revisions": head,
        "committed_unacknowledged": committed - len(acked),
        "restart_s": spread(ready[1:]), "failures": len(failures),
        "problems": failures[:20],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20, help="ranking changes, OWL check off")
    parser.add_argument("--owl-reps", type=int, default=10, help="ranking changes, OWL check on")
    parser.add_argument("--duration", type=int, default=5, help="seconds per wrk run")
    parser.add_argument("--rounds", type=int, default=3, help="wrk runs idle and under edits")
    parser.add_argument("--concurrency", type=int, default=1, help="wrk connections")
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--max-delay", type=float, default=2.0,
                        help="a kill comes 0 to this many seconds after the service is ready")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--parts", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3])
    args = parser.parse_args()
    report: dict[str, Any] = {
        "benchmark": "bench_edits",
        "machine": machine(),
        "command": "python bench/bench_edits.py " + " ".join(sys.argv[1:]),
        "targets": {"write_to_ack_s_without_owl": 1.0, "decide_p99_ratio_under_edits": 2.0,
                    "crash_failures": 0},
    }
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench-edits-") as folder:
        tmp = Path(folder)
        if 1 in args.parts:
            runs = [edit_to_ack(tmp, args.reps, owl=False)]
            if shutil.which("java"):
                runs.append(edit_to_ack(tmp, args.owl_reps, owl=True))
            else:
                report["owl_check_not_measured"] = "java is not on PATH"
                print("java is not on PATH: the OWL check (HermiT) is not measured")
            report["edit_to_ack"] = runs
            for run in runs:
                ack, answer = run["write_to_ack_s"], run["write_to_response_s"]
                owl = "on " if run["owl_check"] else "off"
                print(
                    f"ranking change -> worker's ack, OWL check {owl}: median "
                    f"{ack['median'] * 1000:.0f} ms, p95 {ack['p95'] * 1000:.0f} ms, "
                    f"max {ack['max'] * 1000:.0f} ms ({run['changes']} changes"
                    + ("; target < 1 s" if not run["owl_check"] else "")
                    + f"); HTTP answer: median {answer['median'] * 1000:.0f} ms",
                    flush=True,
                )
            ok &= runs[0]["write_to_ack_s"]["p95"] < 1.0
        if 2 in args.parts:
            figures = decide_under_edits(tmp, args.duration, args.rounds, args.concurrency)
            report["decide_under_edits"] = figures
            if "skipped" in figures:
                print(figures["skipped"])
            else:
                print(
                    f"POST /v1/decide p99 (wrk -c{args.concurrency}): idle "
                    f"{figures['p99_ms_idle']:.2f} ms, under edits {figures['p99_ms_edits']:.2f}"
                    f" ms, ratio {figures['ratio']:.2f} (target <= 2); "
                    f"{figures['edits_applied']} edits applied meanwhile, each "
                    f"{figures['edit_s']['median'] * 1000:.0f} ms median; "
                    f"{figures['errors']} errors",
                    flush=True,
                )
                ok &= figures["errors"] == 0
        if 3 in args.parts:
            print(f"crash loop: {args.kills} SIGKILLs ...", flush=True)
            crash = crash_loop(tmp, args.kills, args.seed, args.max_delay)
            report["crash"] = crash
            print(
                f"crash durability: {crash['kills']} kills, {crash['restarts']} restarts, "
                f"{crash['acknowledged']} writes acknowledged, {crash['revisions']} revisions, "
                f"{crash['failures']} failures (target 0); restart to ready median "
                f"{crash['restart_s'].get('median', float('nan')):.2f} s",
                flush=True,
            )
            for problem in crash["problems"]:
                print(f"  {problem}")
            ok &= crash["failures"] == 0
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "bench_edits.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    m = report["machine"]
    print(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}, load {m['load_average']}")
    print(f"wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
