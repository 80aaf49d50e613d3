"""The offline build's parts timed apart: vision-biased path summaries, value iteration, save.

One command (after ``make install``)::

    .venv/bin/python bench/build_parts.py [--map warehouse-10-20-10-2-1] [--goals 10]
        [--connectivity 4] [--pairs 2] [--against ../aislesight-base]

Each part runs in a fresh process (JIT compiled on a tiny map first), printing wall and CPU
seconds (CPU: all threads, steadier than wall when the machine is shared). With
``--against DIR`` the same parts run on that checkout's code too, alternated pair by pair with
this tree's, and the ratios of the medians are printed; the tables of both are checked equal.
Maps and goals as ``bench/policy_build.py`` makes them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(tree: Path, name: str, n_goals: int, connectivity: int) -> dict[str, object]:
    """The parts on ``tree``'s code, in this process."""
    sys.path.insert(0, str(tree / "bench"))
    from policy_build import _warm, warehouse  # ``tree``'s (it puts ``tree`` first on the path)

    from shared.core.actions import action_costs, slip_matrix
    from shared.core.mdp import goal_state_mask, next_state_table, rewards, unreachable_states
    from shared.core.params import ModelParams
    from shared.core.policy import build_policy
    from shared.fast import build
    from shared.policy_store import policy_key, save_tables

    assert Path(build.__file__).resolve().is_relative_to(tree.resolve()), build.__file__
    _warm()
    layout = warehouse(name, n_goals)
    assert layout is not None, f"map {name} not found"
    params = ModelParams(connectivity=connectivity)
    out: dict[str, object] = {}

    def timed(part: str, fn):  # type: ignore[no-untyped-def]
        cpu, wall = time.process_time(), time.perf_counter()
        result = fn()
        out[f"{part}_wall_s"] = time.perf_counter() - wall
        out[f"{part}_cpu_s"] = time.process_time() - cpu
        return result

    count, ssin, scos, box = timed("paths", lambda: build.path_summaries(layout, params))
    theta = build.orientations(count, ssin, scos)
    r = rewards(layout, params, theta)
    nxt = next_state_table(layout, connectivity)
    slip = slip_matrix(params.slip_eps, connectivity)
    cost = action_costs(connectivity, params.eps_r)
    term, unreachable = goal_state_mask(layout), unreachable_states(layout)
    result = timed(
        "sweeps",
        lambda: build.value_iteration(
            nxt, slip, r, term, params, None, unreachable, action_cost=cost
        ),
    )
    tables = build_policy(layout, params, theta_goal=theta, solver=build.value_iteration)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.aislpol"
        key = policy_key(layout, params)
        save_tables(path, tables, key, params)  # compiles what the save uses
        timed("save", lambda: save_tables(path, tables, key, params))
        out["file_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    out["sweeps"] = result.iterations
    out["values_sha256"] = hashlib.sha256(result.v.tobytes()).hexdigest()
    out["paths_sha256"] = hashlib.sha256(
        b"".join(a.tobytes() for a in (count, ssin, scos, box))
    ).hexdigest()
    return out


def spawn(tree: Path, args: argparse.Namespace) -> dict[str, object]:
    cmd = [sys.executable, __file__, "--measure", str(tree), "--map", args.map]
    cmd += ["--goals", str(args.goals), "--connectivity", str(args.connectivity)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"the parts on {tree} failed:\n{done.stderr.strip()}")
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="warehouse-10-20-10-2-1")
    parser.add_argument("--goals", type=int, default=10)
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=4)
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument("--against", type=Path, help="another checkout, alternated with this")
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure, args.map, args.goals, args.connectivity)))
        return
    trees = [ROOT] if args.against is None else [args.against.resolve(), ROOT]
    runs: dict[Path, list[dict[str, object]]] = {t: [] for t in trees}
    for _ in range(args.pairs):
        for tree in trees:
            runs[tree].append(spawn(tree, args))
    print(f"{args.map}, {args.goals} goals, connectivity {args.connectivity}")
    for tree in trees:
        rows = runs[tree]

        def series(part: str, kind: str, rows: list[dict[str, object]] = rows) -> str:
            return "/".join(f"{float(r[f'{part}_{kind}_s']):.2f}" for r in rows)  # type: ignore[arg-type]

        figures = ", ".join(
            f"{part} wall {series(part, 'wall')} s cpu {series(part, 'cpu')} s"
            for part in ("paths", "sweeps", "save")
        )
        print(f"  {tree}: {rows[0]['sweeps']} sweeps; {figures}")
    if args.against is not None:
        before, after = runs[trees[0]], runs[trees[1]]
        for part in ("paths", "sweeps", "save"):
            ratios = [
                statistics.median(float(r[f"{part}_{k}_s"]) for r in before)
                / statistics.median(float(r[f"{part}_{k}_s"]) for r in after)
                for k in ("wall", "cpu")
            ]
            print(f"  {part}: {ratios[0]:.2f}x wall, {ratios[1]:.2f}x cpu (medians)")
        for what in ("paths_sha256", "values_sha256", "file_sha256"):
            same = {r[what] for r in before + after}
            print(f"  {what.split('_')[0]} equal in every run: {len(same) == 1}")


if __name__ == "__main__":
    main()
