"""Settings of the policy cache, read from flags and environment variables (nothing at import)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from services.session import (
    DEFAULT_ENDPOINT,
    ZENOH_CONFIG_ENV,
    default_instance,
    zenoh_config_path,
)
from shared.keys import KeySpace, root_for

DEFAULT_CONNECT = DEFAULT_ENDPOINT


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
    """

    connect: tuple[str, ...]
    keys: KeySpace
    cache_dir: Path
    layout_files: tuple[Path, ...] = ()
    instance: str = "policy-cache"
    stats_period_s: float = 5.0
    parent_pid: int | None = None
    zenoh_config: Path | None = None


def parser() -> argparse.ArgumentParser:
    """The flags of ``python -m services.policy_cache``."""
    p = argparse.ArgumentParser(
        prog="python -m services.policy_cache",
        description="Register layouts, build their policy tables off the serving thread, "
        "and serve them on policy/{layout_id}.",
    )
    p.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint, repeatable (env AISLESIGHT_ZENOH_CONNECT, comma-separated; "
        f"default {DEFAULT_CONNECT})",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help=f"zenoh configuration file (JSON5; env {ZENOH_CONFIG_ENV}): TLS, credentials and "
        "other transport settings; what it sets wins over the other zenoh flags",
    )
    p.add_argument("--site", help="site name: keys live under site/<name>/aislesight")
    p.add_argument("--cache-dir", type=Path, help="policy files (env AISLESIGHT_CACHE_DIR)")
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
    return p


def load_settings(argv: Sequence[str] | None, env: Mapping[str, str]) -> Settings:
    """Settings from flags, falling back to the environment, then to defaults."""
    p = parser()
    args = p.parse_args(argv)
    try:
        zenoh_config = zenoh_config_path(args.zenoh_config, env)
    except ValueError as exc:
        p.error(str(exc))
    connect = args.zenoh_connect or [
        e for e in env.get("AISLESIGHT_ZENOH_CONNECT", DEFAULT_CONNECT).split(",") if e
    ]
    cache = args.cache_dir or (
        Path(env["AISLESIGHT_CACHE_DIR"])
        if env.get("AISLESIGHT_CACHE_DIR")
        else Path(env.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "aislesight" / "policies"
    )
    return Settings(
        connect=tuple(connect),
        keys=KeySpace(root_for(args.site or env.get("AISLESIGHT_SITE") or None)),
        cache_dir=cache,
        layout_files=tuple(args.layout),
        instance=args.instance or default_instance(),
        stats_period_s=args.stats_period_s,
        parent_pid=args.parent_pid,
        zenoh_config=zenoh_config,
    )
