"""The status line ``aislesight up`` prints now and then: workers tracked, estimates and
rejections per second, the active layout and its build state.

The numbers come from the services' own messages: the ``ServiceStats`` every instance publishes
(rates are the difference of a counter between an instance's last two messages), the
``PolicyStatus`` of the layouts and ``layouts/active``. :func:`summarise` and
:func:`format_status` are pure; :class:`StackWatch` keeps the latest messages of a session.

>>> line = format_status("12:00:05", StackStatus(workers=3, estimates_per_s=5.8,
...     rejections_per_s=0.2, top_rejection=("jump", 0.2), layout_id="paper-20x20",
...     layout=PolicyStatus(layout_id="paper-20x20", state="ready")))
>>> line.split(" · ")
['[12:00:05] 3 workers tracked', '5.8 estimates/s', 'rejections 0.2/s (jump 0.2)', \
'layout paper-20x20 ready']
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import zenoh

from shared.keys import KeySpace
from shared.wire import ActiveLayout, PolicyStatus, ServiceStats, WireError, decode

TRACKER = "tracker"
REJECTED = "rejected_"


@dataclass(frozen=True)
class StatsSample:
    """One ``ServiceStats`` message of an instance, with the (monotonic) time it arrived."""

    t_s: float
    counters: Mapping[str, int]


@dataclass(frozen=True)
class InstanceStats:
    """The last two stats messages of one service instance."""

    service: str
    last: StatsSample
    previous: StatsSample | None = None

    def rate(self, counter: str) -> float | None:
        """Per-second growth of ``counter`` between the last two messages; ``None`` without two
        messages or when the counter went down (the process restarted)."""
        if self.previous is None or self.last.t_s <= self.previous.t_s:
            return None
        delta = self.last.counters.get(counter, 0) - self.previous.counters.get(counter, 0)
        return None if delta < 0 else delta / (self.last.t_s - self.previous.t_s)


def with_sample(known: InstanceStats | None, service: str, sample: StatsSample) -> InstanceStats:
    """An instance's record after one more stats message."""
    return InstanceStats(service, sample, None if known is None else known.last)


@dataclass(frozen=True)
class StackStatus:
    """What the status line shows.

    Attributes:
        workers: Workers tracked, summed over the trackers.
        estimates_per_s: Intent estimates per second over the trackers (``None``: not yet
            measured).
        rejections_per_s: Rejected inputs per second over every service.
        top_rejection: The most frequent rejection reason and its rate, if any.
        layout_id: The active layout (``None``: not known yet).
        layout: Its build status (``None``: not known yet).
        unreadable: Messages that could not be decoded (and were ignored).
        restarts: ``(child, restarts)`` of the children ``up`` restarted so far.
    """

    workers: int = 0
    estimates_per_s: float | None = None
    rejections_per_s: float = 0.0
    top_rejection: tuple[str, float] | None = None
    layout_id: str | None = None
    layout: PolicyStatus | None = None
    unreadable: int = 0
    restarts: tuple[tuple[str, int], ...] = ()


def summarise(
    instances: Iterable[InstanceStats],
    active: str | None,
    statuses: Mapping[str, PolicyStatus],
    unreadable: int = 0,
) -> StackStatus:
    """The status of the stack from the live instances' stats and the layouts' statuses."""
    workers = 0
    estimates: float | None = None
    reasons: dict[str, float] = {}
    for inst in instances:
        if inst.service == TRACKER:
            workers += inst.last.counters.get("workers", 0)
            rate = inst.rate("intents_published")
            if rate is not None:
                estimates = (estimates or 0.0) + rate
        for name in inst.last.counters:
            rate = inst.rate(name) if name.startswith(REJECTED) else None
            if rate:
                reason = name.removeprefix(REJECTED)
                reasons[reason] = reasons.get(reason, 0.0) + rate
    top = max(reasons.items(), key=lambda kv: (kv[1], kv[0])) if reasons else None
    return StackStatus(
        workers=workers,
        estimates_per_s=estimates,
        rejections_per_s=sum(reasons.values()),
        top_rejection=top,
        layout_id=active,
        layout=None if active is None else statuses.get(active),
        unreadable=unreadable,
    )


def format_layout(layout_id: str | None, status: PolicyStatus | None) -> str:
    """``layout ID ready``, ``layout ID building (phase 40%)``, ``layout ID failed``..."""
    if layout_id is None:
        return "no active layout yet"
    if status is None:
        return f"layout {layout_id} (status not known yet)"
    if status.state == "building":
        phase = f"{status.phase} " if status.phase else ""
        return f"layout {layout_id} building ({phase}{status.progress:.0%})"
    return f"layout {layout_id} {status.state}"


def format_status(clock: str, status: StackStatus) -> str:
    """The status line, stamped with ``clock`` (e.g. ``12:00:05``)."""
    noun = "worker" if status.workers == 1 else "workers"
    rate = "-" if status.estimates_per_s is None else f"{status.estimates_per_s:.1f}"
    parts = [f"[{clock}] {status.workers} {noun} tracked", f"{rate} estimates/s"]
    if status.top_rejection is None:
        parts.append("rejections 0/s")
    else:
        reason, top = status.top_rejection
        parts.append(f"rejections {status.rejections_per_s:.1f}/s ({reason} {top:.1f})")
    parts.append(format_layout(status.layout_id, status.layout))
    restarted = [f"{name} {n}" for name, n in status.restarts if n]
    if restarted:
        parts.append(f"restarts {', '.join(restarted)}")
    if status.unreadable:
        parts.append(f"{status.unreadable} unreadable messages ignored")
    return " · ".join(parts)


@dataclass
class _Seen:
    live: set[str] = field(default_factory=set)  # liveliness token keys of the services
    stats: dict[str, InstanceStats] = field(default_factory=dict)  # by token key
    active: str | None = None
    statuses: dict[str, PolicyStatus] = field(default_factory=dict)
    unreadable: int = 0


class StackWatch:
    """The latest stats, build statuses and active layout seen on a session.

    The zenoh callbacks only store into a lock-protected record (they never block or call back
    into zenoh); :meth:`status` reads it. Stats of an instance count while its liveliness token
    ``services/{service}/{instance}`` is present, so a dead tracker's workers are not counted
    twice.
    """

    def __init__(
        self, session: zenoh.Session, keys: KeySpace, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._session, self._keys, self._clock = session, keys, clock
        self._lock = threading.Lock()
        self._seen = _Seen()
        self._subs = [
            session.liveliness().declare_subscriber(
                keys.all_services(), self._on_token, history=True
            ),
            session.declare_subscriber(all_stats(keys), self._on_stats),
            session.declare_subscriber(keys.all_policy_status(), self._on_status),
            session.declare_subscriber(keys.layouts_active(), self._on_active),
        ]

    def close(self) -> None:
        """Undeclare the subscribers."""
        for sub in self._subs:
            sub.undeclare()  # type: ignore[no-untyped-call]
        self._subs = []

    def status(self) -> StackStatus:
        """The stack's status now; asks for the active layout and its status if not known."""
        with self._lock:
            seen = self._seen
            result = summarise(seen.stats.values(), seen.active, seen.statuses, seen.unreadable)
        if result.layout_id is None:
            self._session.get(self._keys.layouts_active(), self._on_active_reply, timeout=2.0)
        elif result.layout is None:
            key = self._keys.policy_status(result.layout_id)
            self._session.get(key, self._on_status_reply, timeout=2.0)
        return result

    # --- zenoh callbacks: store only ----------------------------------------------------
    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._seen.live.add(key)
            else:
                self._seen.live.discard(key)
                self._seen.stats.pop(key, None)

    def _on_stats(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            stats = decode(ServiceStats, sample.payload.to_bytes())
            token = self._keys.service(stats.service, stats.instance)
        except (WireError, ValueError):
            with self._lock:
                self._seen.unreadable += 1
            return
        now = self._clock()
        with self._lock:
            if token in self._seen.live:
                known = self._seen.stats.get(token)
                entry = with_sample(known, stats.service, StatsSample(now, stats.counters))
                self._seen.stats[token] = entry

    def _on_status(self, sample: zenoh.Sample) -> None:
        self._store_status(sample.payload.to_bytes())

    def _on_active(self, sample: zenoh.Sample) -> None:
        self._store_active(sample.payload.to_bytes())

    def _on_status_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._store_status(reply.ok.payload.to_bytes())

    def _on_active_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._store_active(reply.ok.payload.to_bytes())

    def _store_status(self, payload: bytes) -> None:
        try:
            status = decode(PolicyStatus, payload)
        except WireError:
            status = None
        with self._lock:
            if status is None:
                self._seen.unreadable += 1
            else:
                self._seen.statuses[status.layout_id] = status

    def _store_active(self, payload: bytes) -> None:
        try:
            active: str | None = decode(ActiveLayout, payload).layout_id
        except WireError:
            active = None
        with self._lock:
            if active is None:
                self._seen.unreadable += 1
            else:
                self._seen.active = active


def all_stats(keys: KeySpace) -> str:
    """Every service instance's stats key (a wildcard expression)."""
    return keys.all_service_stats()
