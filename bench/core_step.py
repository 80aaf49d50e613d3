"""Online cost of the core per pose: the paper model, 8-connected moves and Bayesian inverse
planning (``inference = "planning"``). One command::

    .venv/bin/python bench/core_step.py [--poses N] [--seed S]

A generated open floor (40 x 40 cells of 0.5 m, a few rack blocks, 5 goals, self-contained)
and seeded walks between random free points at 1.2 m/s, sampled at 2.5 Hz with 5 cm of noise
and no heading (taken from the motion, as for THÖR). The same poses go through
``shared.core.intent.advance`` with the tables of ``ModelParams()`` (4-connected, the paper)
and of ``ModelParams(connectivity=8)``, each with the paper's Viterbi and with the planning
mode, the latter with its defaults and with the ``planning`` profile's HMM values
(``profile``: lapse and course keeping; the profile's ``eps_r`` changes only the offline
tables); tables are built first (and kept as the policy cache stores them) and not timed.
Printed: poses, steps, CPU microseconds per pose (process time, median of 5 passes, the
modes' passes interleaved so that other load on the machine hits them alike) and, measured in
the same run, the 8- / 4-connected ratio, each connectivity's planning / Viterbi ratio and the
profile / defaults ratio of the planning mode.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.core.intent import IntentModel, advance, new_track  # noqa: E402
from shared.core.layout import Goal, Layout  # noqa: E402
from shared.core.motion import Pose  # noqa: E402
from shared.core.params import HmmParams, ModelParams  # noqa: E402
from shared.fast.build import build_policy_fast  # noqa: E402
from shared.policy_store import as_stored, policy_key  # noqa: E402

CELL_M = 0.5
SPEED_MPS = 1.2
RATE_HZ = 2.5


def open_floor() -> Layout:
    """40 x 40 cells with four rack blocks and five goals along the walls."""
    free = np.ones((40, 40), dtype=bool)
    for x0, y0 in ((8, 8), (26, 8), (8, 26), (26, 26)):
        free[y0 : y0 + 6, x0 : x0 + 6] = False
    goals = ((2, 37), (37, 37), (20, 20), (2, 2), (37, 2))
    return Layout(
        "open-floor",
        free,
        tuple(Goal(f"g{i}", c) for i, c in enumerate(goals)),
        cell_size_m=CELL_M,
    )


def walks(layout: Layout, n_poses: int, seed: int) -> list[list[Pose]]:
    """Straight legs between random free points, re-drawn where a leg crosses a rack."""
    rng = np.random.default_rng(seed)
    cells = layout.cells
    out: list[list[Pose]] = []
    poses: list[Pose] = []
    t = 0.0
    pos = (cells[0] + 0.5) * CELL_M
    while sum(map(len, out)) + len(poses) < n_poses:
        target = (cells[rng.integers(len(cells))] + 0.5) * CELL_M
        n = max(1, int(np.linalg.norm(target - pos) / (SPEED_MPS / RATE_HZ)))
        leg = [pos + (target - pos) * (i + 1) / n for i in range(n)]
        noisy = [p + rng.normal(0.0, 0.05, 2) for p in leg]
        if not all(layout.is_free(int(p[0] // CELL_M), int(p[1] // CELL_M)) for p in noisy):
            continue
        for p in noisy:
            t += 1.0 / RATE_HZ
            poses.append(Pose(t, float(p[0]), float(p[1]), None))
        pos = target
        if len(poses) >= 400:  # one worker's walk; the next starts fresh
            out.append(poses)
            poses, t = [], 0.0
    if poses:
        out.append(poses)
    return out


def run(model: IntentModel, walk_list: list[list[Pose]]) -> tuple[float, int, int]:
    """Seconds for every pose of every walk, poses fed, steps produced."""
    steps = poses = 0
    start = time.perf_counter()
    for walk in walk_list:
        track = new_track(model)
        for pose in walk:
            track, estimates, rejection = advance(model, track, pose)
            assert rejection is None, rejection
            steps += len(estimates)
            poses += 1
    return time.perf_counter() - start, poses, steps


def profile_hmm() -> HmmParams:
    """The HMM of the layout file's ``planning`` profile (its lapse and course keeping)."""
    from shared.evaluation.harness import Settings, apply_overrides

    return apply_overrides(Settings(), {"profile": "planning"}).hmm


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--poses", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    layout = open_floor()
    walk_list = walks(layout, args.poses, args.seed)
    per_pose: dict[tuple[int, str], float] = {}
    print(f"{'connectivity':>12}{'inference':>10}{'poses':>8}{'steps':>8}{'us/pose':>10}")
    for conn in (4, 8):
        params = ModelParams(connectivity=conn)
        # the tables as the policy cache stores and serves them (what the tracker computes with)
        tables = as_stored(build_policy_fast(layout, params), policy_key(layout, params), params)
        modes = {
            "viterbi": HmmParams(),
            "planning": HmmParams(inference="planning"),
            "profile": profile_hmm(),
        }
        times: dict[str, list[float]] = {name: [] for name in modes}
        for hmm in modes.values():
            run(IntentModel(layout, tables, hmm), walk_list[:2])  # warm the code paths
        for _ in range(5):  # the modes' passes interleaved: a change of load hits them alike
            for name, hmm in modes.items():
                model = IntentModel(layout, tables, hmm)  # a cold memo every pass
                start = time.process_time()
                _seconds, poses, steps = run(model, walk_list)
                times[name].append(time.process_time() - start)
        for name in modes:
            us = statistics.median(times[name]) / poses * 1e6
            per_pose[conn, name] = us
            print(f"{conn:>12}{name:>10}{poses:>8}{steps:>8}{us:>10.1f}")
    print(f"8- / 4-connected per pose: {per_pose[8, 'viterbi'] / per_pose[4, 'viterbi']:.2f}x")
    for conn in (4, 8):
        ratio = per_pose[conn, "planning"] / per_pose[conn, "viterbi"]
        print(f"planning / viterbi per pose, {conn}-connected: {ratio:.2f}x")
        ratio = per_pose[conn, "profile"] / per_pose[conn, "planning"]
        print(f"planning profile / planning defaults per pose, {conn}-connected: {ratio:.2f}x")
    assert all(math.isfinite(v) for v in per_pose.values())


if __name__ == "__main__":
    main()
