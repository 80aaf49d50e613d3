"""Goal CSV files (header ``id,x_m,y_m``, metres in the map frame) and placing goals on a grid.

A goal at ``(x, y)`` metres lies in cell ``(floor((x - ox) / c), floor((y - oy) / c))`` for the
layout origin ``(ox, oy)`` and cell size ``c``. A goal in a blocked cell is moved to the nearest
free cell (Euclidean distance between cell centres; ties go to the smallest ``(y, x)``); a goal
off the map is an error.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.core.layout import BoolGrid, Goal
from shared.importers.text import read_text

COLUMNS = ("id", "x_m", "y_m")


class GoalsFileError(ValueError):
    """A goals file could not be read or placed; the message names the file and the problem."""


@dataclass(frozen=True)
class GoalPoint:
    """A goal as written in the file.

    Attributes:
        id: Goal id.
        x_m: East coordinate in the map frame, metres.
        y_m: North coordinate in the map frame, metres.
        line: 1-based line in the file (the header is line 1).
    """

    id: str
    x_m: float
    y_m: float
    line: int = 0


@dataclass(frozen=True)
class GoalSnap:
    """A goal that fell on a blocked cell and was moved.

    Attributes:
        id: Goal id.
        point_m: ``(x, y)`` metres of the goal in the file.
        from_cell: ``(x, y)`` blocked cell the point lies in.
        to_cell: ``(x, y)`` nearest free cell, where the goal now is.
        distance_m: Distance between the two cell centres, metres.
    """

    id: str
    point_m: tuple[float, float]
    from_cell: tuple[int, int]
    to_cell: tuple[int, int]
    distance_m: float


def _coordinate(source: str, line: int, column: str, text: str | None) -> float:
    value = (text or "").strip()
    try:
        number = float(value)
    except ValueError:
        raise GoalsFileError(
            f"{source}:{line}: column {column!r} is not a number: {value!r}"
        ) from None
    if not math.isfinite(number):
        raise GoalsFileError(f"{source}:{line}: column {column!r} is not finite: {value!r}")
    return number


def parse_goals_csv(text: str, source: str = "<goals>") -> list[GoalPoint]:
    """Parse a goals CSV (extra columns are ignored).

    Args:
        text: The file's text.
        source: Name used in error messages.

    Returns:
        The goals in file order.

    Raises:
        GoalsFileError: on a missing column, a malformed row, a duplicate id or no goals.
    """
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    reader.fieldnames = header
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise GoalsFileError(
            f"{source}:1: header lacks column(s) {', '.join(missing)} (need id,x_m,y_m)"
        )
    points: list[GoalPoint] = []
    seen: dict[str, int] = {}
    for record in _records(reader, source):
        line = reader.line_num
        if None in record or any(record.get(c) is None for c in COLUMNS):
            raise GoalsFileError(f"{source}:{line}: row does not have the header's columns")
        goal_id = (record["id"] or "").strip()
        if not goal_id:
            raise GoalsFileError(f"{source}:{line}: goal id is empty")
        if goal_id in seen:
            raise GoalsFileError(
                f"{source}:{line}: duplicate goal id {goal_id!r} (first on line {seen[goal_id]})"
            )
        seen[goal_id] = line
        x = _coordinate(source, line, "x_m", record["x_m"])
        y = _coordinate(source, line, "y_m", record["y_m"])
        points.append(GoalPoint(goal_id, x, y, line))
    if not points:
        raise GoalsFileError(f"{source}: no goals (need a header id,x_m,y_m and at least one row)")
    return points


def _records(reader: csv.DictReader[str], source: str) -> Iterator[dict[str | Any, Any]]:
    """The reader's rows; a row the csv module cannot split (a NUL byte) names its line."""
    try:
        yield from reader
    except csv.Error as exc:
        raise GoalsFileError(f"{source}:{reader.line_num}: {exc}") from None


def read_goals_csv(path: str | Path) -> list[GoalPoint]:
    """Read a goals CSV file; see :func:`parse_goals_csv`."""
    p = Path(path)
    return parse_goals_csv(read_text(p, "goals file", GoalsFileError, "utf-8-sig"), str(p))


def nearest_free_cell(free: BoolGrid, cell: tuple[int, int]) -> tuple[int, int]:
    """The free cell whose centre is nearest to ``cell``'s (ties: smallest ``(y, x)``).

    Args:
        free: ``(H, W)`` bool ``free[y, x]`` with at least one free cell.
        cell: ``(x, y)`` cell, on or off the map.

    Returns:
        ``(x, y)`` of the nearest free cell (``cell`` itself when it is free).
    """
    ys, xs = np.nonzero(free)  # row-major: the first minimum has the smallest (y, x)
    d2 = (xs - cell[0]) ** 2 + (ys - cell[1]) ** 2
    i = int(np.argmin(d2))
    return int(xs[i]), int(ys[i])


def place_goals(
    points: list[GoalPoint],
    free: BoolGrid,
    cell_size_m: float,
    origin_m: tuple[float, float],
    source: str = "<goals>",
) -> tuple[tuple[Goal, ...], tuple[GoalSnap, ...]]:
    """Put metric goals on a grid, snapping goals in blocked cells to the nearest free cell.

    Args:
        points: The goals, metres in the map frame.
        free: ``(H, W)`` bool ``free[y, x]`` with at least one free cell.
        cell_size_m: Side of one cell, metres.
        origin_m: ``(x, y)`` metres of the south-west corner of cell ``(0, 0)``.
        source: Name used in error messages.

    Returns:
        ``(goals, snaps)``: the goals in input order and a record of every goal that was moved.

    Raises:
        GoalsFileError: when a goal lies off the map.
    """
    height, width = free.shape
    goals: list[Goal] = []
    snaps: list[GoalSnap] = []
    for pt in points:
        cx = math.floor((pt.x_m - origin_m[0]) / cell_size_m)
        cy = math.floor((pt.y_m - origin_m[1]) / cell_size_m)
        if not (0 <= cx < width and 0 <= cy < height):
            where = f"{source}:{pt.line}" if pt.line else source
            x_max = origin_m[0] + width * cell_size_m
            y_max = origin_m[1] + height * cell_size_m
            raise GoalsFileError(
                f"{where}: goal {pt.id!r} at ({pt.x_m:g}, {pt.y_m:g}) m is off the map "
                f"(x {origin_m[0]:g}..{x_max:g} m, y {origin_m[1]:g}..{y_max:g} m)"
            )
        cell = (cx, cy)
        if not free[cy, cx]:
            target = nearest_free_cell(free, cell)
            dist = math.hypot(target[0] - cx, target[1] - cy) * cell_size_m
            snaps.append(GoalSnap(pt.id, (pt.x_m, pt.y_m), cell, target, dist))
            cell = target
        goals.append(Goal(pt.id, cell))
    return tuple(goals), tuple(snaps)
