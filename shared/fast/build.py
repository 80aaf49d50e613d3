"""The offline build on compiled kernels: same tables as ``shared.core.policy.build_policy``."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import partial

import numba
import numpy as np
import numpy.typing as npt

from shared.core.layout import Layout
from shared.core.mdp import Progress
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
    (rows, cols), nbr, step = (
        kernels.blocked_prefixes(layout.free),
        np.ascontiguousarray(move_table(layout, conn)),
        move_lengths(conn),
    )
    dist = np.ascontiguousarray(distance_fields(layout, conn), dtype=np.float64)
    todo_c = np.ascontiguousarray(mask)
    fov = kernels.view_masks(layout.height, layout.width, params.fov_rad / 2.0, reach2)
    for i, part in enumerate(batches):
        chunks = max(1, min(part.size, numba.get_num_threads() * _CHUNKS_PER_THREAD))
        kernels.summarise_all(
            rows,
            cols,
            layout.cells,
            nbr,
            step,
            dist,
            part,
            fov,
            count,
            ssin,
            scos,
            box,
            todo_c,
            chunks,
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


def goal_orientations(layout: Layout, params: ModelParams) -> FloatArray:
    """``(G, S)`` average orientation of the visible path (eq. 2), compiled."""
    count, ssin, scos, _ = path_summaries(layout, params)
    return orientations(count, ssin, scos)


def compiled_sweep(
    r: FloatArray,
    v: FloatArray,
    held: npt.NDArray[np.bool_],
    next_state: npt.NDArray[np.int64],
    slip: FloatArray,
    gamma: float,
    action_cost: FloatArray,
) -> tuple[FloatArray, float]:
    """``shared.core.mdp.bellman_sweep``, compiled, with the slip matrix as at most three
    gathers per action."""
    n_act = slip.shape[0]
    idx = np.zeros((n_act, 3), dtype=np.int64)
    weight = np.zeros((n_act, 3))
    for a in range(n_act):
        cols = np.nonzero(slip[a])[0]
        if cols.size > 3:
            raise ValueError("compiled value iteration supports at most 3 outcomes per action")
        idx[a, : cols.size] = cols
        weight[a, : cols.size] = slip[a, cols]
    v_out = np.empty_like(v)
    cost = np.ascontiguousarray(action_cost, dtype=np.float64)
    per_goal = np.empty(v.shape[0])
    residual = kernels.bellman_sweep(
        r, v, held, next_state, idx, weight, cost, gamma, v_out, per_goal
    )
    return v_out, float(residual)


value_iteration = partial(core_value_iteration, sweep=compiled_sweep)
"""``shared.core.mdp.value_iteration`` driving :func:`compiled_sweep`."""


def build_policy_fast(
    layout: Layout, params: ModelParams, progress: Progress | None = None
) -> PolicyTables:
    """The policy tables of ``layout``, with the compiled kernels for paths and sweeps."""
    count, ssin, scos, box = path_summaries(layout, params, progress=progress)
    theta = orientations(count, ssin, scos)
    tables = build_policy(layout, params, progress, theta_goal=theta, solver=value_iteration)
    return replace(tables, region_box=box)
