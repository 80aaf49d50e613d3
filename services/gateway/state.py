"""What the gateway knows, in bounded memory: the latest estimate and a short history of every
worker, the layouts' build status, the active layout, the live services and their last stats.

Written by the ingest thread (:mod:`services.gateway.ingest`) through the ``on_*`` methods,
which take the raw payload and the receive time and never raise on bad input (they count it);
read by the request handlers. Every method holds the lock only for dictionary work.
"""

from __future__ import annotations

import threading
from bisect import bisect_left, bisect_right, insort
from collections import Counter, deque
from dataclasses import dataclass, field

from pydantic import ValidationError

from services.gateway.events import EventLog, sse_frame
from services.gateway.models import LayoutEvent
from shared.wire import (
    ActiveLayout,
    IntentEstimate,
    PolicyStatus,
    Rejection,
    ServiceStats,
    WireError,
    WorkerExpired,
    decode,
)


@dataclass
class WorkerEntry:
    """One worker as the gateway last saw it.

    Attributes:
        latest: The newest estimate, parsed.
        latest_json: Its payload exactly as the tracker published it.
        received_s: Monotonic time it arrived.
        history: ``(event index, seq, payload)`` of the last estimates, oldest first.
    """

    latest: IntentEstimate
    latest_json: bytes
    received_s: float
    history: deque[tuple[int, int, bytes]]


@dataclass
class ServiceEntry:
    """A live service instance and its last stats (``None`` until the first arrive)."""

    service: str
    instance: str
    alive: bool = True
    stats: ServiceStats | None = None
    stats_received_s: float | None = None


@dataclass
class Counters:
    """The gateway's own counters (exported as metrics and in its stats)."""

    values: Counter[str] = field(default_factory=Counter)

    def inc(self, name: str, n: int = 1) -> None:
        self.values[name] += n


COUNTERS = (
    "estimates_received",
    "estimates_invalid",
    "estimates_duplicate",
    "estimate_seq_gaps",
    "rejections_received",
    "rejections_invalid",
    "expired_received",
    "expired_invalid",
    "statuses_received",
    "statuses_invalid",
    "active_received",
    "active_requests_seen",
    "active_invalid",
    "stats_received",
    "stats_invalid",
    "workers_forgotten",
    "workers_evicted",
    "sse_clients_dropped",
    "sse_write_timeouts",
    "sse_clients_total",
    "internal_errors",
)


class GatewayState:
    """Bounded, thread-safe view of the site (see the module docstring)."""

    def __init__(self, history: int, max_workers: int, sse_buffer: int) -> None:
        self.history_len = history
        self.max_workers = max_workers
        self.log = EventLog(sse_buffer)
        self.counters: Counter[str] = Counter({name: 0 for name in COUNTERS})
        self.rejected_by_code: Counter[str] = Counter()
        self.site_rejected_by_code: Counter[str] = Counter()
        self.workers: dict[str, WorkerEntry] = {}
        self._ids: list[bytes] = []  # the workers' ids as UTF-8, sorted (for paging)
        self.status: dict[str, PolicyStatus] = {}
        self.status_seen: Counter[str] = Counter()
        self.active: str | None = None
        self.services: dict[tuple[str, str], ServiceEntry] = {}
        self.site_rejections: deque[Rejection] = deque(maxlen=256)
        self.zenoh_connected = False
        self.closing = False  # set at shutdown: open event streams end
        self._lock = threading.Lock()

    # --- ingest (the ingest thread) -----------------------------------------------------
    def on_intent(self, payload: bytes, now_s: float) -> IntentEstimate | None:
        """An estimate; returns it, or ``None`` when it was invalid or a duplicate."""
        try:
            est = IntentEstimate.model_validate_json(payload)
        except ValidationError:
            self.counters["estimates_invalid"] += 1
            return None
        with self._lock:
            entry = self.workers.get(est.worker_id)
            if entry is not None and est.seq <= entry.latest.seq:
                if est.seq == 1 and est.step == 1:  # a new track the expiry of which we missed
                    entry = None
                else:
                    self.counters["estimates_duplicate"] += 1
                    return None
            if entry is not None and est.seq > entry.latest.seq + 1:
                self.counters["estimate_seq_gaps"] += 1
            frame = sse_frame("intent", payload, f"{est.worker_id}:{est.seq}")
            index = self.log.append(est.worker_id, frame)
            if entry is None:
                if est.worker_id not in self.workers and len(self.workers) >= self.max_workers:
                    self._evict_oldest()
                entry = WorkerEntry(est, payload, now_s, deque(maxlen=self.history_len))
                self._put(est.worker_id, entry)
            else:
                entry.latest, entry.latest_json, entry.received_s = est, payload, now_s
            entry.history.append((index, est.seq, payload))
            self.counters["estimates_received"] += 1
        return est

    def _evict_oldest(self) -> None:
        oldest = min(self.workers, key=lambda w: self.workers[w].received_s)
        self._drop(oldest)
        self.counters["workers_evicted"] += 1

    def _put(self, worker: str, entry: WorkerEntry) -> None:
        """Add or replace a worker (the lock is held)."""
        if worker not in self.workers:
            insort(self._ids, worker.encode())
        self.workers[worker] = entry

    def _drop(self, worker: str) -> None:
        """Forget a worker (the lock is held)."""
        del self.workers[worker]
        key = worker.encode()
        i = bisect_left(self._ids, key)
        if i < len(self._ids) and self._ids[i] == key:
            del self._ids[i]

    def on_rejected(self, payload: bytes, site_wide: bool) -> Rejection | None:
        """A rejection published by a tracker (per worker) or a service (site-wide)."""
        try:
            rej = decode(Rejection, payload)
        except WireError:
            self.counters["rejections_invalid"] += 1
            return None
        self.counters["rejections_received"] += 1
        (self.site_rejected_by_code if site_wide else self.rejected_by_code)[rej.code] += 1
        if site_wide:
            self.site_rejections.append(rej)
        worker = rej.worker_id if rej.worker_id and not site_wide else None
        self.log.append(worker, sse_frame("rejected", payload))
        return rej

    def on_expired(self, payload: bytes) -> WorkerExpired | None:
        """A worker's track ended: forget the worker."""
        try:
            exp = decode(WorkerExpired, payload)
        except WireError:
            self.counters["expired_invalid"] += 1
            return None
        with self._lock:
            entry = self.workers.get(exp.worker_id)
            # an expiry older than the estimates seen since (a lagging tracker's) is ignored
            if entry is not None and entry.latest.seq <= exp.last_seq:
                self._drop(exp.worker_id)
        self.counters["expired_received"] += 1
        self.log.append(exp.worker_id, sse_frame("expired", payload))
        return exp

    def on_status(self, payload: bytes) -> PolicyStatus | None:
        """A layout's build status."""
        try:
            status = decode(PolicyStatus, payload)
        except WireError:
            self.counters["statuses_invalid"] += 1
            return None
        with self._lock:
            self.status[status.layout_id] = status
            self.status_seen[status.layout_id] += 1
        self.counters["statuses_received"] += 1
        self._layout_event(status.layout_id, status)
        return status

    def on_active(self, payload: bytes) -> str | None:
        """A put on ``layouts/active``: only the policy cache's announcements (they name its
        instance) change the active layout; a client's request is only counted."""
        try:
            msg = decode(ActiveLayout, payload)
        except WireError:
            self.counters["active_invalid"] += 1
            return None
        if getattr(msg, "instance", "") is None:
            self.counters["active_requests_seen"] += 1
            return None
        self.counters["active_received"] += 1
        return self.set_active(msg.layout_id)

    def set_active(self, layout_id: str) -> str:
        """Record the active layout (announcement or query answer)."""
        with self._lock:
            changed = layout_id != self.active
            self.active = layout_id
            status = self.status.get(layout_id)
        if changed:
            self._layout_event(layout_id, status)
        return layout_id

    def _layout_event(self, layout_id: str, status: PolicyStatus | None) -> None:
        body = LayoutEvent(active=self.active, layout_id=layout_id, status=status)
        self.log.append(None, sse_frame("layout", body.model_dump_json().encode()))

    def on_service_token(self, service: str, instance: str, alive: bool) -> None:
        """A service's liveliness token appeared (``alive``) or disappeared."""
        with self._lock:
            if alive:
                entry = self.services.setdefault(
                    (service, instance), ServiceEntry(service, instance)
                )
                entry.alive = True
            else:
                self.services.pop((service, instance), None)

    def on_stats(self, payload: bytes, now_s: float) -> ServiceStats | None:
        """A service's counters (kept for its live instance only)."""
        try:
            stats = decode(ServiceStats, payload)
        except WireError:
            self.counters["stats_invalid"] += 1
            return None
        self.counters["stats_received"] += 1
        with self._lock:
            entry = self.services.get((stats.service, stats.instance))
            if entry is not None:
                entry.stats, entry.stats_received_s = stats, now_s
        return stats

    def forget_idle(self, now_s: float, forget_after_s: float) -> int:
        """Forget workers with no estimate for ``forget_after_s``; returns how many."""
        with self._lock:
            idle = [w for w, e in self.workers.items() if now_s - e.received_s > forget_after_s]
            for worker in idle:
                self._drop(worker)
        self.counters["workers_forgotten"] += len(idle)
        return len(idle)

    # --- queries (request handlers) -----------------------------------------------------
    def worker(self, worker_id: str) -> WorkerEntry | None:
        with self._lock:
            return self.workers.get(worker_id)

    def worker_ids(self) -> list[str]:
        with self._lock:
            return [k.decode() for k in self._ids]

    def workers_after(self, after: bytes | None, limit: int) -> list[WorkerEntry]:
        """Up to ``limit`` workers whose id (as UTF-8) sorts after ``after``, in that order."""
        with self._lock:
            start = 0 if after is None else bisect_right(self._ids, after)
            return [self.workers[k.decode()] for k in self._ids[start : start + limit]]

    def history(self, worker_id: str, limit: int) -> list[bytes] | None:
        with self._lock:
            entry = self.workers.get(worker_id)
            if entry is None:
                return None
            return [p for _, _, p in list(entry.history)[-limit:]]

    def resume_index(self, worker_id: str, seq: int) -> int | None:
        """The log index just after the estimate ``worker_id:seq``, if it is still kept."""
        with self._lock:
            entry = self.workers.get(worker_id)
            if entry is None:
                return None
            for index, kept_seq, _ in entry.history:
                if kept_seq == seq:
                    return index + 1
        return None

    def live_services(self) -> list[ServiceEntry]:
        with self._lock:
            return [self.services[k] for k in sorted(self.services)]

    def tracker_stats(self) -> list[ServiceStats]:
        """The last stats of every live tracker."""
        with self._lock:
            return [
                e.stats
                for (svc, _), e in self.services.items()
                if svc == "tracker" and e.stats is not None
            ]

    def service_alive(self, service: str) -> bool:
        with self._lock:
            return any(svc == service for svc, _ in self.services)

    def layout_status(self, layout_id: str) -> PolicyStatus | None:
        with self._lock:
            return self.status.get(layout_id)

    def layouts(self) -> dict[str, PolicyStatus]:
        with self._lock:
            return dict(self.status)
