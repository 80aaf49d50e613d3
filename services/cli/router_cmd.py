"""``aislesight router``: a bare zenoh router (a zenoh session in router mode) until SIGINT or
SIGTERM. For sites that do not run ``zenohd``, for benchmarks and for tests."""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Any

import zenoh

from services.cli.up_cmd import DEFAULT_LISTEN, router_config
from services.process import stop_on_signals


def add_parser(sub: Any) -> None:
    """Register the sub-command."""
    p = sub.add_parser("router", help="run a bare zenoh router")
    p.description = __doc__
    p.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN})",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``router``; returns when stopped."""
    listen = args.zenoh_listen or [DEFAULT_LISTEN]
    stop: threading.Event = stop_on_signals()
    try:
        router = zenoh.open(router_config(*listen))
    except zenoh.ZError as exc:
        print(f"aislesight router: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    try:
        print(f"router listening on {', '.join(listen)}", flush=True)
        stop.wait()
    finally:
        router.close()  # type: ignore[no-untyped-call]
    return 0
