"""Settings of the tracker, read from flags and environment variables (nothing at import)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

from services.flags import (
    add_client_flags,
    connect_endpoints,
    key_space,
    refuse,
    zenoh_config,
)
from services.session import TRACKER_LEASE_MS, default_instance
from shared.keys import ACTIVE, KeySpace, check_id, check_layout_id, pool_name


@dataclass(frozen=True)
class Settings:
    """Everything the tracker needs.

    Attributes:
        connect: Router endpoints to connect to.
        keys: The key space (root, optional site).
        instance: This instance's id (liveliness token, stats).
        layout_id: Track on this layout instead of following ``layouts/active``; everything
            the tracker publishes then lives under ``pinned/{layout_id}/``.
        pool: The trackers that share workers (rendezvous hashing among them); by default
            :func:`shared.keys.pool_name` (``active``, or ``layout-<id>`` when pinned).
        max_held: Poses held while no tables are available; beyond it the oldest is dropped
            (counted and published as a ``backlog_full`` rejection).
        pose_queue: Capacity of the subscriber's FIFO channel.
        fetch_timeout_s: Timeout of one query to the policy cache.
        stats_period_s: How often counters are published.
        worker_ttl_s: A worker with no pose for this long is expired (reported on
            ``workers/{id}/expired``) and its state dropped.
        handover_grace_s: After the set of live trackers changes, a worker that moves to this
            instance is taken over this much later (its previous owner, if alive, has let go).
        handover_poses: Poses kept per worker tracked elsewhere, replayed on take-over.
        lease_ms: zenoh session lease: how soon a hung tracker loses its workers.
        parent_pid: Stop when this process is gone (set by ``aislesight up``).
        zenoh_config: A zenoh configuration file (``--zenoh-config`` or ``$ZENOH_CONFIG``),
            the base of every session's config (see :func:`services.session.client_config`).
    """

    connect: tuple[str, ...]
    keys: KeySpace
    instance: str = "tracker"
    layout_id: str | None = None
    pool: str = ACTIVE
    max_held: int = 10_000
    pose_queue: int = 4096
    fetch_timeout_s: float = 10.0
    stats_period_s: float = 5.0
    worker_ttl_s: float = 30.0
    handover_grace_s: float = 0.3
    handover_poses: int = 64
    lease_ms: int = TRACKER_LEASE_MS
    parent_pid: int | None = None
    zenoh_config: Path | None = None


def default(name: str) -> object:
    """The default of a :class:`Settings` field, the only place each is written (the flags
    default to ``None``: "not given")."""
    return {f.name: f.default for f in fields(Settings)}[name]


TUNING = (
    "max_held",
    "fetch_timeout_s",
    "stats_period_s",
    "handover_grace_s",
    "handover_poses",
    "lease_ms",
)
"""The fields set by a flag of the same name, taken as given (else the field's default)."""


def parser() -> argparse.ArgumentParser:
    """The flags of ``python -m services.tracker`` (each help names the field's default)."""
    p = argparse.ArgumentParser(
        prog="python -m services.tracker",
        description="Turn workers' poses into intent estimates (one per HMM step).",
    )
    add_client_flags(p)
    p.add_argument("--layout-id", help="track on this layout (default: follow layouts/active)")
    p.add_argument(
        "--pool",
        help="trackers sharing workers (default 'active', or 'layout-<id>' with --layout-id)",
    )
    p.add_argument(
        "--max-held",
        type=int,
        help=f"poses held while no tables (default {default('max_held')})",
    )
    p.add_argument("--instance", help="instance id (default <host>-<pid>)")
    p.add_argument(
        "--fetch-timeout-s",
        type=float,
        help=f"timeout of one query to the policy cache (default {default('fetch_timeout_s'):g})",
    )
    p.add_argument(
        "--stats-period-s",
        type=float,
        help=f"how often counters are published (default {default('stats_period_s'):g})",
    )
    p.add_argument(
        "--worker-ttl-s",
        type=float,
        help="expire a worker after this long without a pose (env AISLESIGHT_WORKER_TTL_S; "
        f"default {default('worker_ttl_s'):g})",
    )
    p.add_argument(
        "--handover-grace-s",
        type=float,
        help=f"wait before taking a moved worker over (default {default('handover_grace_s'):g})",
    )
    p.add_argument(
        "--handover-poses",
        type=int,
        help=f"poses kept per worker tracked elsewhere (default {default('handover_poses')})",
    )
    p.add_argument(
        "--lease-ms",
        type=int,
        help=f"zenoh session lease (default {default('lease_ms')}; zenoh's own is 10000)",
    )
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")
    return p


def load_settings(argv: Sequence[str] | None, env: Mapping[str, str]) -> Settings:
    """Settings from flags, falling back to the environment, then to the fields' defaults."""
    p = parser()
    args = p.parse_args(argv)
    given = {name: getattr(args, name) for name in TUNING if getattr(args, name) is not None}
    ttl = args.worker_ttl_s
    if ttl is None and "AISLESIGHT_WORKER_TTL_S" in env:
        try:
            ttl = float(env["AISLESIGHT_WORKER_TTL_S"])
        except ValueError:
            refuse(p, "AISLESIGHT_WORKER_TTL_S must be a number of seconds")
    if ttl is not None:
        given["worker_ttl_s"] = ttl
    try:
        layout_id = None if args.layout_id is None else check_layout_id(args.layout_id)
        config_file = zenoh_config(args.zenoh_config, env)
        settings = Settings(
            connect=connect_endpoints(args.zenoh_connect, env),
            keys=key_space(args.site, env),
            instance=check_id(args.instance or default_instance(), "instance"),
            layout_id=layout_id,
            pool=check_id(args.pool or pool_name(layout_id), "pool"),
            parent_pid=args.parent_pid,
            zenoh_config=config_file,
            **given,
        )
    except ValueError as exc:
        refuse(p, str(exc))
    check(p, settings)
    return settings


def check(p: argparse.ArgumentParser, s: Settings) -> None:
    """Refuse settings out of range (exits through :func:`~services.flags.refuse`)."""
    if s.max_held < 1:
        refuse(p, "--max-held must be >= 1")
    if not s.worker_ttl_s > 0:
        refuse(p, "--worker-ttl-s must be > 0")
    if s.lease_ms < 500:
        refuse(p, "--lease-ms must be >= 500")
    if s.handover_grace_s < 0 or s.handover_poses < 1:
        refuse(p, "--handover-grace-s must be >= 0 and --handover-poses >= 1")
