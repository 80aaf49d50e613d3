"""Offline build benchmark. One command (after ``make install``)::

    .venv/bin/python bench/policy_build.py            # all cases
    .venv/bin/python bench/policy_build.py --quick    # paper map and one warehouse only
    .venv/bin/python bench/policy_build.py --quick --connectivity 8   # also 8-connected builds
    .venv/bin/python bench/policy_build.py --no-rebuild   # without the end-to-end rebuild
    .venv/bin/python bench/policy_build.py --report docs/performance/floors-offline.md
                                       # also write the offline floors' table of this run
    .venv/bin/python bench/policy_build.py --shards [--shard-map M --shard-goals G --repeats R]
                                       # only: one process against goal shards, same run

Each case runs in a fresh process, so its peak memory is its own. Printed per case: states,
goals, cold seconds, incremental seconds (one rack block moved), peak MB, table bytes; then two
ratios measured in the same run: against the straightforward reference implementation on the
paper map, and the value-iteration sweep against pymdptoolbox's ``ValueIteration`` on the
identical MDP; then the fitted growth exponents of the cold build in free cells and in goals;
then one process against goal shards in one process per core (``shared.fast.shards``, tables
checked equal); then the cache hit through ``aislesight policy build`` (the whole command); then
``bench/layout_rebuild.py`` (a rack moved on the running system: put the changed layout -> the
tracker's first estimate on it, incremental against cold rebuilds in the same run).
With ``--report FILE`` the offline rows of the real-warehouse floors (``docs/performance.md``) are
also written to ``FILE`` as a Markdown table: each case's figure before the work on them (a
constant), its floor, and this run's figure, with whether the floor is met (a case this run did
not measure, e.g. under ``--quick``, says so). ``make bench`` writes
``docs/performance/floors-offline.md`` this way.
With ``--connectivity 8`` every warehouse case is also built with diagonal moves
(``ModelParams.connectivity = 8``), and the 8-connected cold and incremental times are printed
as ratios against the 4-connected ones of the same run.

Maps come from ``$AISLESIGHT_DATA_DIR/maps/movingai`` (default: a ``shared/data`` folder next to the
repository); where they are absent, the generated Moving-AI-like warehouse stands in and the
other maps are skipped with a note. JIT compilation happens once per process before timing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.core.generator import movingai_like_warehouse, pick_candidates  # noqa: E402
from shared.core.layout import Goal, Layout  # noqa: E402
from shared.core.params import ModelParams  # noqa: E402

WAREHOUSES = (
    "warehouse-10-20-10-2-1",
    "warehouse-10-20-10-2-2",
    "warehouse-20-40-10-2-1",
    "warehouse-20-40-10-2-2",
)


def data_dir() -> Path:
    env = os.environ.get("AISLESIGHT_DATA_DIR")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def warehouse(name: str, n_goals: int, seed: int = 0) -> Layout | None:
    """A Moving AI warehouse map with ``n_goals`` pick locations next to racks."""
    path = data_dir() / "maps" / "movingai" / f"{name}.map"
    if not path.exists():
        if name == WAREHOUSES[0]:
            return movingai_like_warehouse(n_goals=n_goals, seed=seed)
        return None
    from shared.importers.movingai import read_movingai_map

    free = read_movingai_map(path)
    cands = pick_candidates(free, ~free)
    rng = np.random.default_rng(seed)
    chosen = [cands[i] for i in sorted(rng.choice(len(cands), n_goals, replace=False))]
    return Layout(name, free, tuple(Goal(f"pick-{i:02d}", c) for i, c in enumerate(chosen)))


def moved_block(layout: Layout) -> Layout:
    """The layout with one rack block shifted one cell east (a robot moved it)."""
    free = layout.free.copy()
    racks = ~free
    ys, xs = np.nonzero(racks[1:-1, 1:-1])
    y0, x0 = int(ys[len(ys) // 2]) + 1, int(xs[len(xs) // 2]) + 1
    x1 = x0
    while racks[y0, x1 + 1]:
        x1 += 1
    y1 = y0
    while racks[y1 + 1, x0]:
        y1 += 1
    goal_cells = {g.cell for g in layout.goals}
    target = [(x, y) for y in range(y0, y1 + 1) for x in (x1 + 1,)]
    if any(c in goal_cells or not free[c[1], c[0]] for c in target):
        return layout
    free[y0 : y1 + 1, x0] = True
    free[y0 : y1 + 1, x1 + 1] = False
    return Layout(layout.name + "-moved", free, layout.goals, layout.cell_size_m, layout.origin_m)


def run_case(spec: dict[str, object]) -> dict[str, object]:
    """Time one build in this process (JIT warmed on a tiny map first)."""
    from shared.fast.build import build_policy_fast
    from shared.policy_store import policy_key, save_tables

    _warm()
    name, n_goals = str(spec["map"]), int(spec["goals"])  # type: ignore[call-overload]
    if name == "paper":
        from shared.layout_file import load_layout

        layout = load_layout(ROOT / "examples/paper/layout.json").layout
    else:
        maybe = warehouse(name, n_goals)
        if maybe is None:
            return {"map": name, "skipped": "map file not found"}
        layout = maybe
    params = ModelParams(connectivity=int(spec.get("connectivity", 4)))  # type: ignore[call-overload]
    start = time.perf_counter()
    tables = build_policy_fast(layout, params)
    cold = time.perf_counter() - start
    out: dict[str, object] = {
        "map": name,
        "connectivity": params.connectivity,
        "cells": layout.n_cells,
        "states": layout.n_states,
        "goals": len(layout.goals),
        "iterations": tables.iterations,
        "cold_s": cold,
    }
    if spec.get("incremental"):
        from shared.fast.incremental import rebuild

        changed = moved_block(layout)
        start = time.perf_counter()
        rebuild(layout, tables, changed, params)
        out["incremental_s"] = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        out["bytes"] = save_tables(
            Path(tmp) / "t.aislpol", tables, policy_key(layout, params), params
        )
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _warm() -> None:
    from shared.core.layout import parse_grid
    from shared.fast.build import build_policy_fast

    tiny = Layout("warm", parse_grid(["....", ".#..", "...."]), (Goal("a", (3, 2)),))
    build_policy_fast(tiny, ModelParams())
    build_policy_fast(tiny, ModelParams(connectivity=8))


def reference_ratio() -> tuple[float, float]:
    """Seconds of the reference solver and of the fast build on the paper map."""
    from shared.core import reference
    from shared.fast.build import build_policy_fast
    from shared.layout_file import load_layout

    _warm()
    loaded = load_layout(ROOT / "examples/paper/layout.json")
    start = time.perf_counter()
    reference.solve(loaded.layout, loaded.model)
    ref_s = time.perf_counter() - start
    runs = []
    for _ in range(5):
        start = time.perf_counter()
        build_policy_fast(loaded.layout, loaded.model)
        runs.append(time.perf_counter() - start)
    return ref_s, float(np.median(runs))


def mdptoolbox_ratio(layout: Layout, sweeps: int = 50) -> tuple[float, float, float]:
    """Per-sweep seconds of pymdptoolbox and of ours on one hypothesis; max |V| difference."""
    import mdptoolbox.mdp
    import scipy.sparse as sp

    from shared.core.actions import slip_matrix
    from shared.core.mdp import goal_state_mask, next_state_table, rewards
    from shared.fast.build import goal_orientations

    _warm()
    params = ModelParams(max_iterations=sweeps, eta=1e-300)
    one = Layout(layout.name, layout.free, layout.goals[:1])
    r = rewards(one, params, goal_orientations(one, params))
    nxt, term = next_state_table(one, 4), goal_state_mask(one)
    slip = slip_matrix(params.slip_eps, 4)
    n = one.n_states
    matrices, expected = [], np.zeros((n, 7))
    for a in range(7):
        rows, cols, vals = [], [], []
        for b in range(7):
            if slip[a, b] > 0:
                rows.append(np.arange(n))
                cols.append(nxt[:, b])
                vals.append(np.full(n, slip[a, b]))
                expected[:, a] += slip[a, b] * r[0, nxt[:, b]]
        m = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
        goal = np.nonzero(term[0])[0]
        keep = sp.diags((~term[0]).astype(float))
        absorb = sp.csr_matrix((np.ones(goal.size), (goal, goal)), shape=(n, n))
        matrices.append(sp.csr_matrix(keep @ m + absorb))
        expected[goal, a] = 0.0

    class Sweeps(mdptoolbox.mdp.ValueIteration):  # type: ignore[misc]
        """pymdptoolbox's value iteration for exactly ``max_iter`` sweeps. Its constructor's
        iteration-bound estimate is skipped: it is O(S^2) dense work, not part of a sweep."""

        def _boundIter(self, epsilon: float) -> None:
            self.max_iter = sweeps

    for m in matrices:  # our own check: every row a probability distribution
        assert np.allclose(np.asarray(m.sum(axis=1)).ravel(), 1.0)
    check = mdptoolbox.mdp._util.check
    mdptoolbox.mdp._util.check = lambda *args: None  # its validation densifies (S, S) arrays
    try:
        vi = Sweeps(matrices, expected, params.gamma, epsilon=1e-300, max_iter=sweeps)
    finally:
        mdptoolbox.mdp._util.check = check
    start = time.perf_counter()
    vi.run()
    theirs = (time.perf_counter() - start) / vi.iter
    start = time.perf_counter()
    ours_v = _fixed_sweeps(nxt, slip, r, term, vi.iter, params.gamma)
    ours = (time.perf_counter() - start) / vi.iter
    diff = float(np.abs(np.asarray(vi.V) - ours_v[0]).max())
    return theirs, ours, diff


def _fixed_sweeps(nxt, slip, r, term, sweeps, gamma):  # type: ignore[no-untyped-def]
    from shared.fast.sweep import Sweeps

    run = Sweeps(nxt, slip, np.zeros(slip.shape[0]), gamma).start(r, np.zeros_like(r), term)
    for _ in range(sweeps):
        run.step()
    return run.values()


def spawn(spec: dict[str, object]) -> dict[str, object]:
    res = subprocess.run(
        [sys.executable, __file__, "--case", json.dumps(spec)],
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        return {"map": spec["map"], "skipped": res.stderr.strip().splitlines()[-1]}
    return dict(json.loads(res.stdout.strip().splitlines()[-1]))


def cache_hit_s(runs: int = 5) -> float:
    """Median wall seconds of ``aislesight policy build`` on warehouse-10-20-10-2-1 with 10 goals
    when its tables are already in the cache directory (the whole command: start-up, imports,
    load and check of the file)."""
    from shared.layout_file import save_layout

    lay = warehouse(WAREHOUSES[0], 10)
    assert lay is not None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "layout.json"
        save_layout(lay, path)
        cmd = [sys.executable, "-m", "services.cli", "policy", "build", str(path)]
        cmd += ["--cache-dir", str(Path(tmp) / "cache"), "--no-progress"]
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)  # the miss: builds
        times = []
        for _ in range(runs):
            start = time.perf_counter()
            subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
            times.append(time.perf_counter() - start)
    return float(np.median(times))


def shard_speedup(name: str, n_goals: int, repeats: int) -> dict[str, object]:
    """One process (numba on every core) against ``cpu_count`` goal shards in as many spawned
    processes (numba threads shared out, so together they use the same cores), alternated in
    one run; the merged tables are checked equal to the one-process ones."""
    import numba

    from shared.fast.build import build_policy_fast
    from shared.fast.shards import build_policy_sharded

    lay = warehouse(name, n_goals)
    if lay is None:
        return {"skipped": f"{name} not found under {data_dir()}"}
    params = ModelParams()
    procs = max(2, os.cpu_count() or 1)
    build_policy_fast(movingai_like_warehouse(), params)  # compile
    one_s, sharded_s = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        one = build_policy_fast(lay, params)
        one_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        merged = build_policy_sharded(lay, params, procs)
        sharded_s.append(time.perf_counter() - start)
        same = all(
            np.array_equal(getattr(one, f), getattr(merged, f))
            for f in ("q", "v", "theta_goal", "reachable", "region_box")
        )
        assert same and one.iterations == merged.iterations, "sharded tables differ"
    return {
        "map": name, "goals": n_goals, "processes": procs, "threads_one": numba.get_num_threads(),
        "one_s": float(np.median(one_s)), "sharded_s": float(np.median(sharded_s)),
        "one_all": one_s, "sharded_all": sharded_s,
    }  # fmt: skip


def exponent(xs: list[float], ys: list[float]) -> float:
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def print_shards(r: dict[str, object]) -> None:
    if "skipped" in r:
        print(f"goal shards: skipped: {r['skipped']}")
        return
    one, sharded = float(r["one_s"]), float(r["sharded_s"])  # type: ignore[arg-type]
    print(
        f"goal shards, {r['map']}, {r['goals']} goals: one process ({r['threads_one']} threads) "
        f"{one:.2f} s, {r['processes']} processes {sharded:.2f} s: {one / sharded:.2f}x "
        f"(medians; tables equal bit for bit; all runs {r['one_all']} / {r['sharded_all']})"
    )


class Floor(NamedTuple):
    """One offline row of the real-warehouse floors (``docs/performance.md``)."""

    case: str
    before: str  # the figure before the work on the floors
    floor: str
    where: str  # a map (with ``goals``), or ``cache-hit`` / ``put-to-estimate``
    goals: int
    field: str  # of :func:`run_case`'s result
    limit: float


FLOORS = (
    Floor(
        "warehouse-10-20-10-2-1, 10 goals, cold", "4.3 s", "≤ 2 s", WAREHOUSES[0], 10, "cold_s", 2.0
    ),
    Floor(
        "same, one rack block moved (incremental)",
        "2.7 s",
        "≤ 0.5 s",
        WAREHOUSES[0],
        10,
        "incremental_s",
        0.5,
    ),
    Floor(
        "same, cache hit through `aislesight policy build`",
        "0.57 s",
        "≤ 0.3 s",
        "cache-hit",
        0,
        "s",
        0.3,
    ),
    Floor(
        "same, put changed layout → the tracker's first estimate",
        "cold rebuild",
        "≤ 1 s",
        "put-to-estimate",
        0,
        "s",
        1.0,
    ),
    Floor(
        "warehouse-20-40-10-2-2, 20 goals, cold",
        "324 s",
        "≤ 60 s",
        WAREHOUSES[3],
        20,
        "cold_s",
        60.0,
    ),
    Floor("same, 50 goals, cold", "not measured", "≤ 150 s", WAREHOUSES[3], 50, "cold_s", 150.0),
    Floor(
        "same, 50 goals, peak memory",
        "not measured",
        "≤ 2 GB",
        WAREHOUSES[3],
        50,
        "peak_mb",
        2048.0,
    ),
    Floor("same, one rack block moved", "260 s", "≤ 5 s", WAREHOUSES[3], 20, "incremental_s", 5.0),
    Floor(
        "stored tables, largest map, 50 goals",
        "~575 MB (extrapolated)",
        "≤ 200 MB",
        WAREHOUSES[3],
        50,
        "bytes",
        200e6,
    ),
)
"""The offline rows of the real-warehouse floors (``docs/performance.md``)."""


def _figure(field: str, value: float) -> str:
    if field == "bytes":
        return f"{value / 1e6:.1f} MB ({int(value):,} bytes)"
    if field == "peak_mb":
        return f"{value:,.0f} MB"
    return f"{value:.2f} s"


def floors_report(rows: list[dict[str, object]], extra: dict[str, float], note: str) -> str:
    """The offline floors as a Markdown table, from this run's ``rows`` (:func:`run_case`
    results) and ``extra`` (``cache-hit``, ``put-to-estimate``: seconds)."""
    found = {(r.get("map"), r.get("goals")): r for r in rows if r.get("connectivity", 4) == 4}
    lines = [
        "# Offline floors, as last measured",
        "",
        "Written by `bench/policy_build.py --report` (`make bench`); do not edit by hand. " + note,
        "",
        "| case | before | floor | this run | met |",
        "|---|---|---|---|---|",
    ]
    for f in FLOORS:
        if f.where in extra:
            value: float | None = extra[f.where]
        else:
            r = found.get((f.where, f.goals), {})
            value = float(r[f.field]) if f.field in r else None  # type: ignore[arg-type]
        if value is None:
            got, met = "not measured in this run", "–"
        else:
            got, met = _figure(f.field, value), "**yes**" if value <= f.limit else "no"
        lines.append(f"| {f.case} | {f.before} | {f.floor} | {got} | {met} |")
    return "\n".join(lines) + "\n"


def rebuild_medians(stdout: str) -> dict[str, float]:
    """``put-to-estimate``: the median over ``bench/layout_rebuild.py``'s printed runs of the
    incremental policy cache (its JSON lines with ``cold_rebuilds`` false)."""
    runs = []
    for line in stdout.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            if not r.get("cold_rebuilds"):
                runs.append(float(r["put_to_estimate_s"]))
    return {"put-to-estimate": float(np.median(runs))} if runs else {}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", help=argparse.SUPPRESS)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=4)
    parser.add_argument(
        "--no-rebuild", action="store_true", help="skip bench/layout_rebuild.py (end to end)"
    )
    parser.add_argument(
        "--shards",
        action="store_true",
        help="only: one process against goal shards in one process per core, same run",
    )
    parser.add_argument("--shard-map", default=WAREHOUSES[0])
    parser.add_argument("--shard-goals", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--report", type=Path, help="also write the offline floors' table here")
    args = parser.parse_args()
    if args.case:
        print(json.dumps(run_case(json.loads(args.case))))
        return
    if args.shards:
        print_shards(shard_speedup(args.shard_map, args.shard_goals, args.repeats))
        return
    maps = WAREHOUSES[:1] if args.quick else WAREHOUSES
    specs = [{"map": "paper", "goals": 3, "incremental": False}]
    specs += [{"map": m, "goals": 10, "incremental": True} for m in maps]
    if not args.quick:
        specs += [{"map": WAREHOUSES[3], "goals": 20, "incremental": True}]
        specs += [{"map": WAREHOUSES[3], "goals": 50, "incremental": False}]
        specs += [{"map": WAREHOUSES[0], "goals": g, "incremental": False} for g in (1, 5, 20)]
    if args.connectivity == 8:
        specs += [{**s, "connectivity": 8} for s in specs if s["map"] != "paper"]
    rows = [spawn(s) for s in specs]
    print(
        f"{'map':<26}{'conn':>5}{'states':>9}{'goals':>6}{'iters':>6}{'cold s':>9}{'incr s':>9}"
        f"{'peak MB':>9}{'bytes':>12}"
    )
    for r in rows:
        if "skipped" in r:
            print(f"{r['map']:<26}  skipped: {r['skipped']}")
            continue
        incr = f"{r['incremental_s']:.2f}" if "incremental_s" in r else "-"
        print(
            f"{r['map']:<26}{r['connectivity']:>5}{r['states']:>9}{r['goals']:>6}"
            f"{r['iterations']:>6}{r['cold_s']:>9.2f}{incr:>9}{r['peak_mb']:>9.0f}{r['bytes']:>12}"
        )
    four = {(r["map"], r["goals"]): r for r in rows if r.get("connectivity") == 4}
    for r in rows:
        base = four.get((r.get("map"), r.get("goals")))
        if r.get("connectivity") != 8 or base is None:
            continue
        line = f"8- vs 4-connected, {r['map']}, {r['goals']} goals: cold "
        line += f"{float(r['cold_s']) / float(base['cold_s']):.2f}x"
        if "incremental_s" in r and "incremental_s" in base:
            line += f", incremental {float(r['incremental_s']) / float(base['incremental_s']):.2f}x"
        print(line)
    ref_s, fast_s = reference_ratio()
    print(
        f"\nreference implementation on the paper map: {ref_s:.2f} s; fast build "
        f"{fast_s * 1000:.1f} ms; ratio {ref_s / fast_s:.0f}x"
    )
    lay = warehouse(WAREHOUSES[0], 10)
    assert lay is not None
    theirs, ours, diff = mdptoolbox_ratio(lay)
    print(
        f"value-iteration sweep, {WAREHOUSES[0]}, one hypothesis: pymdptoolbox "
        f"{theirs * 1000:.2f} ms, ours {ours * 1000:.2f} ms, ratio {theirs / ours:.1f}x "
        f"(max |V| difference after the same sweeps {diff:.1e})"
    )
    rows_all = rows
    rows = [r for r in rows if r.get("connectivity", 4) == 4]  # growth fits: the paper's model
    ten = [r for r in rows if "cold_s" in r and r["goals"] == 10 and r["map"] != "paper"]
    if len(ten) >= 2:
        k = exponent([float(r["cells"]) for r in ten], [float(r["cold_s"]) for r in ten])
        print(f"cold build ~ cells^{k:.2f} over {len(ten)} warehouse maps (10 goals)")
    by_goals = sorted(
        (r for r in rows if r.get("map") == WAREHOUSES[0] and "cold_s" in r),
        key=lambda r: int(str(r["goals"])),
    )
    if len(by_goals) >= 2:
        k = exponent([float(r["goals"]) for r in by_goals], [float(r["cold_s"]) for r in by_goals])
        goals = ", ".join(str(r["goals"]) for r in by_goals)
        print(f"cold build ~ goals^{k:.2f} on {WAREHOUSES[0]} (goals {goals})")
    print_shards(shard_speedup(WAREHOUSES[0], 10, 1 if args.quick else 3))
    extra = {"cache-hit": cache_hit_s()}
    print(f"cache hit through aislesight policy build, {WAREHOUSES[0]}, 10 goals: "
          f"{extra['cache-hit']:.2f} s (median of 5)")  # fmt: skip
    if not args.no_rebuild:  # a rack moved on the running system, end to end
        sys.stdout.flush()
        rebuild = [sys.executable, str(ROOT / "bench" / "layout_rebuild.py")]
        res = subprocess.run(
            rebuild + (["--repeats", "1"] if args.quick else []),
            check=False,
            capture_output=True,
            text=True,
        )
        print(res.stdout, end="")
        print(res.stderr, end="", file=sys.stderr)
        extra.update(rebuild_medians(res.stdout))
    if args.report is not None:
        load = os.getloadavg()
        note = (
            f"Run {time.strftime('%Y-%m-%d %H:%M', time.localtime())} on {os.cpu_count()} "
            f"cores, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 "
            "minutes) when the run ended"
            + (" (`--quick`: the largest map is not built)." if args.quick else ".")
        )
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(floors_report(rows_all, extra, note))
        print(f"floors written to {args.report}")


if __name__ == "__main__":
    main()
