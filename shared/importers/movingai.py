"""Moving AI grid maps (``.map``): ``type``, ``height``, ``width`` and ``map`` lines, then the rows.

The first map row is the northern-most one. ``.``, ``G`` and ``S`` are free; ``@``, ``O``, ``T``
and ``W`` are blocked. One character is one cell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.core.layout import BoolGrid
from shared.importers.text import read_text

FREE_CHARS = frozenset(".GS")
BLOCKED_CHARS = frozenset("@OTW")


class MovingAiMapError(ValueError):
    """A ``.map`` file could not be read; the message names the file, line and problem."""


def _header(lines: list[str], source: str) -> tuple[int, int]:
    fields: dict[str, str] = {}
    for line_no, line in enumerate(lines[:4], start=1):
        key, _, value = line.strip().partition(" ")
        expected = ("type", "height", "width", "map")[line_no - 1]
        if key != expected:
            raise MovingAiMapError(
                f"{source}:{line_no}: expected a {expected!r} header line, got {line.strip()!r}"
            )
        fields[key] = value.strip()
    if len(lines) < 4:
        raise MovingAiMapError(
            f"{source}:{len(lines) + 1}: header is incomplete (need type, height, width, map)"
        )
    sizes = []
    for line_no, key in ((2, "height"), (3, "width")):
        try:
            size = int(fields[key])
        except ValueError:
            size = 0
        if size < 1:
            raise MovingAiMapError(
                f"{source}:{line_no}: {key} must be a positive integer, got {fields[key]!r}"
            )
        sizes.append(size)
    return sizes[0], sizes[1]


def parse_movingai_map(text: str, source: str = "<map>") -> BoolGrid:
    """Parse the text of a Moving AI ``.map`` file.

    Args:
        text: The whole file.
        source: Name used in error messages.

    Returns:
        ``(H, W)`` bool ``free[y, x]``, ``y = 0`` the southern-most row (the file's last row).

    Raises:
        MovingAiMapError: on a bad header, a wrong row count or width, or an unknown character.
    """
    lines = text.splitlines()
    height, width = _header(lines, source)
    rows = lines[4:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != height:
        raise MovingAiMapError(f"{source}: header says height {height} but {len(rows)} rows follow")
    free = np.zeros((height, width), dtype=bool)
    for r, row in enumerate(rows):
        line_no = r + 5
        if len(row) != width:
            raise MovingAiMapError(
                f"{source}:{line_no}: row has {len(row)} characters, header says width {width}"
            )
        for col, ch in enumerate(row):
            if ch in FREE_CHARS:
                free[r, col] = True
            elif ch not in BLOCKED_CHARS:
                raise MovingAiMapError(
                    f"{source}:{line_no}: column {col + 1}: unknown map character {ch!r}"
                )
    return free[::-1].copy()


def read_movingai_map(path: str | Path) -> BoolGrid:
    """Read a Moving AI ``.map`` file.

    Args:
        path: The file.

    Returns:
        ``(H, W)`` bool ``free[y, x]``, ``y = 0`` the southern-most row.

    Raises:
        MovingAiMapError: when the file cannot be read or parsed.
    """
    p = Path(path)
    return parse_movingai_map(read_text(p, "map file", MovingAiMapError), str(p))
