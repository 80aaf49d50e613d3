"""``aislesight router``: a bare zenoh router (a zenoh session in router mode) until SIGINT or
SIGTERM. For sites that do not run ``zenohd``, for benchmarks and for tests."""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from typing import Any

import zenoh

from services.flags import DEFAULT_LISTEN, add_zenoh_config, zenoh_config
from services.process import stop_on_signals
from services.session import ZENOH_CONFIG_ENV, router_config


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
    add_zenoh_config(
        p,
        f"zenoh configuration (JSON5; env {ZENOH_CONFIG_ENV}): TLS, authentication, access "
        "control; its mode, listen endpoints and scouting win over the flags",
    )
    p.set_defaults(run=run)


def endpoints(value: str) -> list[str]:
    """A router's endpoints from a config value, a list or one per mode.

    >>> endpoints('["tcp/h:1"]'), endpoints('{"router": ["tls/h:2"], "peer": []}')
    (['tcp/h:1'], ['tls/h:2'])
    """
    parsed = json.loads(value)
    return list(parsed.get("router", []) if isinstance(parsed, dict) else parsed)


def run(args: argparse.Namespace) -> int:
    """Execute ``router``; returns when stopped."""
    listen = args.zenoh_listen or [DEFAULT_LISTEN]
    try:
        config_file = zenoh_config(args.zenoh_config, os.environ)
    except ValueError as exc:
        print(f"aislesight router: {exc}", file=sys.stderr)
        return 2
    conf = router_config(*listen, config_file=config_file)
    listen = endpoints(conf.get_json("listen/endpoints"))
    stop: threading.Event = stop_on_signals()
    try:
        router = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"aislesight router: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    try:
        print(f"router listening on {', '.join(listen)}", flush=True)
        stop.wait()
    finally:
        router.close()  # type: ignore[no-untyped-call]
    return 0
