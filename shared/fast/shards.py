"""Goal shards: a build split by goal, each part run apart, merged into the one-process tables.

Goals are independent hypotheses: a goal's vision-biased paths, orientations, rewards and value
sweeps never read another goal's. Only the stop rule joins them: value iteration stops at the
first sweep where the change summed over *every* goal and state is below ``eta``. A shard
therefore sweeps its goals until its own sum is below ``eta`` (never later than the joint stop:
a sum of non-negative terms rounds to no more than the sum with more terms), and the merger
sweeps each shard on from where it stopped, then all goals together, until the joint sum taken
exactly as the one-process sweep takes it (:func:`shared.fast.kernels.residual_sum`) is below
``eta``. The merged tables equal :func:`shared.fast.build.build_policy_fast`'s bit for bit.

A shard is a plain record (:class:`GoalShard`), so it can be built in another process
(:func:`build_policy_sharded`, all cores of one machine) or on another machine and carried to
one merger (``docs/deploy.md``, "Builds across machines").
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numba
import numpy as np
import numpy.typing as npt

from shared.core.actions import action_costs, slip_matrix
from shared.core.layout import Layout
from shared.core.mdp import (
    goal_state_mask,
    next_state_table,
    q_values,
    reachable_cells,
    rewards,
)
from shared.core.mdp import unreachable_states as unreachable_mask
from shared.core.params import ModelParams
from shared.core.policy import PolicyTables, goal_cell_array
from shared.fast import kernels
from shared.fast.build import orientation_tables
from shared.fast.sweep import Sweeps

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class GoalShard:
    """One goal shard's part of a build: everything but the last sweeps and the gains.

    Attributes:
        first, stop: The shard's goals are ``layout.goals[first:stop]`` (``K`` of them).
        theta_goal: ``(K, S)`` float64, average orientation of the visible path, radians.
        region_box: ``(K, C, 4)`` int16 bounding boxes of the shortest-path regions.
        v: ``(K, S)`` float64 values after ``iterations`` sweeps.
        residuals: ``(K,)`` float64, each goal's ``sum |dV|`` in the last sweep.
        iterations: Sweeps done: the first at which the shard's own sum fell below ``eta``.
    """

    first: int
    stop: int
    theta_goal: FloatArray
    region_box: npt.NDArray[np.int16]
    v: FloatArray
    residuals: FloatArray
    iterations: int


def shard_ranges(n_goals: int, n_shards: int) -> list[tuple[int, int]]:
    """``(first, stop)`` of ``min(n_shards, n_goals)`` contiguous shards of near-equal size.

    >>> shard_ranges(5, 2)
    [(0, 3), (3, 5)]
    """
    if n_shards < 1:
        raise ValueError(f"n_shards must be at least 1, got {n_shards}")
    n = max(1, min(n_shards, n_goals))
    bounds = [i * n_goals // n for i in range(n + 1)]
    return [(bounds[i], bounds[i + 1]) for i in range(n)]


def _sweeps(layout: Layout, params: ModelParams) -> Sweeps:
    """The compiled Bellman backup of ``layout`` and ``params``, for any subset of its goals."""
    return Sweeps(
        next_state_table(layout, params.connectivity),
        slip_matrix(params.slip_eps, params.connectivity),
        action_costs(params.connectivity, params.eps_r),
        params.gamma,
    )


def _start(
    layout: Layout, params: ModelParams, theta: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.bool_], FloatArray]:
    """``(r, held, v0)`` of ``shared.core.mdp.value_iteration`` for ``layout``'s goals."""
    r = rewards(layout, params, theta)
    unreachable = unreachable_mask(layout)
    v = np.zeros_like(r)
    v[unreachable] = r[unreachable] / (1.0 - params.gamma)
    return r, goal_state_mask(layout) | unreachable, v


def _not_converged(params: ModelParams, residual: float) -> ValueError:
    return ValueError(
        f"value iteration did not converge in {params.max_iterations} sweeps "
        f"(residual {residual:.3g} >= eta {params.eta})"
    )


def build_shard(layout: Layout, params: ModelParams, first: int, stop: int) -> GoalShard:
    """Paths, orientations and value sweeps of ``layout.goals[first:stop]``."""
    if not 0 <= first < stop <= len(layout.goals):
        raise ValueError(f"shard [{first}, {stop}) is outside the {len(layout.goals)} goals")
    sub = replace(layout, goals=layout.goals[first:stop])
    theta, box = orientation_tables(sub, params)
    r, held, v = _start(sub, params, theta)
    run = _sweeps(sub, params).start(r, v, held)
    total = np.inf
    for it in range(1, params.max_iterations + 1):
        total = run.step()
        if total < params.eta:
            return GoalShard(first, stop, theta, box, run.values(), run.per_goal.copy(), it)
    raise _not_converged(params, total)


def merge_shards(layout: Layout, params: ModelParams, shards: Sequence[GoalShard]) -> PolicyTables:
    """The tables of ``layout`` from shards covering its goals (any order, no gap or overlap)."""
    parts = sorted(shards, key=lambda s: s.first)
    edges = [(s.first, s.stop) for s in parts]
    expected = [0, *[s.stop for s in parts]]
    if [s.first for s in parts] != expected[:-1] or expected[-1] != len(layout.goals):
        raise ValueError(f"shards {edges} do not cover goals [0, {len(layout.goals)}) once")
    for s in parts:
        if s.v.shape != (s.stop - s.first, layout.n_states):
            raise ValueError(f"shard [{s.first}, {s.stop}) has values of shape {s.v.shape}")
    sweeps = _sweeps(layout, params)
    joint = max(s.iterations for s in parts)
    values, residuals = [], []
    for s in parts:  # bring every shard to the sweep where the last one stopped
        v, per_goal = s.v, s.residuals
        if s.iterations < joint:
            r, held, _ = _start(replace(layout, goals=layout.goals[s.first : s.stop]), params,
                                s.theta_goal)  # fmt: skip
            run = sweeps.start(r, v, held)
            for _ in range(s.iterations, joint):
                run.step()
            v, per_goal = run.values(), run.per_goal.copy()
        values.append(v)
        residuals.append(per_goal)
    theta = np.concatenate([s.theta_goal for s in parts])
    r, held, _ = _start(layout, params, theta)
    v = np.ascontiguousarray(np.concatenate(values))
    total = float(kernels.residual_sum(np.concatenate(residuals)))
    it = joint
    if not total < params.eta:
        run = sweeps.start(r, v, held)
        while not total < params.eta:
            if it >= params.max_iterations:
                raise _not_converged(params, total)
            total = run.step()
            it += 1
        v = run.values()
    q = q_values(sweeps.next_state, sweeps.slip, r, v, params.gamma, sweeps.cost)
    for arr in (q, v, theta):
        arr.setflags(write=False)
    return PolicyTables(
        goal_ids=layout.goal_ids,
        q=q,
        v=v,
        reachable=reachable_cells(layout),
        theta_goal=theta,
        iterations=it,
        params=params,
        region_box=np.concatenate([s.region_box for s in parts]),
        free=layout.free,
        goal_cells=goal_cell_array(layout),
    )


def _limit_threads(threads: int) -> None:
    numba.set_num_threads(threads)


def build_policy_sharded(
    layout: Layout, params: ModelParams, processes: int, threads: int | None = None
) -> PolicyTables:
    """:func:`shared.fast.build.build_policy_fast`'s tables, built by ``processes`` goal shards
    in as many processes (spawned), each with ``threads`` numba threads (default: this
    machine's cores shared out, at least one); merged here."""
    ranges = shard_ranges(len(layout.goals), processes)
    if len(ranges) == 1:
        return merge_shards(layout, params, [build_shard(layout, params, *ranges[0])])
    per = threads if threads is not None else max(1, (os.cpu_count() or 1) // len(ranges))
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(len(ranges), mp_context=ctx, initializer=_limit_threads,
                             initargs=(per,)) as pool:  # fmt: skip
        futures = [pool.submit(build_shard, layout, params, a, b) for a, b in ranges]
        shards = [f.result() for f in futures]
    return merge_shards(layout, params, shards)
