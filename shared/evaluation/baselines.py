"""Baselines evaluated on the engine's own steps.

* **Cost-based goal recognition** (Masters & Sardina 2017, single-observation form):
  ``P(g | o) ∝ sigmoid(-beta (d(o, g) - d(s, g)))`` with ``s`` the walk's first cell, ``o`` the
  current cell and ``d`` a shortest-path distance in **cells** on the layout's grid: ``grid4``
  (4-connected, the moves the engine uses) or ``octile`` (8-connected, diagonals ``sqrt 2``).
  Its top-1 ranking does not depend on ``beta``.
* **Forward filtering**: the engine's HMM (same observations, same ``phi``, same emission rows,
  same transitions, same start) with the normalised forward algorithm
  ``alpha_t ∝ (alpha_{t-1} T) * B'_t`` instead of the Viterbi maximum: the core's own belief
  update (:func:`shared.core.intent.update_belief`) under ``inference = "forward"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from shared.core.intent import BeliefModel, hold_belief, initial_belief, update_belief
from shared.core.layout import Layout
from shared.core.params import HmmParams
from shared.core.planning import distance_fields

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
DEFAULT_BETA = 0.1


def cost_based_probabilities(
    dist: npt.ArrayLike, start: int, cells: Sequence[int], beta: float = DEFAULT_BETA
) -> FloatArray:
    """Goal probabilities of the cost-based recogniser at each observed cell.

    Args:
        dist: ``(G, C)`` int steps from every free cell to every goal, ``-1`` unreachable.
        start: Cell index of the walk's start ``s``.
        cells: ``(T,)`` cell index of the observation ``o`` at each step.
        beta: Rationality ``beta`` per cell.

    Returns:
        ``(T, G)`` probabilities, rows summing to 1; an unreachable goal gets 0 (uniform when no
        goal is reachable).
    """
    d = np.asarray(dist, dtype=np.float64)
    idx = np.asarray(cells, dtype=np.int64)
    if idx.size == 0:
        return np.zeros((0, d.shape[0]))
    d_obs = d[:, idx].T  # (T, G)
    d_start = d[:, start][None, :]
    ok = (d_obs >= 0) & (d_start >= 0)
    x = np.where(ok, -beta * (d_obs - d_start), 0.0)
    score = np.where(ok, 1.0 / (1.0 + np.exp(-x)), 0.0)
    total = score.sum(axis=1, keepdims=True)
    out: FloatArray = np.where(total > 0, score / np.where(total > 0, total, 1.0), 1.0 / d.shape[0])
    return out


def forward_filter(
    observations: npt.ArrayLike,
    hmm: HmmParams | None = None,
    holds: Sequence[bool] | None = None,
) -> FloatArray:
    """Normalised forward probabilities of the desire HMM over a walk's observations.

    Args:
        observations: ``(T, N)`` observation vectors ``O`` of each step (the engine's).
        hmm: HMM constants (default: the paper's).
        holds: ``(T,)`` steps that are not evidence (the engine's ``stay`` actions under
            ``HmmParams.stay_holds_belief``): ``alpha`` and the ``phi`` window are kept.

    Returns:
        ``(T, N+2)`` filtered probabilities ``alpha_t``, each row summing to 1.
    """
    obs = np.asarray(observations, dtype=np.float64)
    n_steps, n_goals = obs.shape
    model = BeliefModel(n_goals, replace(hmm or HmmParams(), inference="forward"))
    belief = initial_belief(n_goals)
    out = np.zeros((n_steps, n_goals + 2))
    for i, o in enumerate(obs):
        held = holds is not None and holds[i]
        step = hold_belief(model, belief, o) if held else update_belief(model, belief, o)
        belief = step.belief
        out[i] = belief.delta
    return out


def goal_distance_fields(layout: Layout, metric: str = "grid4") -> FloatArray:
    """``(G, C)`` distance in cells from every free cell to every goal; ``-1`` if unreachable.

    Args:
        layout: The layout.
        metric: ``"grid4"`` (4-connected steps: the engine's moves) or ``"octile"``
            (8-connected, diagonals ``sqrt(2)``, no corner cutting).
    """
    if metric not in ("grid4", "octile"):
        raise ValueError(f"metric must be 'octile' or 'grid4', got {metric!r}")
    return np.asarray(distance_fields(layout, 4 if metric == "grid4" else 8), dtype=np.float64)
