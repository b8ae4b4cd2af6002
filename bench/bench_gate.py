"""What the access gate costs one request, in-process (no server, no network noise).

A ``POST /v1/decide`` scope goes through ``auth.AccessGate`` in front of an ASGI app that
only answers 200, built from the real app's routes: without tokens (the local principal),
with the ``Host`` guard ``slipkb serve`` sets without tokens, and with a tokens file (a
``read`` token: its SHA-256, the constant-time compare, its rate bucket), beside the same
app called without the gate (the baseline, measured in the same run). Each figure is the
median of ``--rounds`` runs of ``--calls`` requests.

    python bench/bench_gate.py [--calls 20000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results
from slipkb.service.access import RateLimiter, TokenRegistry, new_token, write_tokens
from slipkb.service.http.app import create_app
from slipkb.service.http.auth import AccessGate, routes_of
from slipkb.service.http.server import LOOPBACK_HOSTS
from slipkb.service.http.settings import Settings


async def _ok(scope: Any, receive: Any, send: Any) -> None:
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"{}"})


async def _receive() -> dict[str, Any]:
    return {"type": "http.request", "body": b"{}", "more_body": False}


async def _send(message: Any) -> None:
    return None


def _scope(path: str, token: str | None) -> dict[str, Any]:
    headers = [(b"host", b"127.0.0.1:8000"), (b"content-type", b"application/json"),
               (b"content-length", b"40"), (b"user-agent", b"wrk"), (b"accept", b"*/*")]
    if token is not None:
        headers.append((b"authorization", f"Bearer {token}".encode()))
    return {"type": "http", "method": "POST", "path": path, "headers": headers}


async def _per_call_us(app: Any, scope: dict[str, Any], calls: int) -> float:
    began = time.perf_counter()
    for _ in range(calls):
        await app(dict(scope), _receive, _send)
    return (time.perf_counter() - began) / calls * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    routes = routes_of(create_app(Settings(bench_routes=True)))
    limiter = RateLimiter(1e9, 1e9)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "tokens.json"
        record, secret = new_token("bench", ["read"])
        write_tokens(path, [record])
        registry = TokenRegistry(path)
        local = AccessGate(_ok, routes=routes, tokens=None, limiter=limiter,
                           allowed_origins=frozenset())
        # As `slipkb serve` runs without tokens: only loopback names as Host.
        guarded = AccessGate(_ok, routes=routes, tokens=None, limiter=limiter,
                             allowed_origins=frozenset(),
                             allowed_hosts=frozenset(LOOPBACK_HOSTS))
        tokens = AccessGate(_ok, routes=routes, tokens=registry, limiter=limiter,
                            allowed_origins=frozenset())
        cases = {
            "no gate": (_ok, _scope("/v1/decide", None)),
            "gate, no tokens (local principal)": (local, _scope("/v1/decide", None)),
            "gate, no tokens, Host guard (serve)": (guarded, _scope("/v1/decide", None)),
            "gate, read token": (tokens, _scope("/v1/decide", secret)),
            "gate, templated path, read token": (tokens, _scope("/v1/robots/r1", secret)),
        }
        rounds: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(args.rounds):  # interleaved, so a busy moment hits every case alike
            for name, (app, scope) in cases.items():
                rounds[name].append(asyncio.run(_per_call_us(app, scope, args.calls)))
    base = statistics.median(rounds["no gate"])
    results = []
    for name, values in rounds.items():
        us = statistics.median(values)
        results.append({"case": name, "us_per_request": round(us, 3),
                        "gate_us": round(us - base, 3), "ratio_to_no_gate": round(us / base, 2),
                        "rounds_us": [round(v, 3) for v in values]})
        print(f"{name:36s} {us:7.2f} us/request  (gate {us - base:+6.2f} us, "
              f"x{us / base:.2f} of no gate)")
    report = {"benchmark": "bench_gate", "machine": machine(),
              "command": "python bench/bench_gate.py " + " ".join(sys.argv[1:]),
              "calls": args.calls, "rounds": args.rounds, "results": results}
    write_results("bench_gate", report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
