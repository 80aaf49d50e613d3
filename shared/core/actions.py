"""The worker's seven actions and the paper's slip (action realisation) matrix."""

from __future__ import annotations

from enum import IntEnum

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

    @property
    def wire_name(self) -> str:
        """Lower-case name used on the wire (``"turn_ccw"``)."""
        return self.name.lower()

    @classmethod
    def from_wire(cls, name: str) -> Action:
        """Parse a wire name such as ``"up"`` or ``"turn_cw"``."""
        try:
            return cls[name.upper()]
        except KeyError:
            raise ValueError(f"unknown action {name!r}") from None


N_ACTIONS = 7
MOVES: tuple[Action, ...] = (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT)
MOVE_DELTAS: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
"""``(dx, dy)`` of ``up, down, left, right``."""
TURN_DELTAS: dict[Action, int] = {Action.TURN_CW: -1, Action.TURN_CCW: 1}


def slip_matrix(eps: float = 0.1) -> npt.NDArray[np.float64]:
    """The paper's 7x7 action-realisation matrix.

    ``T[i, j]`` is the probability that intended action ``i`` is realised as action ``j``.
    Moves slip laterally with probability ``eps`` each side; turns fail (become ``stay``) with
    probability ``eps``; ``stay`` always succeeds.

    Args:
        eps: Slip probability, ``0 <= eps <= 0.5``.

    Returns:
        ``(7, 7)`` float64, rows summing to 1.

    >>> slip_matrix(0.1)[0].round(2).tolist()
    [0.8, 0.0, 0.1, 0.1, 0.0, 0.0, 0.0]
    """
    if not 0.0 <= eps <= 0.5:
        raise ValueError(f"slip eps must be in [0, 0.5], got {eps}")
    t = np.zeros((N_ACTIONS, N_ACTIONS))
    u, d, lf, r, cw, ccw, st = range(N_ACTIONS)
    for move, laterals in ((u, (lf, r)), (d, (lf, r)), (lf, (u, d)), (r, (u, d))):
        t[move, move] = 1.0 - 2.0 * eps
        for lat in laterals:
            t[move, lat] = eps
    for turn in (cw, ccw):
        t[turn, turn] = 1.0 - eps
        t[turn, st] = eps
    t[st, st] = 1.0
    return t
