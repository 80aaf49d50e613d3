"""``aislesight tracker ...``, ``aislesight policy-cache ...`` and ``aislesight gateway ...``: the
services, run alone with the flags of ``python -m services.tracker`` /
``python -m services.policy_cache`` / ``python -m services.gateway``."""

from __future__ import annotations

import argparse
from typing import Any


def add_parsers(sub: Any) -> None:
    """Register one sub-command per service; every argument after it goes to the service."""
    for name, help_text in (
        ("tracker", "run a tracker (flags: aislesight tracker --help)"),
        ("policy-cache", "run the policy cache (flags: aislesight policy-cache --help)"),
        ("gateway", "run the HTTP gateway and dashboard (flags: aislesight gateway --help)"),
    ):
        p = sub.add_parser(name, help=help_text, add_help=False)
        p.add_argument("service_args", nargs=argparse.REMAINDER)
        p.set_defaults(run=run, service=name)


SERVICES = ("tracker", "policy-cache", "gateway")


def run_service(name: str, argv: list[str]) -> int:
    """Run a service's composition root with its own arguments (``--help`` included)."""
    if name == "tracker":
        from services.tracker.app import main
    elif name == "gateway":
        from services.gateway.main import main
    else:
        from services.policy_cache.app import main
    return main(argv)


def run(args: argparse.Namespace) -> int:
    """The sub-command's entry (``aislesight.main`` dispatches before parsing, so that the
    service parses every flag itself)."""
    return run_service(args.service, args.service_args)
