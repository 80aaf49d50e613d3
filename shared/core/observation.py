"""Observations of one action: the paper's normalised value gain and behaviour consistency."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action
from shared.core.layout import N_HEADINGS

FloatArray = npt.NDArray[np.float64]
REL_TOL = 1e-9


@dataclass(frozen=True)
class Observation:
    """What one action tells about each goal hypothesis.

    Attributes:
        o: ``(G,)`` float in ``[0, 1]``, the normalised expected value gain (eq. 9).
        consistent: ``(G,)`` bool, the action's gain is at least that of ``stay`` (Def. 1).
    """

    o: FloatArray
    consistent: npt.NDArray[np.bool_]


def observe(q_state: FloatArray, reachable: npt.NDArray[np.bool_], action: Action) -> Observation:
    """Observation vector of ``action`` taken in one state.

    ``O_g = (Q[a] - Q[worst]) / (Q[best] - Q[worst])``. Degenerate cases:

    * goal unreachable from the cell: ``O_g = 0`` and inconsistent (no action leads there);
    * all gains equal (within a relative ``1e-9``): ``O_g = 1`` and consistent (no action
      contradicts the hypothesis);
    * standing on the goal: no special case; ``stay`` and turns keep the worker on the goal
      (gain ``pi``) so they score 1, and moves that leave it score lower.

    Args:
        q_state: ``(G, A)`` expected value gains of the state the action was taken from.
        reachable: ``(G,)`` bool, goal reachable from the state's cell.
        action: The action taken.
    """
    q = np.asarray(q_state, dtype=np.float64)
    best = q.max(axis=1)
    worst = q.min(axis=1)
    qa = q[:, int(action)]
    tol = REL_TOL * np.maximum(1.0, np.abs(q).max(axis=1))
    spread = best - worst
    flat = spread <= tol
    o = np.where(flat, 1.0, (qa - worst) / np.where(flat, 1.0, spread))
    o = np.clip(o, 0.0, 1.0)
    consistent = qa >= q[:, int(Action.STAY)] - tol
    o = np.where(reachable, o, 0.0)
    consistent &= reachable
    return Observation(o=o, consistent=consistent)


def observe_state(
    q: FloatArray, reachable: npt.NDArray[np.bool_], state: int, action: Action
) -> Observation:
    """:func:`observe` for state index ``state`` of full tables ``q`` ``(G, S, A)`` and
    ``reachable`` ``(G, C)``."""
    return observe(q[:, state, :], reachable[:, state // N_HEADINGS], action)


def optimal_actions(q: FloatArray) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Optimal and worst intended action per hypothesis and state.

    Args:
        q: ``(G, S, A)`` expected value gains.

    Returns:
        ``(best, worst)``, each ``(G, S)`` int action indices (first in action order on ties).
    """
    return np.argmax(q, axis=2), np.argmin(q, axis=2)
