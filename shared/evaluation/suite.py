"""The evaluation suites: THÖR experiment 1 and synthetic walks on Moving AI maps.

Data come from ``$AISLESIGHT_DATA_DIR`` (default: ``shared/data`` next to the repository):
``thor/exp1/...`` and ``maps/movingai/*.map``. Without the THÖR files the THÖR suite is skipped
with a reason; without ``warehouse-10-20-10-2-1.map`` the generated grid of the same shape
(:func:`shared.core.generator.movingai_like_warehouse`) is used; another generated suite whose
map is absent is skipped with a reason.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from shared.core.generator import movingai_like_warehouse
from shared.core.intent import IntentModel
from shared.core.layout import Layout
from shared.evaluation.harness import (
    IDEAL,
    IDEAL_UNTOLD,
    Builder,
    Settings,
    WalkRun,
    change_scores,
    goal_scores,
    irrational_scores,
    methods_of,
    rejection_counts,
    run_walks,
    top1_covariance,
)
from shared.evaluation.ideal import IdealObserver
from shared.evaluation.synthetic import (
    GOAL_DIRECTED,
    KINDS,
    WalkConfig,
    pick_goals,
    warehouse_walks,
)
from shared.evaluation.thor import load_thor, thor_available

WAREHOUSE_MAP = Path("maps") / "movingai" / "warehouse-10-20-10-2-1.map"
GENERATED_SUITES = {
    "warehouse": "warehouse-10-20-10-2-1",
    "warehouse-2": "warehouse-10-20-10-2-2",
    "maze": "maze-32-32-4",
}
"""Generated suite name -> Moving AI map (``maps/movingai/<map>.map``)."""
N_WAREHOUSE_GOALS = 10
ENGINE_METHODS = ("engine", "forward")


def default_data_dir() -> Path:
    """``$AISLESIGHT_DATA_DIR``, else ``shared/data`` beside the repository root."""
    env = os.environ.get("AISLESIGHT_DATA_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data"


def _model(layout: Layout, s: Settings, build: Builder) -> IntentModel:
    return IntentModel(layout, build(layout, s.model), s.hmm, s.tracking)


def _methods(runs: list[WalkRun]) -> dict[str, Any]:
    return {meth: goal_scores(runs, meth) for meth in methods_of(runs)}


def evaluate_thor(
    data_dir: Path, variants: Mapping[str, Settings], build: Builder
) -> dict[str, Any]:
    """Score every method and variant on THÖR experiment 1 run 2.

    Returns:
        ``{"skipped": reason}`` when the files are absent, else the report section.
    """
    thor_dir = data_dir / "thor"
    reason = thor_available(thor_dir)
    if reason is not None:
        return {"skipped": reason}
    out: dict[str, Any] = {"variants": {}}
    for name, s in variants.items():
        start = time.perf_counter()
        imported, segs = load_thor(thor_dir, s.cell_size_m, s.heading)
        lay = imported.layout
        runs = run_walks(_model(lay, s, build), segs.walks, s.beta)
        out["variants"][name] = {
            "settings": s.describe(),
            "dataset": {
                "layout": f"{lay.name} {lay.width}x{lay.height}, {lay.n_cells} free cells, "
                f"{lay.cell_size_m} m cells",
                "segments": segs.n_segments,
                "dropped_no_goal_within_3.5m": len(segs.dropped),
                "labelled": len(segs.walks),
                "without_steps": sum(r.n_steps == 0 for r in runs),
                "poses": sum(len(w.poses) for w in segs.walks),
                "steps": sum(r.n_steps for r in runs),
                "rejected_poses": rejection_counts(runs),
                "goals_snapped": [sn.id for sn in imported.snaps],
                "true_goal_counts": _goal_counts(runs, lay.goal_ids),
            },
            "methods": _methods(runs),
            "top1_covariance": top1_covariance(runs, methods_of(runs)),
            "seconds": time.perf_counter() - start,
        }
    return out


def _goal_counts(runs: list[WalkRun], goal_ids: tuple[str, ...]) -> dict[str, int]:
    counts = {g: 0 for g in goal_ids}
    for r in runs:
        if r.walk.true_goal is not None:
            counts[goal_ids[r.walk.true_goal]] += 1
    return counts


def map_path(data_dir: Path, suite: str) -> Path:
    """The Moving AI map file of a generated suite."""
    return data_dir / "maps" / "movingai" / f"{GENERATED_SUITES[suite]}.map"


def warehouse_layout(
    data_dir: Path, n_goals: int = N_WAREHOUSE_GOALS, seed: int = 0, suite: str = "warehouse"
) -> Layout:
    """A generated suite's Moving AI map with ``n_goals`` seeded pick goals (the
    ``warehouse`` suite falls back on its generated twin when the file is absent).

    Raises:
        FileNotFoundError: when another suite's map is absent.
    """
    path = map_path(data_dir, suite)
    if path.is_file():
        from shared.importers.movingai import read_movingai_map

        free, name = read_movingai_map(path), path.stem
    elif suite == "warehouse":
        free, name = np.array(movingai_like_warehouse().free), "movingai-like-warehouse"
    else:
        raise FileNotFoundError(f"{path} not found")
    return Layout(name, free, pick_goals(np.array(free), n_goals, seed), 1.0)


def evaluate_warehouse(
    data_dir: Path,
    variants: Mapping[str, Settings],
    build: Builder,
    seed: int = 0,
    cfg: WalkConfig | None = None,
    layout: Layout | None = None,
    suite: str = "warehouse",
) -> dict[str, Any]:
    """Score every method and variant, and the two ideal observers, on seeded synthetic walks
    (1 m cells) of a generated suite.

    Returns:
        The report section; ``{"skipped": reason}`` when the suite's map is absent.
    """
    try:
        lay = layout or warehouse_layout(data_dir, seed=seed, suite=suite)
    except FileNotFoundError as exc:
        return {"skipped": str(exc)}
    cfg = cfg or WalkConfig()
    walks = warehouse_walks(lay, cfg, seed)
    ideal = IdealObserver(lay, cfg)
    # a function of the walk alone: computed once, not once per variant
    observers = {IDEAL: cache(ideal.goal_posterior), IDEAL_UNTOLD: cache(ideal.untold_posterior)}
    out: dict[str, Any] = {
        "dataset": {
            "suite": suite,
            "layout": f"{lay.name} {lay.width}x{lay.height}, {lay.n_cells} free cells, 1.0 m cells",
            "from_file": map_path(data_dir, suite).is_file() and layout is None,
            "goals": {g.id: list(g.cell) for g in lay.goals},
            "seed": seed,
            "walks": {k: sum(w.kind == k for w in walks) for k in KINDS},
            "poses": sum(len(w.poses) for w in walks),
        },
        "variants": {},
    }
    seen: dict[tuple[Any, ...], str] = {}
    for name, s in variants.items():
        key = (s.model, s.hmm, s.tracking, s.beta)
        if key in seen:  # differs only in THÖR-only settings (cell_size_m, heading)
            out.setdefault("same_as", {})[name] = seen[key]
            continue
        seen[key] = name
        start = time.perf_counter()
        runs = run_walks(_model(lay, s, build), walks, s.beta, observers)
        directed = [r for r in runs if r.walk.kind in GOAL_DIRECTED]
        out["variants"][name] = {
            "settings": s.describe(),
            "steps": sum(r.n_steps for r in runs),
            "without_steps": sum(r.n_steps == 0 for r in runs),
            "rejected_poses": rejection_counts(runs),
            "methods": _methods(directed),
            "top1_covariance": top1_covariance(directed, methods_of(directed)),
            "by_kind_top1": {
                k: {
                    meth: goal_scores([r for r in runs if r.walk.kind == k], meth)["checkpoints"]
                    for meth in methods_of(runs)
                }
                for k in GOAL_DIRECTED
            },
            "irrational": {
                meth: irrational_scores(runs, meth, GOAL_DIRECTED) for meth in ENGINE_METHODS
            },
            "change_of_mind": {meth: change_scores(runs, meth) for meth in methods_of(runs)},
            "seconds": time.perf_counter() - start,
        }
    return out
