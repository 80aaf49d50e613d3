"""Map importers: build a :class:`~shared.core.layout.Layout` from an outside map and goal list.

Supported maps, chosen by the file name: Moving AI grid maps (``*.map``, one character per
cell, origin ``(0, 0)``) and ROS ``map_server`` maps (``*.yaml`` / ``*.yml`` with a PGM or PNG
image, pooled into cells and kept in the map's metric frame). Goals come from a CSV with header
``id,x_m,y_m`` in metres of the same frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from shared.core.layout import BoolGrid, Layout
from shared.importers.goals import GoalsFileError, GoalSnap, place_goals, read_goals_csv
from shared.importers.movingai import MovingAiMapError, read_movingai_map
from shared.importers.rosmap import DEFAULT_FREE_FRACTION, RosMapError, read_ros_map

__all__ = [
    "DEFAULT_FREE_FRACTION",
    "GoalSnap",
    "ImportedLayout",
    "LayoutImportError",
    "import_layout",
]

MOVINGAI_SUFFIXES = (".map",)
ROS_SUFFIXES = (".yaml", ".yml")


class LayoutImportError(ValueError):
    """A map or goals file could not be imported; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class ImportedLayout:
    """The result of an import.

    Attributes:
        layout: The layout, in the map's metric frame.
        snaps: The goals that fell on blocked cells and were moved, in goal order.
    """

    layout: Layout
    snaps: tuple[GoalSnap, ...]


def _grid(
    source: Path, cell_size_m: float | None, free_fraction: float | None
) -> tuple[BoolGrid, float, tuple[float, float]]:
    suffix = source.suffix.lower()
    if suffix in MOVINGAI_SUFFIXES:
        if free_fraction is not None:
            raise LayoutImportError(f"{source}: a free fraction applies to ROS maps only")
        size = 1.0 if cell_size_m is None else cell_size_m
        if not math.isfinite(size) or size <= 0:
            raise LayoutImportError(f"{source}: cell size must be a positive number, got {size}")
        return read_movingai_map(source), size, (0.0, 0.0)
    if suffix in ROS_SUFFIXES:
        fraction = DEFAULT_FREE_FRACTION if free_fraction is None else free_fraction
        grid = read_ros_map(source, cell_size_m, fraction)
        return grid.free, grid.cell_size_m, grid.origin_m
    raise LayoutImportError(
        f"{source}: unknown map format {suffix or '(no suffix)'!r} "
        f"(expected .map for Moving AI or .yaml for ROS map_server)"
    )


def import_layout(
    source: str | Path,
    goals: str | Path,
    *,
    cell_size_m: float | None = None,
    name: str | None = None,
    free_fraction: float | None = None,
) -> ImportedLayout:
    """Import a map and a goals CSV as a layout.

    Args:
        source: A Moving AI ``.map`` or a ROS ``map.yaml``.
        goals: CSV with header ``id,x_m,y_m``, metres in the map frame.
        cell_size_m: Side of one cell, metres. Moving AI: default 1 (one character per cell
            either way). ROS: default the map resolution; must be a whole multiple of it.
        name: Layout name (default: the map file's stem).
        free_fraction: ROS only: share of a cell's pixels that must be free for the cell to be
            free, in ``(0, 1]`` (default :data:`DEFAULT_FREE_FRACTION`, 0.9).

    Returns:
        The layout and the goals that were moved off blocked cells.

    Raises:
        LayoutImportError: naming the file and the problem (unreadable file, missing key,
            malformed row, goal off the map, no free cells, ...).
    """
    src = Path(source)
    try:
        free, size, origin = _grid(src, cell_size_m, free_fraction)
        points = read_goals_csv(goals)
    except (MovingAiMapError, RosMapError, GoalsFileError) as exc:
        raise LayoutImportError(str(exc)) from None
    if not free.any():
        raise LayoutImportError(f"{src}: the map has no free cells")
    try:
        placed, snaps = place_goals(points, free, size, origin, str(goals))
    except GoalsFileError as exc:
        raise LayoutImportError(str(exc)) from None
    try:
        layout = Layout(name or src.stem, free, placed, size, origin)
    except ValueError as exc:
        raise LayoutImportError(f"{goals}: {exc}") from None
    return ImportedLayout(layout, snaps)
