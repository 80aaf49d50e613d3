"""Trajectory CSV files: header ``t_s,x_m,y_m,heading_rad`` and an optional ``worker`` column."""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared.core.motion import Pose

REQUIRED = ("t_s", "x_m", "y_m")
DEFAULT_WORKER = "worker"


class TrajectoryFileError(ValueError):
    """A trajectory file could not be read; the message names the file, line and problem."""


@dataclass(frozen=True)
class TrajectoryRow:
    """One pose sample with where it came from.

    Attributes:
        line: 1-based line number in the file (the header is line 1).
        worker: Worker id (``"worker"`` when the file has no ``worker`` column).
        pose: The sample.
    """

    line: int
    worker: str
    pose: Pose


def _number(
    source: str, line: int, column: str, text: str | None, allow_empty: bool
) -> float | None:
    value = (text or "").strip()
    if value == "":
        if allow_empty:
            return None
        raise TrajectoryFileError(f"{source}:{line}: column {column!r} is empty")
    try:
        number = float(value)
    except ValueError:
        raise TrajectoryFileError(
            f"{source}:{line}: column {column!r} is not a number: {value!r}"
        ) from None
    if not math.isfinite(number):
        raise TrajectoryFileError(f"{source}:{line}: column {column!r} is not finite: {value!r}")
    return number


def iter_trajectory(path: str | Path) -> Iterator[TrajectoryRow]:
    """Read rows lazily; raises :class:`TrajectoryFileError` at the first bad line."""
    p = Path(path)
    source = str(p)
    try:
        handle = p.open(newline="", encoding="utf-8", errors="surrogateescape")
    except OSError as exc:
        raise TrajectoryFileError(
            f"{source}: cannot read trajectory file: {exc.strerror or exc}"
        ) from None
    with handle:
        reader = csv.DictReader(_utf8_lines(source, handle))
        try:
            fieldnames = reader.fieldnames
        except csv.Error as exc:
            raise TrajectoryFileError(f"{source}:1: not CSV: {exc}") from None
        header = [h.strip() for h in (fieldnames or [])]
        reader.fieldnames = header
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise TrajectoryFileError(
                f"{source}:1: header lacks column(s) {', '.join(missing)} "
                f"(need t_s,x_m,y_m[,heading_rad][,worker])"
            )
        has_worker = "worker" in header
        for record in _records(source, reader):
            line = reader.line_num
            if None in record:
                raise TrajectoryFileError(f"{source}:{line}: more fields than the header has")
            t = _number(source, line, "t_s", record.get("t_s"), False)
            x = _number(source, line, "x_m", record.get("x_m"), False)
            y = _number(source, line, "y_m", record.get("y_m"), False)
            h = _number(source, line, "heading_rad", record.get("heading_rad"), True)
            worker = (record.get("worker") or "").strip() if has_worker else DEFAULT_WORKER
            if not worker:
                raise TrajectoryFileError(f"{source}:{line}: column 'worker' is empty")
            assert t is not None and x is not None and y is not None
            yield TrajectoryRow(line=line, worker=worker, pose=Pose(t, x, y, h))


def _utf8_lines(source: str, handle: Iterator[str]) -> Iterator[str]:
    """The lines of a file opened with ``errors="surrogateescape"``; raises
    :class:`TrajectoryFileError` naming the first line that is not UTF-8, or the last line
    when it has no line break (a file cut short)."""
    for number, line in enumerate(handle, 1):
        if _UNDECODABLE.search(line):
            raise TrajectoryFileError(f"{source}:{number}: not UTF-8 text")
        if not line.endswith("\n"):
            raise TrajectoryFileError(
                f"{source}:{number}: the last line has no line break (a truncated file?)"
            )
        yield line


_UNDECODABLE = re.compile("[\udc80-\udcff]")
"""What ``surrogateescape`` turns bytes that are not UTF-8 into."""


def _records(source: str, reader: csv.DictReader[str]) -> Iterator[dict[str | Any, str | Any]]:
    """The reader's records; a line the csv module refuses (a field over its size limit) is a
    :class:`TrajectoryFileError` naming the line."""
    rows = iter(reader)
    while True:
        try:
            record = next(rows)
        except StopIteration:
            return
        except csv.Error as exc:
            raise TrajectoryFileError(f"{source}:{reader.line_num}: not CSV: {exc}") from None
        yield record


def read_trajectory(path: str | Path) -> list[TrajectoryRow]:
    """Read every row of a trajectory file."""
    return list(iter_trajectory(path))


def has_worker_column(path: str | Path) -> bool:
    """True when the file's header names a ``worker`` column."""
    with Path(path).open(newline="", encoding="utf-8", errors="surrogateescape") as handle:
        header = next(csv.reader(handle), [])
    return "worker" in (h.strip() for h in header)
