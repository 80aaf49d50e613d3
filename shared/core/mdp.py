"""The action-validation MDP: rewards, transitions and value iteration, all goals at once.

States are ``s = 8 c + k`` over free cells ``c`` and heading indices ``k``. Under hypothesis
``g`` the goal's states are terminal: entering them (by any action, turns and ``stay``
included) earns ``goal_reward`` and nothing follows (``V = 0``). Every other entered state
``s'`` earns ``-(eps_r + |theta_g(s') - theta_k(s')|)``.

Transitions are a successor table ``next_state[S, A]`` (the state each *realised* action leads
to; a move into a rack or off the map realises as ``stay``) combined with the ``(A, A)`` slip
matrix, so a Bellman backup is one gather and one small matrix product:

    Q[g, s, a] = sum_b T[a, b] (R[g, next[s, b]] + gamma V[g, next[s, b]]) - c[a]

``A = 7`` in the paper's model, where the action cost ``c`` is zero. With
``ModelParams.connectivity = 8`` there are four diagonal moves besides (``A = 11``) and
``c[a] = (sqrt 2 - 1) eps_r`` for them (``shared.core.actions.action_costs``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.actions import MOVE_DELTAS, Action, n_actions
from shared.core.layout import (
    N_HEADINGS,
    IntArray,
    Layout,
    diagonal_neighbour_table,
    neighbour_table,
)
from shared.core.params import ModelParams
from shared.core.planning import average_orientation, distance_fields, summarise_paths
from shared.core.visibility import angle_diff, heading_angle

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[str, float], None]


def next_state_table(layout: Layout, connectivity: int) -> IntArray:
    """``(S, A)`` int: the state reached when action ``b`` is *realised* in state ``s``.

    Moves into racks or off the map stay in place (so does a diagonal move that would cut a
    rack's corner); turns change ``k`` by -1 (cw) / +1 (ccw). ``A = 7`` for connectivity 4
    (the paper), 11 for 8 (diagonal moves at indices 7-10).
    """
    nbr = neighbour_table(layout)
    n_cells = layout.n_cells
    c = np.repeat(np.arange(n_cells), N_HEADINGS)
    k = np.tile(np.arange(N_HEADINGS), n_cells)
    s = c * N_HEADINGS + k
    table = np.empty((layout.n_states, n_actions(connectivity)), dtype=np.int64)
    for a in range(len(MOVE_DELTAS)):
        target = nbr[c, a]
        table[:, a] = np.where(target >= 0, target * N_HEADINGS + k, s)
    if connectivity == 8:
        diag = diagonal_neighbour_table(layout)
        for j in range(diag.shape[1]):
            target = diag[c, j]
            table[:, int(Action.UP_RIGHT) + j] = np.where(target >= 0, target * N_HEADINGS + k, s)
    table[:, Action.TURN_CW] = c * N_HEADINGS + (k - 1) % N_HEADINGS
    table[:, Action.TURN_CCW] = c * N_HEADINGS + (k + 1) % N_HEADINGS
    table[:, Action.STAY] = s
    return table


def goal_state_mask(layout: Layout) -> npt.NDArray[np.bool_]:
    """``(G, S)`` bool: the terminal states of each hypothesis (its goal cell, all headings)."""
    mask = np.zeros((len(layout.goals), layout.n_states), dtype=bool)
    for g, c in enumerate(layout.goal_cells):
        mask[g, c * N_HEADINGS : (c + 1) * N_HEADINGS] = True
    return mask


def goal_orientations(layout: Layout, params: ModelParams) -> FloatArray:
    """``(G, S)`` float: average orientation of the visible vision-biased path (eq. 2), rad."""
    states = np.arange(layout.n_states)
    out = np.empty((len(layout.goals), layout.n_states))
    for g in range(len(layout.goals)):
        out[g] = average_orientation(summarise_paths(layout, params, g, states), states)
    return out


def rewards(layout: Layout, params: ModelParams, theta_goal: FloatArray) -> FloatArray:
    """``(G, S)`` float: reward for *entering* each state under each hypothesis (eq. 5)."""
    k = np.tile(np.arange(N_HEADINGS), layout.n_cells)
    r = -(params.eps_r + angle_diff(theta_goal, heading_angle(k)[None, :]))
    r[goal_state_mask(layout)] = params.goal_reward
    return r


@dataclass(frozen=True)
class ValueResult:
    """Converged values.

    Attributes:
        v: ``(G, S)`` float, state values (0 on terminal states).
        iterations: Sweeps until the summed absolute change fell below ``eta``.
        residual: The last summed absolute change.
    """

    v: FloatArray
    iterations: int
    residual: float


def q_values(
    next_state: IntArray,
    slip: FloatArray,
    r: FloatArray,
    v: FloatArray,
    gamma: float,
    action_cost: FloatArray | None = None,
) -> FloatArray:
    """``(G, S, A)`` expected value gain ``E[V | a]`` of each intended action (eq. 6's argument).

    Computed one hypothesis at a time, so the only ``(G, S, A)`` array is the result.
    ``action_cost`` ``(A,)`` (default zero) is subtracted from each intended action's gain.
    """
    q = np.empty((r.shape[0], r.shape[1], slip.shape[0]))
    for g in range(r.shape[0]):
        w = r[g] + gamma * v[g]  # (S,): value of entering each state
        np.matmul(w[next_state], slip.T, out=q[g])
        if action_cost is not None:
            q[g] -= action_cost
    return q


Sweep = Callable[
    [FloatArray, FloatArray, npt.NDArray[np.bool_], IntArray, FloatArray, float, FloatArray],
    tuple[FloatArray, float],
]
"""One synchronous Bellman backup: ``(r, v, held, next_state, slip, gamma, action_cost) ->
(v_new, sum |v_new - v|)``, with held states keeping their value."""


def bellman_sweep(
    r: FloatArray,
    v: FloatArray,
    held: npt.NDArray[np.bool_],
    next_state: IntArray,
    slip: FloatArray,
    gamma: float,
    action_cost: FloatArray,
) -> tuple[FloatArray, float]:
    """One backup of eq. (6) for all hypotheses: a gather and an ``(A, A)`` product."""
    w = r + gamma * v
    q = w[:, next_state] @ slip.T
    if action_cost.any():
        q -= action_cost
    v_new = np.asarray(q.max(axis=2))
    v_new[held] = v[held]
    return v_new, float(np.abs(v_new - v).sum())


def value_iteration(
    next_state: IntArray,
    slip: FloatArray,
    r: FloatArray,
    terminal: npt.NDArray[np.bool_],
    params: ModelParams,
    progress: Progress | None = None,
    unreachable: npt.NDArray[np.bool_] | None = None,
    sweep: Sweep = bellman_sweep,
    action_cost: FloatArray | None = None,
) -> ValueResult:
    """Bellman iteration (eq. 6) for all hypotheses until ``sum |V_j - V_{j-1}| < eta``.

    Args:
        next_state: ``(S, A)`` realised-action successor table.
        slip: ``(A, A)`` realisation matrix.
        r: ``(G, S)`` entry rewards.
        terminal: ``(G, S)`` terminal-state mask (values held at 0).
        unreachable: Optional ``(G, S)`` mask of states that cannot reach the goal; their
            values are set to the closed-form fixed point ``r / (1 - gamma)`` and held (their
            entry rewards are all ``-(eps_r + pi)``, so this is exact).
        sweep: The backup to iterate (e.g. a compiled one); :func:`bellman_sweep` by default.
        action_cost: Optional ``(A,)`` extra cost of each intended action (default zero).
    """
    cost = np.zeros(slip.shape[0]) if action_cost is None else np.asarray(action_cost, float)
    v = np.zeros_like(r)
    held = terminal.copy()
    if unreachable is not None:
        # A component that cannot reach the goal sees no path anywhere, so every entered
        # state costs the same and the fixed point is known in closed form.
        v[unreachable] = r[unreachable] / (1.0 - params.gamma)
        held |= unreachable
    residual = math.inf
    first: float | None = None  # progress: log of the residual falls about linearly
    for it in range(1, params.max_iterations + 1):
        v, residual = sweep(r, v, held, next_state, slip, params.gamma, cost)
        if progress is not None and residual > 0:
            first = residual if first is None else first
            done = math.log(first / residual) / max(math.log(first / params.eta), 1e-12)
            progress("value iteration", min(1.0, max(0.0, done)))
        if residual < params.eta:
            return ValueResult(v=v, iterations=it, residual=residual)
    raise ValueError(
        f"value iteration did not converge in {params.max_iterations} sweeps "
        f"(residual {residual:.3g} >= eta {params.eta})"
    )


Solver = Callable[..., "ValueResult"]
"""A value-iteration implementation: ``(next_state, slip, r, terminal, params, progress,
unreachable, action_cost=...) -> ValueResult``."""


def reachable_cells(layout: Layout) -> npt.NDArray[np.bool_]:
    """``(G, C)`` bool: a path exists from cell ``c`` to goal ``g`` (the same for both
    connectivities: a diagonal move needs both cells beside it free)."""
    return distance_fields(layout, 4) >= 0


def unreachable_states(layout: Layout) -> npt.NDArray[np.bool_]:
    """``(G, S)`` bool: states whose cell cannot reach the goal."""
    return np.repeat(~reachable_cells(layout), N_HEADINGS, axis=1)
