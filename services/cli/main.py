"""``aislesight``: one entry point, one sub-command per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from services.cli import (
    evaluate_cmd,
    layout_cmd,
    policy_cmd,
    replay,
    router_cmd,
    service_cmd,
    simulate_cmd,
    up_cmd,
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = argparse.ArgumentParser(
        prog="aislesight",
        description="Worker intention recognition for robotized warehouses.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    replay.add_parser(sub)
    layout_cmd.add_parser(sub)
    policy_cmd.add_parser(sub)
    evaluate_cmd.add_parser(sub)
    up_cmd.add_parser(sub)
    router_cmd.add_parser(sub)
    service_cmd.add_parsers(sub)
    simulate_cmd.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in service_cmd.SERVICES:
        return service_cmd.run_service(argv[0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except BrokenPipeError:
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        return 130
