"""The worker's actions and the paper's slip (action realisation) matrix.

The paper's model has seven actions: four 4-connected moves, two 45-degree turns and ``stay``.
The extension ``ModelParams.connectivity = 8`` adds the four diagonal moves after them
(indices 7-10), so the paper's indices never change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum
from functools import cache
from types import MappingProxyType

import numpy as np
import numpy.typing as npt


class Action(IntEnum):
    """Actions in the paper's order: ``(^, v, <, >, R, L, S)``."""

    UP = 0  # +y
    DOWN = 1  # -y
    LEFT = 2  # -x
    RIGHT = 3  # +x
    TURN_CW = 4  # k - 1 (mod 8)
    TURN_CCW = 5  # k + 1 (mod 8)
    STAY = 6
    UP_RIGHT = 7  # +x, +y (connectivity 8 only)
    UP_LEFT = 8  # -x, +y
    DOWN_RIGHT = 9  # +x, -y
    DOWN_LEFT = 10  # -x, -y

    @property
    def wire_name(self) -> str:
        """Lower-case name used on the wire (``"turn_ccw"``)."""
        return self.name.lower()


N_ACTIONS = 7
"""Actions of the paper's (4-connected) model."""
N_ACTIONS_8 = 11
"""Actions of the 8-connected model (the paper's seven plus four diagonal moves)."""
CONNECTIVITIES = (4, 8)
"""The move connectivities (4: the paper's moves; 8: also the diagonals)."""
MOVES: tuple[Action, ...] = (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT)
MOVE_DELTAS: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
"""``(dx, dy)`` of ``up, down, left, right``."""
DIAGONAL_MOVES: tuple[Action, ...] = (
    Action.UP_RIGHT,
    Action.UP_LEFT,
    Action.DOWN_RIGHT,
    Action.DOWN_LEFT,
)
DIAGONAL_DELTAS: tuple[tuple[int, int], ...] = ((1, 1), (-1, 1), (1, -1), (-1, -1))
"""``(dx, dy)`` of ``up_right, up_left, down_right, down_left``."""
DIAGONAL_PARTS: tuple[tuple[Action, Action], ...] = (
    (Action.UP, Action.RIGHT),
    (Action.UP, Action.LEFT),
    (Action.DOWN, Action.RIGHT),
    (Action.DOWN, Action.LEFT),
)
"""The two 4-connected moves each diagonal move is made of (and slips to)."""


def n_actions(connectivity: int) -> int:
    """Number of actions of the model with this move connectivity (4: 7, 8: 11)."""
    if connectivity not in CONNECTIVITIES:
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    return N_ACTIONS if connectivity == 4 else N_ACTIONS_8


@cache
def move_deltas(connectivity: int) -> tuple[tuple[Action, tuple[int, int]], ...]:
    """``(action, (dx, dy))`` of every move of the model, 4-connected moves first (built once
    per connectivity: the pose-to-action step asks on every cell change)."""
    moves = tuple(zip(MOVES, MOVE_DELTAS, strict=True))
    if n_actions(connectivity) == N_ACTIONS:
        return moves
    return moves + tuple(zip(DIAGONAL_MOVES, DIAGONAL_DELTAS, strict=True))


@cache
def move_delta_map(connectivity: int) -> Mapping[Action, tuple[int, int]]:
    """:func:`move_deltas` as a read-only ``action -> (dx, dy)`` mapping."""
    return MappingProxyType(dict(move_deltas(connectivity)))


def action_costs(connectivity: int, eps_r: float) -> npt.NDArray[np.float64]:
    """``(A,)`` extra cost of each *intended* action on top of the entry reward.

    Zero for the paper's model. With connectivity 8 a diagonal move covers ``sqrt 2`` cells,
    so it costs ``(sqrt 2 - 1) eps_r`` more than the per-step base cost ``eps_r`` (the entry
    reward charges every action ``eps_r`` once); the costs are those of the intended action.
    """
    cost = np.zeros(n_actions(connectivity))
    if connectivity == 8:
        cost[list(DIAGONAL_MOVES)] = (math.sqrt(2.0) - 1.0) * eps_r
    return cost


def slip_matrix(eps: float, connectivity: int) -> npt.NDArray[np.float64]:
    """The paper's 7x7 action-realisation matrix (11x11 with diagonal moves).

    ``T[i, j]`` is the probability that intended action ``i`` is realised as action ``j``.
    Moves slip laterally with probability ``eps`` each side; turns fail (become ``stay``) with
    probability ``eps``; ``stay`` always succeeds. A diagonal move (connectivity 8) slips to
    each of its two 4-connected parts with probability ``eps`` (``up_right`` to ``up`` or
    ``right``).

    Args:
        eps: Slip probability, ``0 <= eps <= 0.5``.
        connectivity: 4 (the paper) or 8.

    Returns:
        ``(A, A)`` float64, rows summing to 1, ``A = n_actions(connectivity)``.

    >>> slip_matrix(0.1, 4)[0].round(2).tolist()
    [0.8, 0.0, 0.1, 0.1, 0.0, 0.0, 0.0]
    """
    if not 0.0 <= eps <= 0.5:
        raise ValueError(f"slip eps must be in [0, 0.5], got {eps}")
    n = n_actions(connectivity)
    t = np.zeros((n, n))
    u, d, lf, r, cw, ccw, st = range(N_ACTIONS)
    for move, laterals in ((u, (lf, r)), (d, (lf, r)), (lf, (u, d)), (r, (u, d))):
        t[move, move] = 1.0 - 2.0 * eps
        for lat in laterals:
            t[move, lat] = eps
    for turn in (cw, ccw):
        t[turn, turn] = 1.0 - eps
        t[turn, st] = eps
    t[st, st] = 1.0
    if connectivity == 8:
        for diag, parts in zip(DIAGONAL_MOVES, DIAGONAL_PARTS, strict=True):
            t[diag, diag] = 1.0 - 2.0 * eps
            for part in parts:
                t[diag, part] = eps
    return t
