"""``aislesight up``: an embedded zenoh router plus the policy cache, the tracker(s), the HTTP
gateway (unless ``--no-gateway``) and (unless ``--no-demo``) a simulated fleet, each a child
process. A child that exits is restarted (after 0.5 s, doubling up to 10 s while it keeps
exiting soon after its start); one that exits 5 times in a row within 10 s of starting stops
the stack (exit status 1). Ctrl-C (SIGINT) or SIGTERM stops them all. A status line is printed
every ``--status-period-s``."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import zenoh

from services.cli.children import PREFIX, Children
from services.cli.status_line import StackWatch, format_status
from services.flags import DEFAULT_LISTEN, add_site, cache_dir
from services.process import stop_on_signals
from services.session import router_config
from shared.keys import KeySpace, root_for
from shared.layout_file import LayoutFileError, load_layout

DEFAULT_LAYOUT = Path(__file__).resolve().parents[2] / "examples" / "paper" / "layout.json"
DEFAULT_HTTP_HOST = "127.0.0.1"
DEFAULT_HTTP_PORT = 8000
SUPERVISE_PERIOD_S = 0.2


def add_parser(sub: Any) -> None:
    """Register the sub-command."""
    p = sub.add_parser("up", help="run a router, the policy cache, a tracker and a demo fleet")
    p.description = __doc__
    p.add_argument("--zenoh-listen", default=DEFAULT_LISTEN, help=f"default {DEFAULT_LISTEN}")
    p.add_argument("--layout", type=Path, default=DEFAULT_LAYOUT, help="layout JSON to activate")
    p.add_argument("--no-demo", action="store_true", help="do not start the simulated fleet")
    p.add_argument("--workers", type=int, default=3, help="simulated workers (default 3)")
    p.add_argument(
        "--trackers", type=int, default=1, help="tracker processes sharing the workers (default 1)"
    )
    p.add_argument("--cache-dir", type=Path, help="policy files (default as `policy build`)")
    add_site(p)
    p.add_argument(
        "--http-host",
        default=os.environ.get("AISLESIGHT_GATEWAY_HTTP_HOST", DEFAULT_HTTP_HOST),
        help=f"the gateway's HTTP address (env AISLESIGHT_GATEWAY_HTTP_HOST, default "
        f"{DEFAULT_HTTP_HOST})",
    )
    p.add_argument(
        "--http-port",
        type=int,
        default=os.environ.get("AISLESIGHT_GATEWAY_HTTP_PORT", str(DEFAULT_HTTP_PORT)),
        help=f"the gateway's HTTP port (env AISLESIGHT_GATEWAY_HTTP_PORT, default "
        f"{DEFAULT_HTTP_PORT})",
    )
    p.add_argument("--no-gateway", action="store_true", help="do not start the HTTP gateway")
    p.add_argument(
        "--status-period-s",
        type=float,
        default=5.0,
        help="print a status line this often (default 5; 0: never)",
    )
    p.set_defaults(run=run)


def connect_endpoint(listen: str) -> str:
    """The endpoint children connect to: the listen endpoint, with a wildcard host made local."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(f"/{wildcard}:", "/127.0.0.1:")
    return listen


def http_base(host: str, port: int) -> str:
    """The gateway's base URL (a wildcard host made local, an IPv6 address in brackets).

    >>> http_base("0.0.0.0", 8000), http_base("::1", 8080)
    ('http://127.0.0.1:8000', 'http://[::1]:8080')
    """
    host = "127.0.0.1" if host in ("0.0.0.0", "", "::") else host
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def child_commands(
    args: argparse.Namespace, cache_dir: Path, parent_pid: int
) -> dict[str, list[str]]:
    """The command line of every child process, by name."""
    common = ["--zenoh-connect", connect_endpoint(args.zenoh_listen)]
    common += ["--parent-pid", str(parent_pid)]
    if args.site:
        common += ["--site", args.site]
    py = [sys.executable, "-m"]
    layout = ["--layout", str(args.layout)]
    commands = {
        "policy_cache": [*py, "services.policy_cache", "--cache-dir", str(cache_dir), *layout],
    }
    for i in range(args.trackers):
        name = "tracker" if args.trackers == 1 else f"tracker-{i + 1}"
        commands[name] = [*py, "services.tracker"]
    if not args.no_gateway:
        http = ["--http-host", args.http_host, "--http-port", str(args.http_port)]
        commands["gateway"] = [*py, "services.gateway", *http]
    if not args.no_demo:
        commands["simulator"] = [*py, "services.simulator", *layout]
        commands["simulator"] += ["--workers", str(args.workers)]
    return {name: [*cmd, *common] for name, cmd in commands.items()}


def print_banner(args: argparse.Namespace, keys: KeySpace, children: Children) -> None:
    """What runs, and the keys to subscribe to."""
    print(f"router listening on {args.zenoh_listen}")
    for name, proc in children.procs.items():
        print(f"started {name} pid {proc.pid}")
    if "gateway" in children.procs:
        base = http_base(args.http_host, args.http_port)
        print(f"dashboard: {base}/")
        print(f"api: {base}/api/v1")
    print("subscribe to:")
    print(f"  {keys.all_intents()}      intent estimates (IntentEstimate JSON)")
    print(f"  {keys.all_rejected()}    rejected inputs (Rejection JSON)")
    print(f"  {keys.rejected()}             refused requests, bad keys (Rejection JSON)")
    print(f"  {keys.all_expired()}     tracks ended (WorkerExpired JSON)")
    print(f"  {keys.all_tracked()}  liveliness: which tracker tracks whom")
    print(f"  {keys.all_policy_status()}     build status (PolicyStatus JSON)")
    print(f"  {keys.all_services()}       liveliness of the services")
    print(f"publish poses on {keys.all_poses()} (PoseSample JSON)", flush=True)


def check_args(args: argparse.Namespace) -> str | None:
    """What is wrong with the flags, or ``None``."""
    if args.trackers < 1:
        return "--trackers must be >= 1"
    if args.status_period_s < 0:
        return "--status-period-s must be >= 0"
    if not 0 < args.http_port < 65536:
        return "--http-port must be in 1..65535"
    return None


def serve(children: Children, watch: StackWatch | None, period_s: float, stop: Any) -> int:
    """Supervise the children and print the status line until ``stop`` is set (0) or a child
    cannot start (1)."""
    next_status = time.monotonic() + period_s
    while not stop.is_set():
        failure = children.check()
        if failure is not None:
            print(failure, file=sys.stderr, flush=True)
            return 1
        if watch is not None and time.monotonic() >= next_status:
            status = replace(watch.status(), restarts=tuple(children.restarts().items()))
            print(format_status(time.strftime("%H:%M:%S"), status), flush=True)
            next_status += period_s
        stop.wait(SUPERVISE_PERIOD_S)  # supervision period, not synchronisation
    return 0


def run(args: argparse.Namespace) -> int:
    """Execute ``up``; returns when stopped."""
    problem = check_args(args)
    if problem is not None:
        print(f"{PREFIX} {problem}", file=sys.stderr)
        return 2
    try:
        load_layout(args.layout)
        keys = KeySpace(root_for(args.site))
    except (LayoutFileError, ValueError) as exc:
        print(f"{PREFIX} {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    cache = cache_dir(args.cache_dir, os.environ)
    children = Children(child_commands(args, cache, os.getpid()))
    router = watch = None
    try:
        # children first: no process is forked while this process holds a zenoh session
        # (restarts later exec a fresh interpreter at once, which is safe: see children.py)
        children.start_all()
        try:
            router = zenoh.open(router_config(args.zenoh_listen))
        except zenoh.ZError as exc:
            print(f"{PREFIX} cannot open the router on {args.zenoh_listen}: {exc}", file=sys.stderr)
            return 1
        if args.status_period_s > 0:
            watch = StackWatch(router, keys)
        print_banner(args, keys, children)
        status = serve(children, watch, args.status_period_s, stop)
    finally:
        children.stop()
        if watch is not None:
            watch.close()
        if router is not None:
            router.close()  # type: ignore[no-untyped-call]
    print("stopped", flush=True)
    return status
