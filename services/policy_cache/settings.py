"""Settings of the policy cache, read from flags and environment variables (nothing at import)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from services.flags import (
    CACHE_DIR_ENV,
    add_client_flags,
    cache_dir,
    connect_endpoints,
    key_space,
    refuse,
    zenoh_config,
)
from services.session import default_instance
from shared.keys import KeySpace


@dataclass(frozen=True)
class Settings:
    """Everything the policy cache needs.

    Attributes:
        connect: Router endpoints to connect to.
        keys: The key space (root, optional site).
        cache_dir: Where policy files and registered layouts are stored.
        layout_files: Layout files to register at start-up; the last one is activated.
        instance: This instance's id (liveliness token, stats).
        stats_period_s: How often counters are published.
        parent_pid: Stop when this process is gone (set by ``aislesight up``).
        zenoh_config: A zenoh configuration file (``--zenoh-config`` or ``$ZENOH_CONFIG``),
            the base of every session's config (see :func:`services.session.client_config`).
        incremental: Rebuild a changed layout from the closest cached tables (default); off
            (``--cold-rebuilds``), every new layout is built cold, as before incremental
            rebuilds (kept for comparison).
        build_processes: Goal shards of a cold build, each in its own process, merged into
            the one-process tables (``shared.fast.shards``); 1 builds in this process.
    """

    connect: tuple[str, ...]
    keys: KeySpace
    cache_dir: Path
    layout_files: tuple[Path, ...] = ()
    instance: str = "policy-cache"
    stats_period_s: float = 5.0
    parent_pid: int | None = None
    zenoh_config: Path | None = None
    incremental: bool = True
    build_processes: int = 1


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def parser() -> argparse.ArgumentParser:
    """The flags of ``python -m services.policy_cache``."""
    p = argparse.ArgumentParser(
        prog="python -m services.policy_cache",
        description="Register layouts, build their policy tables off the serving thread, "
        "and serve them on policy/{layout_id}.",
    )
    add_client_flags(p)
    p.add_argument("--cache-dir", type=Path, help=f"policy files (env {CACHE_DIR_ENV})")
    p.add_argument(
        "--layout",
        action="append",
        type=Path,
        default=[],
        metavar="FILE",
        help="layout JSON to register (its name is the layout id); the last one is activated",
    )
    p.add_argument("--instance", help="instance id (default <host>-<pid>)")
    p.add_argument("--stats-period-s", type=float, default=5.0)
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")
    p.add_argument(
        "--cold-rebuilds",
        action="store_true",
        help="build every new layout cold instead of from the closest cached tables",
    )
    p.add_argument(
        "--build-processes",
        type=_positive,
        default=1,
        metavar="N",
        help="split a cold build into N goal shards, one process each (default 1)",
    )
    return p


def load_settings(argv: Sequence[str] | None, env: Mapping[str, str]) -> Settings:
    """Settings from flags, falling back to the environment, then to defaults."""
    p = parser()
    args = p.parse_args(argv)
    try:
        config_file = zenoh_config(args.zenoh_config, env)
    except ValueError as exc:
        refuse(p, str(exc))
    return Settings(
        connect=connect_endpoints(args.zenoh_connect, env),
        keys=key_space(args.site, env),
        cache_dir=cache_dir(args.cache_dir, env),
        layout_files=tuple(args.layout),
        instance=args.instance or default_instance(),
        stats_period_s=args.stats_period_s,
        parent_pid=args.parent_pid,
        zenoh_config=config_file,
        incremental=not args.cold_rebuilds,
        build_processes=args.build_processes,
    )
