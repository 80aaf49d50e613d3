"""``aislesight policy build``: build (or load) a layout's tables and print a summary."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from services.flags import CACHE_DIR_ENV, cache_dir
from shared.layout_file import LayoutFileError, load_layout
from shared.policy_store import PolicyCache

if TYPE_CHECKING:
    from shared.core.layout import Layout
    from shared.core.params import ModelParams
    from shared.core.policy import PolicyTables


def add_parser(sub: Any) -> None:
    """Register ``policy build``."""
    p = sub.add_parser("policy", help="offline policy tables")
    psub = p.add_subparsers(dest="policy_command", required=True, metavar="ACTION")
    b = psub.add_parser("build", help="build or load the tables of a layout", description=__doc__)
    b.add_argument("layout", type=Path, help="layout JSON file")
    b.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help=f"where tables are stored (default: ${CACHE_DIR_ENV} or ~/.cache/aislesight/policies)",
    )
    b.add_argument("--no-progress", action="store_true", help="never draw a progress bar")
    b.add_argument(
        "--build-processes",
        type=int,
        default=1,
        metavar="N",
        help="split the build into N goal shards, one process each, merged into the same "
        "tables (default 1; no progress bar above 1)",
    )
    b.set_defaults(run=run_build)


class _Bar:
    """A one-line progress bar on a terminal's stderr; silent elsewhere."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.last = ""

    def __call__(self, phase: str, fraction: float) -> None:
        if not self.enabled:
            return
        filled = int(30 * fraction)
        line = f"\r{phase:<22} [{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:5.1f}%"
        if line != self.last:
            sys.stderr.write(line)
            sys.stderr.flush()
            self.last = line

    def close(self) -> None:
        if self.enabled and self.last:
            sys.stderr.write("\n")


def run_build(args: argparse.Namespace) -> int:
    """Execute ``policy build``."""
    try:
        loaded = load_layout(args.layout)
    except LayoutFileError as exc:
        print(f"aislesight policy build: {exc}", file=sys.stderr)
        return 2
    if args.build_processes < 1:
        print("aislesight policy build: --build-processes must be at least 1", file=sys.stderr)
        return 2
    cache = PolicyCache(cache_dir(args.cache_dir, os.environ))
    bar = _Bar(not args.no_progress)

    def build(lay: Layout, params: ModelParams) -> PolicyTables:
        # imported on a miss only: numba and the kernels are most of a cache hit's start-up
        if args.build_processes > 1:
            from shared.fast.shards import build_policy_sharded

            return build_policy_sharded(lay, params, args.build_processes)
        from shared.fast.build import build_policy_fast

        return build_policy_fast(lay, params, progress=bar)

    start = time.perf_counter()
    # a hit reads and verifies the whole file; the gains are recomputed only by their users
    found = cache.find(loaded.layout, loaded.model)
    if found is not None:
        summary = (found.iterations, found.nbytes, found.key, found.path, True)
    else:
        try:
            result = cache.get_or_build(loaded.layout, loaded.model, build)
        finally:
            bar.close()
        if result.rebuilt_reason:
            print(f"aislesight policy build: rebuilt: {result.rebuilt_reason}", file=sys.stderr)
        it = result.tables.iterations
        summary = (it, result.nbytes, result.key, result.path, result.cached)
    seconds = time.perf_counter() - start
    iterations, nbytes, key, path, cached = summary
    lay = loaded.layout
    print(f"layout      {lay.name} ({lay.width}x{lay.height}, {lay.n_cells} free cells)")
    print(f"states      {lay.n_states}")
    print(f"goals       {len(lay.goals)}")
    print(f"iterations  {iterations}")
    print(f"seconds     {seconds:.3f} ({'loaded from cache' if cached else 'built'})")
    print(f"bytes       {nbytes}")
    print(f"key         {key}")
    print(f"file        {path}")
    return 0
