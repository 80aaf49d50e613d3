"""Policy tables: everything the online step needs, built offline for one layout."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.actions import action_costs, n_actions, slip_matrix
from shared.core.layout import Goal, Layout
from shared.core.mdp import (
    Progress,
    Solver,
    goal_orientations,
    goal_state_mask,
    next_state_table,
    q_values,
    reachable_cells,
    rewards,
    unreachable_states,
    value_iteration,
)
from shared.core.params import ModelParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class PolicyTables:
    """Offline results for one layout and one set of model parameters.

    Attributes:
        goal_ids: Goal ids in hypothesis order (``G``).
        q: ``(G, S, A)`` float, expected value gain of each intended action (``A = 7``, or 11
            with ``ModelParams.connectivity = 8``).
        v: ``(G, S)`` float, converged state values (0 on terminal states).
        reachable: ``(G, C)`` bool, the goal can be reached from the cell.
        theta_goal: ``(G, S)`` float, average orientation of the visible path, radians.
        iterations: Value-iteration sweeps.
        params: The model parameters the tables were built with (``A`` follows from their
            ``connectivity``).
        region_box: Optional ``(G, C, 4)`` int bounding box ``(x_lo, x_hi, y_lo, y_hi)`` of each
            cell and its shortest-path region to each goal (what an incremental rebuild needs
            to know which orientations a change can reach); ``None`` when not recorded.
        free: Optional ``(H, W)`` bool grid the tables were built on, and
        goal_cells: Optional ``(G, 2)`` int ``(x, y)`` goal cells: with them ``q`` is
            :func:`gains` of ``v`` and ``theta_goal``, so a policy file stores ``v`` and
            recomputes ``q`` on load (``shared.policy_store``); ``None`` when not recorded.
    """

    goal_ids: tuple[str, ...]
    q: FloatArray
    v: FloatArray
    reachable: npt.NDArray[np.bool_]
    theta_goal: FloatArray
    iterations: int
    params: ModelParams
    region_box: npt.NDArray[np.int16] | None = None
    free: npt.NDArray[np.bool_] | None = None
    goal_cells: npt.NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        want = n_actions(self.params.connectivity)
        if self.q.ndim != 3 or self.q.shape[2] != want:
            raise ValueError(
                f"q has shape {self.q.shape}; connectivity {self.params.connectivity} "
                f"needs {want} actions"
            )

    @property
    def n_states(self) -> int:
        """Number of MDP states ``S``."""
        return int(self.q.shape[1])


def build_policy(
    layout: Layout,
    params: ModelParams,
    progress: Progress | None = None,
    theta_goal: FloatArray | None = None,
    solver: Solver | None = None,
) -> PolicyTables:
    """Solve every hypothesis' MDP for ``layout`` (the paper's offline step).

    Args:
        progress: Optional ``(phase, fraction)`` callback for long builds.
        theta_goal: Optional precomputed ``(G, S)`` average orientations (eq. 2), e.g. from a
            compiled implementation; computed here when omitted.
        solver: Optional replacement for :func:`value_iteration` with the same signature.
    """
    theta = theta_goal
    if theta is None:
        if progress is not None:
            progress("vision-biased paths", 0.0)
        theta = goal_orientations(layout, params)
        if progress is not None:
            progress("vision-biased paths", 1.0)
    r = rewards(layout, params, theta)
    nxt = next_state_table(layout, params.connectivity)
    slip = slip_matrix(params.slip_eps, params.connectivity)
    cost = action_costs(params.connectivity, params.eps_r)
    solve = value_iteration if solver is None else solver
    result = solve(
        nxt,
        slip,
        r,
        goal_state_mask(layout),
        params,
        progress,
        unreachable_states(layout),
        action_cost=cost,
    )
    q = q_values(nxt, slip, r, result.v, params.gamma, cost)
    for arr in (q, result.v, theta):
        arr.setflags(write=False)
    return PolicyTables(
        goal_ids=layout.goal_ids,
        q=q,
        v=result.v,
        reachable=reachable_cells(layout),
        theta_goal=theta,
        iterations=result.iterations,
        params=params,
        free=layout.free,
        goal_cells=goal_cell_array(layout),
    )


def goal_cell_array(layout: Layout) -> npt.NDArray[np.int64]:
    """``(G, 2)`` int ``(x, y)`` of every goal, in hypothesis order."""
    return np.array([g.cell for g in layout.goals], dtype=np.int64).reshape(-1, 2)


def grid_layout(free: npt.NDArray[np.bool_], goal_cells: npt.NDArray[np.int64]) -> Layout:
    """A layout with just the geometry and goals the tables need (names are placeholders)."""
    goals = tuple(Goal(f"g{i}", (int(x), int(y))) for i, (x, y) in enumerate(goal_cells))
    return Layout("tables", np.asarray(free, dtype=bool), goals)


def _gain_inputs(
    free: npt.NDArray[np.bool_],
    goal_cells: npt.NDArray[np.int64],
    params: ModelParams,
    theta_goal: FloatArray,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """``(next_state, slip, r, action_cost)`` of :func:`build_policy` for the grid and goals."""
    layout = grid_layout(free, goal_cells)
    return (
        next_state_table(layout, params.connectivity),
        slip_matrix(params.slip_eps, params.connectivity),
        rewards(layout, params, theta_goal),
        action_costs(params.connectivity, params.eps_r),
    )


def gains_per_goal(
    free: npt.NDArray[np.bool_],
    goal_cells: npt.NDArray[np.int64],
    params: ModelParams,
    v: FloatArray,
    theta_goal: FloatArray,
) -> Iterator[FloatArray]:
    """Each hypothesis' ``(S, A)`` gains of the values ``v`` ``(G, S)``, exactly as
    :func:`build_policy` computes them (entry rewards of ``theta_goal``, then
    :func:`q_values`), one at a time to bound memory."""
    nxt, slip, r, cost = _gain_inputs(free, goal_cells, params, theta_goal)
    for g in range(r.shape[0]):
        yield q_values(nxt, slip, r[g : g + 1], v[g : g + 1], params.gamma, cost)[0]


def gains(
    free: npt.NDArray[np.bool_],
    goal_cells: npt.NDArray[np.int64],
    params: ModelParams,
    v: FloatArray,
    theta_goal: FloatArray,
) -> FloatArray:
    """``(G, S, A)`` float64: the gains of every hypothesis (:func:`gains_per_goal`, at once)."""
    nxt, slip, r, cost = _gain_inputs(free, goal_cells, params, theta_goal)
    return q_values(nxt, slip, r, v, params.gamma, cost)
