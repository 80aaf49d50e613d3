"""``aislesight up``: an embedded zenoh router plus the policy cache, a tracker and (unless
``--no-demo``) a simulated fleet, each a child process; Ctrl-C (SIGINT) or SIGTERM stops them
all."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import zenoh

from services.cli.policy_cmd import default_cache_dir
from services.process import stop_on_signals
from services.session import DEFAULT_ENDPOINT
from shared.keys import KeySpace, root_for
from shared.layout_file import LayoutFileError, load_layout

DEFAULT_LISTEN = DEFAULT_ENDPOINT
DEFAULT_LAYOUT = Path(__file__).resolve().parents[2] / "examples" / "paper" / "layout.json"
STOP_TIMEOUT_S = 15.0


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
    p.add_argument("--site", help="site name: keys live under site/<name>/aislesight")
    p.set_defaults(run=run)


def connect_endpoint(listen: str) -> str:
    """The endpoint children connect to: the listen endpoint, with a wildcard host made local."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(f"/{wildcard}:", "/127.0.0.1:")
    return listen


def router_config(*listen: str) -> zenoh.Config:
    """A router session listening on every endpoint of ``listen``, multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def child_commands(args: argparse.Namespace, cache_dir: Path) -> dict[str, list[str]]:
    """The command line of every child process, by name."""
    common = ["--zenoh-connect", connect_endpoint(args.zenoh_listen)]
    common += ["--parent-pid", str(os.getpid())]
    if args.site:
        common += ["--site", args.site]
    py = [sys.executable, "-m"]
    commands = {
        "policy_cache": [
            *py,
            "services.policy_cache",
            "--cache-dir",
            str(cache_dir),
            "--layout",
            str(args.layout),
            *common,
        ],
    }
    for i in range(args.trackers):
        name = "tracker" if args.trackers == 1 else f"tracker-{i + 1}"
        commands[name] = [*py, "services.tracker", *common]
    if not args.no_demo:
        commands["simulator"] = [
            *py,
            "services.simulator",
            "--layout",
            str(args.layout),
            "--workers",
            str(args.workers),
            *common,
        ]
    return commands


def stop_children(children: dict[str, subprocess.Popen[bytes]]) -> None:
    """SIGTERM every child, wait, then SIGKILL whatever is left (no orphan survives)."""
    for proc in children.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for name, proc in children.items():
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            print(f"aislesight up: {name} did not stop; killing it", file=sys.stderr)
            proc.kill()
            proc.wait()


def print_banner(keys: KeySpace, listen: str, children: dict[str, subprocess.Popen[bytes]]) -> None:
    """What runs, and the keys to subscribe to."""
    print(f"router listening on {listen}")
    for name, proc in children.items():
        print(f"started {name} pid {proc.pid}")
    print("subscribe to:")
    print(f"  {keys.all_intents()}      intent estimates (IntentEstimate JSON)")
    print(f"  {keys.all_rejected()}    rejected inputs (Rejection JSON)")
    print(f"  {keys.all_expired()}     tracks ended (WorkerExpired JSON)")
    print(f"  {keys.all_tracked()}  liveliness: which tracker tracks whom")
    print(f"  {keys.all_policy_status()}     build status (PolicyStatus JSON)")
    print(f"  {keys.all_services()}       liveliness of the services")
    print(f"publish poses on {keys.all_poses()} (PoseSample JSON)", flush=True)


def run(args: argparse.Namespace) -> int:
    """Execute ``up``; returns when stopped."""
    if args.trackers < 1:
        print("aislesight up: --trackers must be >= 1", file=sys.stderr)
        return 2
    try:
        load_layout(args.layout)
        keys = KeySpace(root_for(args.site))
    except (LayoutFileError, ValueError) as exc:
        print(f"aislesight up: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    cache_dir = args.cache_dir or default_cache_dir()
    children: dict[str, subprocess.Popen[bytes]] = {}
    status = 0
    router = None
    try:
        # children first: no process is ever forked while this process holds a zenoh session
        for name, cmd in child_commands(args, cache_dir).items():
            children[name] = subprocess.Popen(cmd)
        try:
            router = zenoh.open(router_config(args.zenoh_listen))
        except zenoh.ZError as exc:
            print(
                f"aislesight up: cannot open the router on {args.zenoh_listen}: {exc}",
                file=sys.stderr,
            )
            return 1
        print_banner(keys, args.zenoh_listen, children)
        while not stop.is_set():
            dead = [n for n, p in children.items() if p.poll() is not None]
            if dead:
                print(f"aislesight up: {', '.join(dead)} exited; stopping", file=sys.stderr)
                status = 1
                break
            stop.wait(0.2)  # supervision period, not synchronisation
    finally:
        stop_children(children)
        if router is not None:
            router.close()  # type: ignore[no-untyped-call]
    print("stopped", flush=True)
    return status
