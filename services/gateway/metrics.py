"""Prometheus metrics of the gateway (prometheus-client, one registry per app, no globals).

Names follow Prometheus conventions: the ``aislesight_`` prefix, base units (seconds),
``_total`` for counters, and no worker id as a label (its cardinality is unbounded).
What the trackers measure (processing latency, tracked workers, rejections) is read from
their last ``ServiceStats`` at scrape time; what the gateway measures itself (estimate age at
the gateway, SSE clients, HTTP requests) is observed where it happens.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from services.gateway.state import GatewayState

AGE_BUCKETS_S = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0)
HTTP_BUCKETS_S = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0)


class StateCollector(Collector):
    """Metrics computed from the state at scrape time."""

    def __init__(self, state: GatewayState) -> None:
        self.state = state

    def collect(self) -> Iterator[Metric]:
        st = self.state
        c = st.counters
        yield _counter("estimates_received", "Estimates the gateway ingested.", c)
        yield _counter("estimates_invalid", "Estimate payloads that did not decode.", c)
        yield _counter("estimates_duplicate", "Estimates whose seq was already seen.", c)
        yield _counter("estimate_seq_gaps", "Jumps in a worker's seq (lost estimates).", c)
        yield _counter(
            "sse_clients_dropped",
            "SSE clients dropped for falling behind or taking no write in time.", c,
        )  # fmt: skip
        yield _counter("sse_write_timeouts", "SSE clients dropped for taking no write.", c)
        yield _counter("workers_forgotten", "Workers forgotten after forget_after_s.", c)
        yield _by_reason(
            "poses_rejected", "Pose rejections published by the trackers, by reason.",
            st.rejected_by_code,
        )  # fmt: skip
        yield _by_reason(
            "requests_rejected",
            "Site-wide rejections (bad keys, refused layout requests), by reason.",
            st.site_rejected_by_code,
        )
        yield GaugeMetricFamily(
            "aislesight_known_workers", "Workers the gateway holds an estimate of.",
            value=len(st.workers),
        )  # fmt: skip
        trackers = st.tracker_stats()
        yield GaugeMetricFamily(
            "aislesight_tracked_workers",
            "Workers tracked, summed over the live trackers' last stats.",
            value=sum(s.counters.get("workers", 0) for s in trackers),
        )
        published = CounterMetricFamily(
            "aislesight_tracker_estimates_published",
            "Estimates published, summed over the live trackers' last stats.",
        )
        published.add_metric([], sum(s.counters.get("intents_published", 0) for s in trackers))
        yield published
        yield from _latency(trackers)
        live = GaugeMetricFamily(
            "aislesight_service_instances", "Live service instances.", labels=["service"]
        )
        by_service: dict[str, int] = {}
        for entry in st.live_services():
            by_service[entry.service] = by_service.get(entry.service, 0) + 1
        for service, n in sorted(by_service.items()):
            live.add_metric([service], n)
        yield live
        builds = GaugeMetricFamily(
            "aislesight_policy_build_duration_seconds",
            "Duration of each layout's last table build (or load from disk).",
            labels=["layout_id", "cached"],
        )
        for layout_id, status in sorted(st.layouts().items()):
            if status.state == "ready" and status.build_s is not None:
                builds.add_metric([layout_id, str(bool(status.cached)).lower()], status.build_s)
        yield builds
        yield GaugeMetricFamily(
            "aislesight_gateway_zenoh_connected", "1 when the gateway's session has a router.",
            value=1.0 if st.zenoh_connected else 0.0,
        )  # fmt: skip


def _counter(name: str, doc: str, counters: Any) -> CounterMetricFamily:
    family = CounterMetricFamily(f"aislesight_{name}", doc)
    family.add_metric([], counters.get(name, 0))
    return family


def _by_reason(name: str, doc: str, counts: Any) -> CounterMetricFamily:
    family = CounterMetricFamily(f"aislesight_{name}", doc, labels=["reason"])
    for code, n in sorted(counts.items()):
        family.add_metric([code], n)
    return family


def _latency(trackers: list[Any]) -> Iterator[Metric]:
    """The trackers' ``pose_to_estimate`` histograms, summed (same buckets only)."""
    hists = [h for s in trackers if (h := getattr(s, "histograms", {}).get("pose_to_estimate"))]
    family = HistogramMetricFamily(
        "aislesight_tracker_pose_to_estimate_seconds",
        "Tracker processing latency: pose taken off its queue to estimate published.",
    )
    if hists:
        bounds = list(hists[0].buckets_s)
        same = [h for h in hists if list(h.buckets_s) == bounds]
        counts = [sum(h.counts[i] for h in same) for i in range(len(bounds) + 1)]
        cumulative, buckets = 0, []
        for bound, n in zip([*bounds, float("inf")], counts, strict=True):
            cumulative += n
            buckets.append(("+Inf" if bound == float("inf") else repr(bound), cumulative))
        family.add_metric([], buckets, sum_value=sum(h.sum_s for h in same))
    yield family


class GatewayMetrics:
    """The registry and the metrics observed by the gateway itself."""

    def __init__(self, state: GatewayState) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.registry.register(StateCollector(state))
        r = self.registry
        self.estimate_age = Histogram(
            "aislesight_estimate_age_seconds",
            "Age of an estimate when the gateway receives it (tracker publish to receipt).",
            buckets=AGE_BUCKETS_S,
            registry=r,
        )
        self.sse_clients = Gauge("aislesight_sse_clients", "SSE clients connected now.", registry=r)
        self.sse_events = Counter(
            "aislesight_sse_events_sent", "Events sent to SSE clients.", registry=r
        )
        self.http_requests = Counter(
            "aislesight_http_requests",
            "HTTP requests answered, by method, route template and status code.",
            ["method", "route", "status"],
            registry=r,
        )
        self.http_duration = Histogram(
            "aislesight_http_request_duration_seconds",
            "Time to answer an HTTP request (SSE streams excluded), by route template.",
            ["route"],
            buckets=HTTP_BUCKETS_S,
            registry=r,
        )


class HttpMetricsMiddleware:
    """Pure ASGI middleware counting requests by route template (never by raw path)."""

    def __init__(self, app: ASGIApp, metrics: GatewayMetrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = [500]

        async def sending(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                route = scope.get("route")
                template = getattr(route, "path", None) or "unmatched"
                m = self.metrics
                m.http_requests.labels(scope["method"], template, str(status[0])).inc()
                if template != "/api/v1/events":
                    m.http_duration.labels(template).observe(time.perf_counter() - start)
            await send(message)

        await self.app(scope, receive, sending)
