"""Per-token request rates: a token bucket each (refilled at ``rate`` per second, ``burst`` deep).

Time is ``time.monotonic`` unless a clock is given (the tests step it by hand).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class _Bucket:
    rate: float
    burst: float
    tokens: float
    stamp: float


class RateLimiter:
    """Token buckets by key (a token's id).

    Args:
        rate: requests per second a key may make on average (its own rate overrides it).
        burst: how many it may make at once.
        clock: seconds, monotonic.
    """

    def __init__(
        self, rate: float, burst: float, *, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not (rate > 0 and burst >= 1):
            raise ValueError(f"rate must be > 0 and burst >= 1 (got rate={rate}, burst={burst})")
        self.rate, self.burst = rate, burst
        self._clock = clock
        self._buckets: dict[str, _Bucket] = {}

    def take(self, key: str, rate: float | None = None) -> float:
        """Spend one request of ``key``: 0.0 when allowed, else the seconds until one is."""
        now = self._clock()
        rate = rate or self.rate
        bucket = self._buckets.get(key)
        if bucket is None or bucket.rate != rate:
            # A token's own rate keeps the burst in proportion, at least the default burst.
            burst = max(self.burst, rate * self.burst / self.rate)
            bucket = self._buckets[key] = _Bucket(rate, burst, burst, now)
        else:
            bucket.tokens = min(bucket.burst, bucket.tokens + (now - bucket.stamp) * rate)
            bucket.stamp = now
        if bucket.tokens >= 1.0:
            bucket.tokens -= 1.0
            return 0.0
        return (1.0 - bucket.tokens) / rate

    def forget(self, keep: set[str]) -> None:
        """Drop the buckets of keys not in ``keep`` (tokens removed from the file)."""
        for key in list(self._buckets):
            if key not in keep:
                del self._buckets[key]
