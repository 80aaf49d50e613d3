"""``aislesight``: one entry point, one sub-command per job.

Only the module of the sub-command given is imported (the others pull in numba, zenoh, the
evaluation suite...), so a short command such as a cache hit of ``policy build`` starts fast;
``aislesight --help`` and an unknown command build the whole parser.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from services.cli import service_cmd

# sub-command -> (module under services.cli, its registering function), in help order
COMMANDS: dict[str, tuple[str, str]] = {
    "replay": ("replay", "add_parser"),
    "layout": ("layout_cmd", "add_parser"),
    "policy": ("policy_cmd", "add_parser"),
    "evaluate": ("evaluate_cmd", "add_parser"),
    "up": ("up_cmd", "add_parser"),
    "router": ("router_cmd", "add_parser"),
    "tracker": ("service_cmd", "add_parsers"),
    "policy-cache": ("service_cmd", "add_parsers"),
    "gateway": ("service_cmd", "add_parsers"),
    "simulate": ("simulate_cmd", "add_parser"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of every sub-command, or of ``only`` (a key of ``COMMANDS``)."""
    parser = argparse.ArgumentParser(
        prog="aislesight",
        description="Worker intention recognition for robotized warehouses.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    registered: set[tuple[str, str]] = set()
    for name, entry in COMMANDS.items():
        if (only is not None and name != only) or entry in registered:
            continue
        registered.add(entry)
        module = importlib.import_module(f"services.cli.{entry[0]}")
        getattr(module, entry[1])(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in service_cmd.SERVICES:
        return service_cmd.run_service(argv[0], argv[1:])
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except BrokenPipeError:
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        return 130
