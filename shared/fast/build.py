"""The offline build on compiled kernels: same tables as ``shared.core.policy.build_policy``."""

from __future__ import annotations

import math
from dataclasses import replace

import numba
import numpy as np
import numpy.typing as npt

from shared.core.layout import Layout
from shared.core.mdp import Progress, ValueResult
from shared.core.mdp import value_iteration as core_value_iteration
from shared.core.params import ModelParams
from shared.core.planning import (
    PathSummary,
    average_orientation,
    distance_fields,
    move_lengths,
    move_table,
)
from shared.core.policy import PolicyTables, build_policy
from shared.fast import kernels
from shared.fast.sweep import Run, Sweeps

FloatArray = npt.NDArray[np.float64]
_CHUNKS_PER_THREAD = 8
_BATCHES = 50


def path_summaries(
    layout: Layout,
    params: ModelParams,
    todo: npt.NDArray[np.bool_] | None = None,
    progress: Progress | None = None,
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray, npt.NDArray[np.int16]]:
    """Visible part of every state's vision-biased path to every goal.

    Args:
        todo: Optional ``(G, C)`` bool, the (goal, cell) pairs to compute (default: all);
            other entries are left at zero.
        progress: Optional ``(phase, fraction)`` callback; the sources are then processed in
            batches and progress is reported after each.

    Returns:
        ``(count, sum_sin, sum_cos, box)``: the first three ``(G, S)``, ``box`` ``(G, C, 4)``.
    """
    n_goals, n_states, n_cells = len(layout.goals), layout.n_states, layout.n_cells
    count = np.zeros((n_goals, n_states), dtype=np.int64)
    ssin = np.zeros((n_goals, n_states))
    scos = np.zeros((n_goals, n_states))
    box = np.zeros((n_goals, n_cells, 4), dtype=np.int64)
    mask = np.ones((n_goals, n_cells), dtype=bool) if todo is None else np.asarray(todo, bool)
    src = np.nonzero(mask.any(axis=0))[0].astype(np.int64)
    if src.size == 0:
        return count, ssin, scos, box.astype(np.int16)
    reach2 = math.inf
    if params.vision_range_m is not None:
        reach = params.vision_range_m / layout.cell_size_m
        reach2 = reach * reach
    batches = [src] if progress is None else np.array_split(src, min(src.size, _BATCHES))
    conn = params.connectivity
    index = np.ascontiguousarray(layout.cell_index, dtype=np.int64)
    nbr, step = np.ascontiguousarray(move_table(layout, conn)), move_lengths(conn)
    dist = np.ascontiguousarray(distance_fields(layout, conn), dtype=np.float64)
    succ = kernels.successor_moves(dist, nbr, step)  # once, whatever the batches
    cells = np.ascontiguousarray(layout.cells, dtype=np.int64)
    moves, regions = kernels.moves_and_boxes(dist, succ, nbr, cells)
    box[:] = np.where((mask & (dist > 0.0))[:, :, None], regions, 0)
    todo_c = np.ascontiguousarray(mask)
    fov = kernels.view_masks(layout.height, layout.width, params.fov_rad / 2.0, reach2)
    for i, part in enumerate(batches):
        chunks = max(1, min(part.size, numba.get_num_threads() * _CHUNKS_PER_THREAD))
        kernels.summarise_all(
            index, cells, nbr, succ, dist, moves, part, fov, count, ssin, scos, todo_c, chunks
        )
        if progress is not None:
            progress("vision-biased paths", (i + 1) / len(batches))
    return count, ssin, scos, box.astype(np.int16)


def orientations(count: npt.NDArray[np.int64], ssin: FloatArray, scos: FloatArray) -> FloatArray:
    """``(G, S)`` average orientations (eq. 2) from path summaries."""
    states = np.arange(count.shape[1])
    rows = [
        average_orientation(PathSummary(count[g], ssin[g], scos[g]), states)
        for g in range(count.shape[0])
    ]
    return np.stack(rows) if rows else np.zeros((0, count.shape[1]))


def orientation_tables(
    layout: Layout,
    params: ModelParams,
    todo: npt.NDArray[np.bool_] | None = None,
    progress: Progress | None = None,
) -> tuple[FloatArray, npt.NDArray[np.int16]]:
    """``(theta, box)``: the ``(G, S)`` average orientations of :func:`path_summaries` (eq. 2)
    and its ``(G, C, 4)`` region boxes; the summaries themselves (three ``(G, S)`` arrays) are
    freed before this returns, so they are not held through value iteration."""
    count, ssin, scos, box = path_summaries(layout, params, todo, progress)
    return orientations(count, ssin, scos), box


def goal_orientations(layout: Layout, params: ModelParams) -> FloatArray:
    """``(G, S)`` average orientation of the visible path (eq. 2), compiled."""
    return orientation_tables(layout, params)[0]


def value_iteration(
    next_state: npt.NDArray[np.int64],
    slip: FloatArray,
    r: FloatArray,
    terminal: npt.NDArray[np.bool_],
    params: ModelParams,
    progress: Progress | None = None,
    unreachable: npt.NDArray[np.bool_] | None = None,
    action_cost: FloatArray | None = None,
) -> ValueResult:
    """``shared.core.mdp.value_iteration`` (same arguments, stop rule, progress and errors)
    driving the compiled state-major sweep (:mod:`shared.fast.sweep`): the same values."""
    cost = np.zeros(slip.shape[0]) if action_cost is None else np.asarray(action_cost, float)
    sweeps = Sweeps(next_state, slip, cost, params.gamma)
    run: Run | None = None

    def sweep(
        r: FloatArray, v: FloatArray, held: npt.NDArray[np.bool_], *_: object
    ) -> tuple[FloatArray, float]:
        # The core's loop passes back what the previous call returned, so the run started on
        # the first call carries the values from sweep to sweep.
        nonlocal run
        if run is None:
            run = sweeps.start(r, v, held)
        residual = run.step()
        return run.view(), residual

    result = core_value_iteration(
        next_state, slip, r, terminal, params, progress, unreachable, sweep=sweep,
        action_cost=cost,
    )  # fmt: skip
    return replace(result, v=np.ascontiguousarray(result.v))


def build_policy_fast(
    layout: Layout, params: ModelParams, progress: Progress | None = None
) -> PolicyTables:
    """The policy tables of ``layout``, with the compiled kernels for paths and sweeps."""
    theta, box = orientation_tables(layout, params, progress=progress)
    tables = build_policy(layout, params, progress, theta_goal=theta, solver=value_iteration)
    return replace(tables, region_box=box)
