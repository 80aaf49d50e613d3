"""Write the paper's scenario: ``layout.json`` and ``trajectory.csv`` in this folder.

The paper's figures are missing, so the 20x20 layout and the walk are designed here to follow
its narrative (Section 4): start at (5, 5) facing south, walk east, head for the southern goal
G3, turn away towards the eastern goal G2, pass (16, 7) facing north-east and finally turn into
a dead end. The walk is written as the action script below; each row of the CSV is one state,
``t_s = step - 1``, poses at cell centres.

Run from the repository root: ``python examples/paper/make_scenario.py``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from shared.core.layout import Goal, Layout
from shared.layout_file import ModelSection, save_layout

HERE = Path(__file__).resolve().parent


def _rect(x0: int, x1: int, y0: int, y1: int) -> set[tuple[int, int]]:
    return {(x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)}


def paper_layout() -> Layout:
    """The 20x20 floor: corridors and rooms between racks, goals north, east and south."""
    free = set()
    free |= _rect(5, 9, 5, 5)  # start aisle, (5, 5) at its dead west end
    free |= _rect(9, 11, 6, 8)  # crossing north of the junction (9, 5)
    free |= {(9, 4), (10, 4), (10, 3), (11, 3), (11, 2), (12, 2)}  # stepped aisle to G3
    free |= _rect(13, 16, 1, 4) | _rect(13, 16, 6, 7) | _rect(17, 17, 4, 7)  # split room
    free |= _rect(10, 10, 9, 17)  # aisle to G1
    free |= {(12, 8), (12, 9), (12, 10), (12, 11)}  # west approach to G2
    free |= _rect(16, 16, 8, 11) | _rect(13, 15, 11, 11)  # east approach to G2
    free |= {(12, 12), (12, 13)} | _rect(13, 19, 13, 13)  # spur to G2
    free |= _rect(17, 19, 11, 11)  # dead end
    grid = np.zeros((20, 20), dtype=bool)
    for x, y in free:
        grid[y, x] = True
    goals = (Goal("G1", (10, 17)), Goal("G2", (19, 13)), Goal("G3", (12, 2)))
    return Layout(name="paper-20x20", free=grid, goals=goals)


# One action per simulation step, in the paper's order of events.
SCRIPT = (
    "turn_ccw turn_ccw right right right "  # 1-5: face east, walk to (8, 5)
    "right "  # 6: into the junction, consistent with every goal
    "down right down right down right "  # 7-12: the stepped aisle to G3 (only H3)
    "right "  # 13: leave G3 towards the east (inconsistent with H3)
    "up up right right right turn_ccw right up up left up "  # 14-24: towards G2, to (16, 7)
    "up up up up turn_ccw turn_cw turn_cw "  # 25-31: north, then turn to the dead end
    "right right right stay stay"  # 32-36: into the dead end, stop there
).split()

MOVES = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}


def states(start: tuple[int, int, int] = (5, 5, 6)) -> list[tuple[int, int, int]]:
    """The walked states ``(x, y, k)``: state 1 is ``start``, one more per action."""
    out = [start]
    for action in SCRIPT:
        x, y, k = out[-1]
        if action in MOVES:
            dx, dy = MOVES[action]
            x, y = x + dx, y + dy
        elif action == "turn_ccw":
            k = (k + 1) % 8
        elif action == "turn_cw":
            k = (k - 1) % 8
        out.append((x, y, k))
    return out


def main() -> None:
    layout = paper_layout()
    save_layout(layout, HERE / "layout.json", ModelSection(profile="paper"))
    with (HERE / "trajectory.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t_s", "x_m", "y_m", "heading_rad"])
        for i, (x, y, k) in enumerate(states()):
            assert layout.is_free(x, y), (i + 1, x, y)
            writer.writerow(
                [f"{i:.1f}", f"{x + 0.5:.2f}", f"{y + 0.5:.2f}", f"{k * math.pi / 4:.6f}"]
            )


if __name__ == "__main__":
    main()
