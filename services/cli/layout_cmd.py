"""``aislesight layout``: make layout JSON files from outside maps or from a generator."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from services.cli.output import one_line, write_atomically
from shared.core.generator import warehouse_layout
from shared.core.layout import Layout
from shared.importers import DEFAULT_FREE_FRACTION, GoalSnap, LayoutImportError, import_layout
from shared.layout_file import PROFILES, RECOMMENDED_PROFILE, ModelSection, save_layout

IMPORT_PROG = "aislesight layout import"
GENERATE_PROG = "aislesight layout generate"


def add_parser(sub: Any) -> None:
    """Register the sub-command and its ``import`` and ``generate`` actions."""
    p = sub.add_parser("layout", help="import or generate a layout JSON file", description=__doc__)
    actions = p.add_subparsers(dest="layout_command", required=True, metavar="ACTION")
    _add_import(actions)
    _add_generate(actions)


def _add_profile(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default=RECOMMENDED_PROFILE,
        help="model profile written into the file's model section (default "
        f"{RECOMMENDED_PROFILE}: the best measured on real walking data, docs/evaluation.md)",
    )


def _add_import(actions: Any) -> None:
    p = actions.add_parser(
        "import",
        help="convert a Moving AI .map or a ROS map.yaml plus a goals CSV",
        description="Convert a Moving AI .map or a ROS map_server map.yaml (with its PGM/PNG "
        "image) and a goals CSV (id,x_m,y_m in the map frame) into a layout JSON file. Goals "
        "in blocked cells are moved to the nearest free cell, with a warning.",
    )
    p.add_argument("source", type=Path, metavar="SOURCE", help="a .map or a map.yaml file")
    p.add_argument(
        "--goals", required=True, type=Path, metavar="GOALS.csv", help="CSV with id,x_m,y_m"
    )
    p.add_argument(
        "--cell-size",
        type=float,
        metavar="M",
        help="cell side in metres (.map: default 1; map.yaml: default the map resolution, "
        "must be a whole multiple of it)",
    )
    p.add_argument("--name", help="layout name (default: the map file's name without suffix)")
    p.add_argument(
        "--free-fraction",
        type=float,
        metavar="F",
        help="map.yaml only: a cell is free when at least this share of its pixels is free "
        f"(default {DEFAULT_FREE_FRACTION})",
    )
    p.add_argument("-o", "--output", required=True, type=Path, metavar="LAYOUT.json")
    _add_profile(p)
    p.set_defaults(run=run_import)


def _add_generate(actions: Any) -> None:
    p = actions.add_parser(
        "generate",
        help="generate a block warehouse (defaults: shaped like Moving AI warehouse-10-20-10-2-1)",
        description="Generate rack blocks separated by aisles, with pick goals next to racks.",
    )
    p.add_argument("--blocks", type=int, nargs=2, default=[10, 20], metavar=("NX", "NY"))
    p.add_argument("--block-size", type=int, nargs=2, default=[10, 2], metavar=("W", "H"))
    p.add_argument("--aisle", type=int, default=1, help="cells between blocks (default 1)")
    p.add_argument("--border", type=int, nargs=2, default=[25, 1], metavar=("BX", "BY"))
    p.add_argument("--wall", type=int, default=1, help="blocked frame thickness (default 1)")
    p.add_argument("--goals", type=int, default=10, metavar="N", help="pick goals (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the goal draw (default 0)")
    p.add_argument("--cell-size", type=float, default=1.0, metavar="M")
    p.add_argument("--name", help="layout name (default: warehouse-NX-NY-W-H-AISLE)")
    p.add_argument("-o", "--output", required=True, type=Path, metavar="LAYOUT.json")
    _add_profile(p)
    p.set_defaults(run=run_generate)


def _snap_warning(snap: GoalSnap) -> str:
    (px, py), (fx, fy), (tx, ty) = snap.point_m, snap.from_cell, snap.to_cell
    return (
        f"{IMPORT_PROG}: warning: goal {snap.id!r} at ({px:.3f}, {py:.3f}) m lies in blocked "
        f"cell ({fx}, {fy}); moved {snap.distance_m:.2f} m to free cell ({tx}, {ty})"
    )


def _write(prog: str, layout: Layout, path: Path, out: TextIO, profile: str) -> int:
    try:
        model = ModelSection(profile=profile)  # type: ignore[arg-type]
        write_atomically(path, lambda tmp: save_layout(layout, tmp, model))
    except OSError as exc:
        print(f"{prog}: {path}: cannot write layout: {exc.strerror or exc}", file=sys.stderr)
        return 2
    out.write(
        f"wrote {path}: {layout.width}x{layout.height} cells of {layout.cell_size_m:g} m, "
        f"{layout.n_cells} free, {len(layout.goals)} goals; model profile {profile!r} "
        '(change it in the file\'s "model" section)\n'
    )
    return 0


def run_import(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """Execute ``layout import``; returns the exit status (2 on a bad input)."""
    try:
        result = import_layout(
            args.source,
            args.goals,
            cell_size_m=args.cell_size,
            name=args.name,
            free_fraction=args.free_fraction,
        )
    except LayoutImportError as exc:
        print(f"{IMPORT_PROG}: {one_line(exc)}", file=sys.stderr)
        return 2
    for snap in result.snaps:
        print(_snap_warning(snap), file=sys.stderr)
    return _write(IMPORT_PROG, result.layout, args.output, out, args.profile)


def run_generate(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """Execute ``layout generate``; returns the exit status (2 on bad parameters)."""
    (nx, ny), (bw, bh) = args.blocks, args.block_size
    name = args.name or f"warehouse-{nx}-{ny}-{bw}-{bh}-{args.aisle}"
    try:
        layout = warehouse_layout(
            nx,
            ny,
            bw,
            bh,
            args.aisle,
            (args.border[0], args.border[1]),
            args.goals,
            args.seed,
            name=name,
            wall=args.wall,
            cell_size_m=args.cell_size,
        )
    except ValueError as exc:
        print(f"{GENERATE_PROG}: {exc}", file=sys.stderr)
        return 2
    return _write(GENERATE_PROG, layout, args.output, out, args.profile)
