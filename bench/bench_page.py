"""The operator's page under a fleet: first render of the fleet view, and live updates.

A real ``slipkb serve`` subprocess (no tokens, loopback), robots that are real WebSocket worker
connections from this script (each says hello with a motion context, so each has a decision),
and Debian's chromium driven by Playwright (the same browser as the tests).

1. **First render** at several fleet sizes (``--sizes``): the seconds from opening ``/#/fleet``
   to every robot's row in the table, and the page's own ``firstRenderMs`` (from navigation
   start); growth fitted as an exponent (time ~ robots^k).
2. **Live updates** at the largest size: every robot changes its motion context ``--rate``
   times a second (hold <-> move_base, phases spread evenly), so the fleet stream carries one
   ``decision`` event per change. Two tabs of the same browser follow the same stream: the page,
   and a bare reader (``fetch`` of ``/v1/events`` that parses each event and does nothing else),
   the baseline. Lag = the time a row was written (page) or an event parsed (bare) minus the
   event's ``t`` (the service's clock; one machine, one clock). Reported per half of the run,
   so a tab that falls behind shows as a growing lag; with the events rendered against those
   received, the frames per second of the page while it runs, and how long a keystroke in the
   filter box takes to show its result.

    python bench/bench_page.py [--sizes 125,250,500] [--rate 1] [--seconds 20]

Writes ``bench/results/bench_page.json``.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import shutil
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Server, fit_exponent, free_port, machine, write_results
from playwright.async_api import Page, async_playwright
from slipkb.ontology.protocol import Hello, MotionChange
from websockets.asyncio.client import ClientConnection, connect

CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
SENSORS = ["tactile_sensor", "wrench_sensor"]
MOTIONS = ("hold", "move_base")

#: A bare reader of the fleet stream, run in a tab of its own: the baseline of the page.
BARE_READER = """async () => {
    window.bare = {events: 0, lag: []};
    const response = await fetch('/v1/events');
    const reader = response.body.getReader();
    const decoder = new TextDecoder();
    let buffer = '';
    for (;;) {
        const {value, done} = await reader.read();
        if (done) return;
        buffer += decoder.decode(value, {stream: true});
        let end;
        while ((end = buffer.indexOf('\\n\\n')) >= 0) {
            const block = buffer.slice(0, end);
            buffer = buffer.slice(end + 2);
            const data = block.split('\\n').find((l) => l.startsWith('data: '));
            if (!data || !block.includes('event: decision')) continue;
            const event = JSON.parse(data.slice(6));
            window.bare.events++;
            window.bare.lag.push(Date.now() - event.t * 1000);
        }
    }
}"""


class Fleet:
    """Robots as worker connections, each with a motion context (so each has a decision)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.ws_url = url.replace("http://", "ws://")
        self.links: list[ClientConnection] = []
        self.readers: list[asyncio.Task[None]] = []
        self.sent = 0

    async def grow(self, robots: int) -> None:
        """Register robots up to ``robots``, each with a task and a connected worker."""
        start = len(self.links)
        names = [f"robot{i:04d}" for i in range(start, robots)]
        await asyncio.gather(*(asyncio.to_thread(_put_task, self.url, n) for n in names[:1]))
        for chunk in range(0, len(names), 50):  # tasks over HTTP, 50 at a time
            await asyncio.gather(*(asyncio.to_thread(_put_task, self.url, n)
                                   for n in names[chunk:chunk + 50]))
        for name in names:
            ws = await connect(f"{self.ws_url}/v1/robots/{name}/worker", max_queue=None)
            await ws.send(Hello(motion=MOTIONS[0], sensors=SENSORS).model_dump_json())
            await ws.recv()  # its first decision
            self.links.append(ws)
            self.readers.append(asyncio.create_task(_drain(ws)))

    async def change(self, rate: float, seconds: float) -> None:
        """Every robot changes its motion ``rate`` times a second for ``seconds``."""
        n = len(self.links)
        period = 1.0 / rate
        start = time.perf_counter() + 0.2
        ticks = int(seconds * rate)

        async def robot(index: int, ws: ClientConnection) -> None:
            offset = period * index / n
            for k in range(ticks):
                await asyncio.sleep(max(0.0, start + offset + k * period - time.perf_counter()))
                motion = MOTIONS[(k + 1) % 2]
                await ws.send(MotionChange(motion=motion, confidence=0.9).model_dump_json())
                self.sent += 1

        await asyncio.gather(*(robot(i, ws) for i, ws in enumerate(self.links)))

    async def close(self) -> None:
        for task in self.readers:
            task.cancel()
        await asyncio.gather(*(ws.close() for ws in self.links), return_exceptions=True)


def _put_task(url: str, robot: str) -> None:
    request = urllib.request.Request(
        f"{url}/v1/robots/{robot}/task", data=b'{"task": "carry"}', method="PUT",
        headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        response.read()


async def _drain(ws: ClientConnection) -> None:
    try:
        async for _ in ws:
            pass
    except Exception:  # the connection closed at the end: nothing to report
        return


def percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]



async def first_render(page: Page, url: str, robots: int) -> dict[str, float]:
    began = time.perf_counter()
    await page.goto(f"{url}/#/fleet")
    await page.wait_for_function(
        f"() => document.querySelectorAll('#fleet-table tr[data-robot]').length >= {robots}",
        timeout=60_000)
    seconds = time.perf_counter() - began
    own = await page.evaluate("window.slipkbStats.firstRenderMs")
    return {"robots": robots, "seconds_to_all_rows": seconds, "page_first_render_ms": own}


async def live(page: Page, bare: Page, fleet: Fleet, rate: float, seconds: float
               ) -> dict[str, Any]:
    await bare.evaluate(f"() => {{ ({BARE_READER})(); }}")
    await page.evaluate("""() => {
        window.frames_ = 0;
        const tick = () => { window.frames_++; requestAnimationFrame(tick); };
        requestAnimationFrame(tick);
        window.slipkbStats.lagMs.length = 0; window.slipkbStats.maxLagMs = 0;
    }""")
    await asyncio.sleep(1.0)
    before = await page.evaluate("[window.slipkbStats.fleetEvents, "
                                 "window.slipkbStats.fleetRendered, window.frames_]")
    bare_before = await bare.evaluate("window.bare.events")
    load = asyncio.create_task(fleet.change(rate, seconds))
    halves: list[dict[str, Any]] = []
    keystroke_ms: list[float] = []
    for _ in range(2):
        await bare.evaluate("window.bare.lag.length = 0")
        await page.evaluate("window.slipkbStats.lagMs.length = 0")
        lags: list[float] = []
        bare_lags: list[float] = []
        t_end = time.perf_counter() + seconds / 2
        while time.perf_counter() < t_end:
            await asyncio.sleep(1.0)
            lags += await page.evaluate("window.slipkbStats.lagMs.splice(0)")
            bare_lags += await bare.evaluate("window.bare.lag.splice(0)")
        # Responsiveness: a keystroke in the filter box, and the table filtered.
        began = time.perf_counter()
        await page.fill("#fleet-filter", "robot000")
        await page.wait_for_function(
            "() => document.querySelectorAll('#fleet-table tbody tr[data-robot]:not([hidden])')"
            ".length <= 10", timeout=10_000)
        keystroke_ms.append((time.perf_counter() - began) * 1000)
        await page.fill("#fleet-filter", "")
        halves.append({
            "page_lag_ms_p50": percentile(lags, 0.5), "page_lag_ms_p99": percentile(lags, 0.99),
            "bare_lag_ms_p50": percentile(bare_lags, 0.5),
            "bare_lag_ms_p99": percentile(bare_lags, 0.99),
            "page_rows_written": len(lags), "bare_events": len(bare_lags),
        })
    await load
    await asyncio.sleep(1.5)  # the last events arrive
    after = await page.evaluate("[window.slipkbStats.fleetEvents, "
                                "window.slipkbStats.fleetRendered, window.frames_, "
                                "window.slipkbStats.maxLagMs, window.slipkbStats.streamConnects]")
    bare_after = await bare.evaluate("window.bare.events")
    elapsed = seconds + 1.5
    return {
        "changes_sent": fleet.sent,
        "page_events_received": after[0] - before[0],
        "page_events_rendered": after[1] - before[1],
        "bare_events_received": bare_after - bare_before,
        "page_frames_per_second": (after[2] - before[2]) / elapsed,
        "page_max_lag_ms": after[3],
        "page_stream_connects": after[4],
        "keystroke_to_filtered_ms": keystroke_ms,
        "halves": halves,
    }


async def run(args: argparse.Namespace, server: Server) -> dict[str, Any]:
    sizes = sorted(int(s) for s in args.sizes.split(","))
    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("bench_page: no chromium (apt-get install chromium)")
    fleet = Fleet(server.url)
    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        context = await browser.new_context(viewport={"width": 1280, "height": 800})
        renders = []
        for size in sizes:
            await fleet.grow(size)
            page = await context.new_page()  # alone in its window: visible
            renders.append(await first_render(page, server.url, size))
            print(f"first render, {size} robots: all rows in "
                  f"{renders[-1]['seconds_to_all_rows']:.3f} s (page's own first render at "
                  f"{renders[-1]['page_first_render_ms']:.0f} ms after navigation)", flush=True)
            if size != sizes[-1]:
                await page.close()
                await context.close()
                context = await browser.new_context(viewport={"width": 1280, "height": 800})
        # In a context (a window) of its own: a second tab of the page's window would hide
        # the page, and a hidden page gets no animation frames and its timers once a second.
        bare = await (await browser.new_context()).new_page()
        await bare.goto(f"{server.url}/v1/health")
        visibility = await page.evaluate("document.visibilityState")
        if visibility != "visible":
            raise SystemExit(f"bench_page: the page is {visibility}, its timing would be "
                             "throttled; nothing measured")
        updates = await live(page, bare, fleet, args.rate, args.seconds)
        await fleet.close()
        await browser.close()
    exponent = fit_exponent(sizes, [r["seconds_to_all_rows"] for r in renders]) \
        if len(sizes) > 1 else math.nan
    return {"sizes": sizes, "first_render": renders, "first_render_exponent": exponent,
            "rate_per_robot": args.rate, "seconds": args.seconds, "live": updates}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="125,250,500")
    parser.add_argument("--rate", type=float, default=1.0, help="changes per robot per second")
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    with Server(free_port(), extra=["--max-robots", "20000"]) as server:
        figures = asyncio.run(run(args, server))
    figures["machine"] = machine()
    figures["command"] = "python bench/bench_page.py " + " ".join(sys.argv[1:])
    live_ = figures["live"]
    print(f"first render exponent (seconds ~ robots^k over {figures['sizes']}): "
          f"k = {figures['first_render_exponent']:.2f}")
    print(f"live: {live_['changes_sent']} changes sent; page received "
          f"{live_['page_events_received']}, rendered {live_['page_events_rendered']}; bare "
          f"reader received {live_['bare_events_received']}; page at "
          f"{live_['page_frames_per_second']:.1f} frames/s; stream connects "
          f"{live_['page_stream_connects']}")
    for i, half in enumerate(live_["halves"], 1):
        ratio = half["page_lag_ms_p99"] / half["bare_lag_ms_p99"] \
            if half["bare_lag_ms_p99"] > 0 else math.nan
        print(f"  half {i}: lag p50/p99 page {half['page_lag_ms_p50']:.0f}/"
              f"{half['page_lag_ms_p99']:.0f} ms, bare {half['bare_lag_ms_p50']:.0f}/"
              f"{half['bare_lag_ms_p99']:.0f} ms (p99 ratio {ratio:.2f})")
    print(f"  keystroke in the filter to the filtered table: "
          f"{', '.join(f'{v:.0f}' for v in live_['keystroke_to_filtered_ms'])} ms")
    write_results("bench_page", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
