"""``aislesight simulate``: simulated workers walking between goals, publishing their poses."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from services.process import configure_logging
from services.simulator.app import add_arguments, run, settings_from_args


def add_parser(sub: Any) -> None:
    """Register the sub-command."""
    p = sub.add_parser(
        "simulate",
        help="simulated workers walking between goals, publishing PoseSample",
        description=__doc__,
    )
    add_arguments(p)
    p.set_defaults(run=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    """Execute ``simulate``."""
    configure_logging()
    try:
        settings = settings_from_args(args, os.environ)
    except ValueError as exc:
        print(f"aislesight simulate: {exc}", file=sys.stderr)
        return 2
    return run(settings)
