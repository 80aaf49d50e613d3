"""What the tracker's handlers ask the wiring to publish: one record per ``put``."""

from __future__ import annotations

from typing import NamedTuple


class Outgoing(NamedTuple):
    """One message to put (a named tuple: made for every estimate, so cheap to make).

    Attributes:
        key: The key expression to put on.
        body: The encoded wire message (JSON).
        tagged: Carries the pool's attachment (estimates, hand-overs, expiries: what other
            trackers of the pool take for their workers' state); rejections do not.
        t0: For an estimate, when the loop took its pose off the channel (perf-counter
            seconds): the ``pose_to_estimate`` latency is observed once the put returns.
    """

    key: str
    body: bytes
    tagged: bool = True
    t0: float | None = None
