"""The tracker's counters, declared once (every one is published from the start, 0 until it
happens), and a cheap latency histogram for the serving loop (one ``bisect`` per
observation). ``docs/contract.md`` describes each name."""

from __future__ import annotations

from bisect import bisect_left

from shared.wire import LatencyHistogram

REJECTION_CODES = (
    "malformed_json",
    "invalid_payload",
    "invalid_value",
    "off_map",
    "in_rack",
    "time_not_increasing",
    "jump",
    "unreachable_step",
    "wrong_layout",
    "backlog_full",
    "not_a_put",
    "bad_key",
)
"""Every code of a pose rejection (``Rejection.code``); each has a ``rejected_<code>`` counter."""

CHANNELS = (
    "poses",
    "members",
    "pinned",
    "active",
    "status",
    "expired",
    "handovers",
    "alive",
    "queries",
    "intents",
)
"""The tracker's subscriber and queryable channels, by name: each has a ``channel_depth_<name>``
gauge and a ``channel_full_<name>`` counter."""

COUNTERS = (
    "poses_received",
    "poses_handled",
    "poses_accepted",
    "poses_held",
    "poses_replayed",
    "poses_for_other_pools",
    "held_poses_already_seen",
    "dropped_backlog",
    "dropped_handover_poses",
    "intents_published",
    "workers_resumed",
    "workers_resumed_from_handover",
    "workers_resumed_from_estimate",
    "resume_failed",
    "workers_released",
    "workers_expired_timeout",
    "workers_expired_gone",
    "tracks_carried",
    "tracks_found_stale",
    "handovers_older_than_kept",
    "foreign_intents_for_tracked",
    "models_loaded",
    "active_requests_ignored",
    "ignored_active",
    "ignored_status",
    "stalls",
    "internal_errors",
    *(f"rejected_{code}" for code in REJECTION_CODES),
    *(f"channel_full_{name}" for name in CHANNELS),
)
"""Cumulative counters, since the process started."""

GAUGES = (
    "held_now",
    "workers",
    "workers_elsewhere",
    "acquiring_now",
    "trackers_live",
    "fetch_failures",
    *(f"channel_depth_{name}" for name in CHANNELS),
)
"""Values published with the counters that describe the present (``fetch_failures`` is
cumulative too, counted by the fetch thread)."""

POSE_TO_ESTIMATE_BUCKETS_S = (
    0.0001,
    0.00025,
    0.0005,
    0.001,
    0.0025,
    0.005,
    0.01,
    0.025,
    0.05,
    0.1,
    0.25,
    0.5,
    1.0,
)
"""Upper bounds of ``pose_to_estimate``, seconds."""


class Histogram:
    """Counts per bucket (an observation equal to a bound counts in that bound's bucket; the
    last count is for observations above the largest bound), their sum and number.

    >>> h = Histogram((0.001, 0.01))
    >>> for v in (0.0005, 0.001, 0.002, 0.5):
    ...     h.observe(v)
    >>> h.wire().counts
    [2, 1, 1]
    """

    def __init__(self, bounds_s: tuple[float, ...]) -> None:
        if list(bounds_s) != sorted(set(bounds_s)):
            raise ValueError("bucket bounds must be strictly ascending")
        self.bounds_s = bounds_s
        self.counts = [0] * (len(bounds_s) + 1)
        self.sum_s = 0.0
        self.count = 0

    def observe(self, value_s: float) -> None:
        """Count one observation."""
        self.counts[bisect_left(self.bounds_s, value_s)] += 1
        self.sum_s += value_s
        self.count += 1

    def wire(self) -> LatencyHistogram:
        """The wire form (a copy)."""
        return LatencyHistogram(
            buckets_s=list(self.bounds_s),
            counts=list(self.counts),
            sum_s=self.sum_s,
            count=self.count,
        )
