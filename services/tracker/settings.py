"""Settings of the tracker, read from flags and environment variables (nothing at import)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from services.session import DEFAULT_ENDPOINT, default_instance
from shared.keys import KeySpace, check_id, root_for

DEFAULT_CONNECT = DEFAULT_ENDPOINT


@dataclass(frozen=True)
class Settings:
    """Everything the tracker needs.

    Attributes:
        connect: Router endpoints to connect to.
        keys: The key space (root, optional site).
        instance: This instance's id (liveliness token, stats).
        layout_id: Track on this layout instead of following ``layouts/active``.
        max_held: Poses held while no tables are available; beyond it the oldest is dropped
            (counted and published as a ``backlog_full`` rejection).
        pose_queue: Capacity of the subscriber's FIFO channel.
        fetch_timeout_s: Timeout of one query to the policy cache.
        stats_period_s: How often counters are published.
        parent_pid: Stop when this process is gone (set by ``aislesight up``).
    """

    connect: tuple[str, ...]
    keys: KeySpace
    instance: str = "tracker"
    layout_id: str | None = None
    max_held: int = 10_000
    pose_queue: int = 4096
    fetch_timeout_s: float = 10.0
    stats_period_s: float = 5.0
    parent_pid: int | None = None


def parser() -> argparse.ArgumentParser:
    """The flags of ``python -m services.tracker``."""
    p = argparse.ArgumentParser(
        prog="python -m services.tracker",
        description="Turn workers' poses into intent estimates (one per HMM step).",
    )
    p.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint, repeatable (env AISLESIGHT_ZENOH_CONNECT, comma-separated; "
        f"default {DEFAULT_CONNECT})",
    )
    p.add_argument("--site", help="site name: keys live under site/<name>/aislesight")
    p.add_argument("--layout-id", help="track on this layout (default: follow layouts/active)")
    p.add_argument("--max-held", type=int, default=10_000, help="poses held while no tables")
    p.add_argument("--instance", help="instance id (default <host>-<pid>)")
    p.add_argument("--fetch-timeout-s", type=float, default=10.0)
    p.add_argument("--stats-period-s", type=float, default=5.0)
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")
    return p


def load_settings(argv: Sequence[str] | None, env: Mapping[str, str]) -> Settings:
    """Settings from flags, falling back to the environment, then to defaults."""
    p = parser()
    args = p.parse_args(argv)
    connect = args.zenoh_connect or [
        e for e in env.get("AISLESIGHT_ZENOH_CONNECT", DEFAULT_CONNECT).split(",") if e
    ]
    if args.max_held < 1:
        p.error("--max-held must be >= 1")
    return Settings(
        connect=tuple(connect),
        keys=KeySpace(root_for(args.site or env.get("AISLESIGHT_SITE") or None)),
        instance=check_id(args.instance or default_instance(), "instance"),
        layout_id=None if args.layout_id is None else check_id(args.layout_id, "layout id"),
        max_held=args.max_held,
        fetch_timeout_s=args.fetch_timeout_s,
        stats_period_s=args.stats_period_s,
        parent_pid=args.parent_pid,
    )
