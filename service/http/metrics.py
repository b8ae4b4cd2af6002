"""Prometheus metrics on ``/metrics``, from a registry of the app's own (tests do not collide).

Counters the hub keeps as plain integers are read at scrape time by a collector, so the hot
paths pay nothing for them; the push-latency histogram is observed by the worker route.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from slipkb.service.fleet.hub import Hub

#: Push latency buckets in seconds: the target is 2 ms for one robot, 15 ms under load.
LATENCY_BUCKETS = (
    0.0001,
    0.00025,
    0.0005,
    0.001,
    0.002,
    0.005,
    0.01,
    0.015,
    0.025,
    0.05,
    0.1,
    0.25,
    1.0,
)


@dataclass
class QueryCounter:
    """What-if decisions answered by ``POST /v1/decide`` (cache hits included)."""

    value: int = 0


class _HubCollector(Collector):
    def __init__(self, hub: Callable[[], Hub | None], queries: QueryCounter) -> None:
        self._hub = hub
        self._queries = queries

    def collect(self) -> Iterator[Metric]:
        hub = self._hub()
        decisions = CounterMetricFamily("slipkb_decisions", "Decisions answered", labels=["source"])
        decisions.add_metric(["query"], self._queries.value)
        decisions.add_metric(["robot"], hub.stats.decisions if hub else 0)
        yield decisions
        yield CounterMetricFamily(
            "slipkb_pushes",
            "Decision messages pushed to workers",
            value=hub.stats.pushes if hub else 0,
        )
        yield CounterMetricFamily(
            "slipkb_events_dropped",
            "Events slow subscribers lost",
            value=hub.stats.events_dropped if hub else 0,
        )
        yield GaugeMetricFamily(
            "slipkb_connected_workers",
            "Worker connections open",
            value=hub.connected_workers() if hub else 0,
        )
        yield GaugeMetricFamily(
            "slipkb_event_subscribers",
            "Event streams open (robots' and the fleet's)",
            value=hub.subscribers() if hub else 0,
        )
        yield GaugeMetricFamily(
            "slipkb_fleet_event_subscribers",
            "Fleet event streams open (GET /v1/events)",
            value=hub.fleet_subscribers() if hub else 0,
        )
        yield GaugeMetricFamily(
            "slipkb_robots", "Robots the service knows", value=hub.robot_count() if hub else 0
        )


@dataclass
class Metrics:
    """The app's registry and the instruments routes use."""

    registry: CollectorRegistry = field(
        default_factory=lambda: CollectorRegistry(auto_describe=True)
    )
    queries: QueryCounter = field(default_factory=QueryCounter)
    push_latency: Histogram = field(init=False)

    def __post_init__(self) -> None:
        self.push_latency = Histogram(
            "slipkb_push_latency_seconds",
            "From receiving a worker's context change to sending it the new decision",
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )

    def watch(self, hub: Callable[[], Hub | None]) -> None:
        self.registry.register(_HubCollector(hub, self.queries))
