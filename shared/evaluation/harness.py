"""Run the engine and the baselines over labelled walks and score them.

Every walk is fed pose by pose to :func:`shared.core.intent.advance`, exactly as
``aislesight replay --skip-invalid`` does (a rejected pose is counted and skipped). The baselines
are evaluated on the engine's own steps: at step ``t`` the cost-based recogniser sees the cell
the engine's action ``t`` ended in, and the forward filter sees the engine's observation vector
``O_t``. So all methods are scored at exactly the same moments.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from shared.core.intent import IntentModel, advance, is_held_step, new_track
from shared.core.layout import Layout
from shared.core.motion import Pose
from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.core.policy import PolicyTables
from shared.evaluation import metrics as m
from shared.evaluation.baselines import (
    DEFAULT_BETA,
    cost_based_probabilities,
    forward_filter,
    goal_distance_fields,
)

FloatArray = npt.NDArray[np.float64]
CHECKPOINTS = (0.25, 0.5, 0.75, 1.0)
CURVE = tuple(round(0.05 * i, 2) for i in range(1, 21))
METHODS = ("engine", "forward", "cost", "cost8")
IDEAL = "ideal"
IDEAL_UNTOLD = "ideal_untold"
IDEALS = (IDEAL, IDEAL_UNTOLD)
"""The two ceilings: told the walk's kind, and not told it (:mod:`shared.evaluation.ideal`)."""
BASELINES = ("cost", "cost8")
METHOD_LABELS = {
    "engine": "engine",
    "forward": "engine, forward filter",
    "cost": "cost-based, 4-connected",
    "cost8": "cost-based, octile",
    IDEAL: "ideal observer",
    IDEAL_UNTOLD: "ideal observer, kind not told",
}
COST_METRICS = {"cost": "grid4", "cost8": "octile"}


@dataclass(frozen=True)
class Walk:
    """One labelled walk.

    Attributes:
        id: Unique name.
        kind: ``thor``, ``shortest``, ``noisy``, ``suboptimal``, ``change`` or ``aimless``.
        poses: Pose samples in time order.
        true_goal: Index of the goal the walk ends at (after a switch: the new goal); ``None``
            for an aimless walk.
        first_goal: Goal before the switch of a ``change`` walk.
        switch_pose: Index of the first pose walked towards the new goal.
    """

    id: str
    kind: str
    poses: tuple[Pose, ...]
    true_goal: int | None
    first_goal: int | None = None
    switch_pose: int | None = None


@dataclass(frozen=True)
class Settings:
    """One configuration of the engine and the harness (a named variant).

    Attributes:
        model: Offline MDP parameters.
        hmm: HMM constants.
        tracking: Pose-to-action rules.
        cell_size_m: Cell side for maps imported at a chosen resolution (THÖR).
        heading: THÖR headings: ``motion`` (derived by the engine) or ``given``.
        beta: Rationality of the cost-based baseline, per cell.
    """

    model: ModelParams = field(default_factory=ModelParams)
    hmm: HmmParams = field(default_factory=HmmParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    cell_size_m: float = 0.5
    heading: str = "motion"
    beta: float = DEFAULT_BETA

    def describe(self) -> dict[str, Any]:
        """The settings as one flat mapping (for the JSON report)."""
        out: dict[str, Any] = {}
        out.update(self.model.as_dict())
        out.update({f.name: getattr(self.hmm, f.name) for f in fields(self.hmm)})
        out.update({f.name: getattr(self.tracking, f.name) for f in fields(self.tracking)})
        out.update(cell_size_m=self.cell_size_m, heading=self.heading, beta=self.beta)
        return out


def _coerce(value: str, current: object) -> object:
    if value.lower() in ("none", "null"):
        return None
    if isinstance(current, bool):
        return value.lower() in ("1", "true", "yes")
    if isinstance(current, int):
        return int(value)
    if isinstance(current, float) or current is None:
        return float(value)
    return value


def profile_overrides(name: str) -> dict[str, str]:
    """The settings of a layout-file model profile (``shared.layout_file.PROFILES``) as flat
    ``key -> value`` strings.

    Raises:
        ValueError: on an unknown profile.
    """
    from shared.layout_file import PROFILES

    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r} (known: {', '.join(sorted(PROFILES))})")
    flat: dict[str, str] = {}
    for key, value in PROFILES[name].items():
        items = value.items() if isinstance(value, dict) else [(key, value)]
        flat.update({k: str(v) for k, v in items})
    return flat


def apply_overrides(base: Settings, overrides: dict[str, str]) -> Settings:
    """A copy of ``base`` with ``key=value`` overrides (any field of the parameter records).

    ``profile=NAME`` first applies a layout-file profile's values (the other keys then
    override them).

    Raises:
        ValueError: on an unknown key or a bad value.
    """
    if "profile" in overrides:
        rest = {k: v for k, v in overrides.items() if k != "profile"}
        return apply_overrides(apply_overrides(base, profile_overrides(overrides["profile"])), rest)
    groups: dict[str, dict[str, object]] = {"model": {}, "hmm": {}, "tracking": {}, "top": {}}
    for key, value in overrides.items():
        for name, rec in (("model", base.model), ("hmm", base.hmm), ("tracking", base.tracking)):
            if key in {f.name for f in fields(rec)}:
                groups[name][key] = _coerce(value, getattr(rec, key))
                break
        else:
            if key not in ("cell_size_m", "heading", "beta"):
                raise ValueError(f"unknown setting {key!r}")
            groups["top"][key] = value if key == "heading" else float(value)
    from dataclasses import replace

    return replace(
        base,
        model=replace(base.model, **groups["model"]),  # type: ignore[arg-type]
        hmm=replace(base.hmm, **groups["hmm"]),  # type: ignore[arg-type]
        tracking=replace(base.tracking, **groups["tracking"]),  # type: ignore[arg-type]
        **groups["top"],  # type: ignore[arg-type]
    )


Builder = Callable[[Layout, ModelParams], PolicyTables]
Observer = Callable[[Walk], FloatArray]
"""``walk -> (P, N)`` goal probabilities after each pose (an ideal observer)."""


def make_builder(cache_dir: Path | None) -> Builder:
    """The compiled table build, through a :class:`~shared.policy_store.PolicyCache` if given;
    either way the tables are exactly as a policy file stores them (the figures never depend on
    whether a cache was used)."""
    from shared.fast.build import build_policy_fast
    from shared.policy_store import as_stored, policy_key

    if cache_dir is None:
        memo: dict[tuple[str, ModelParams], PolicyTables] = {}

        def build(lay: Layout, params: ModelParams) -> PolicyTables:
            key = (lay.fingerprint(), params)
            if key not in memo:  # variants that share the MDP share its tables
                memo.clear()
                memo[key] = as_stored(
                    build_policy_fast(lay, params), policy_key(lay, params), params
                )
            return memo[key]

        return build
    from shared.policy_store import PolicyCache

    cache = PolicyCache(cache_dir)
    return lambda lay, params: (
        cache.get_or_build(lay, params, lambda a, b: build_policy_fast(a, b)).tables
    )


@dataclass(frozen=True, eq=False)
class WalkRun:
    """The estimates of every method on one walk.

    Attributes:
        walk: The walk.
        probs: ``method -> (T, N)`` goal probabilities per step.
        p_irrational: ``method -> (T,)`` P(irrational) (engine and forward filter only).
        irrational_first: ``method -> (T,)`` bool, ``irrational`` is the most likely state.
        rejections: Rejected poses by reason code.
        switch_row: Row of the first estimate revealed by a pose at or after the switch.
        evidence_row: Of a change walk, the first row at or after ``switch_row`` whose step
            moves off every shortest path (octile) to the old goal: the first step that
            contradicts the old goal for a walker on shortest paths (``None``: none does).
    """

    walk: Walk
    probs: dict[str, FloatArray]
    p_irrational: dict[str, FloatArray]
    irrational_first: dict[str, npt.NDArray[np.bool_]]
    rejections: Counter[str]
    switch_row: int | None
    evidence_row: int | None = None

    @property
    def n_steps(self) -> int:
        """Number of engine steps ``T``."""
        return int(self.probs["engine"].shape[0])


def distances(layout: Layout) -> dict[str, FloatArray]:
    """``method -> (G, C)`` goal distances (cells) of each cost-based baseline."""
    return {meth: goal_distance_fields(layout, metric) for meth, metric in COST_METRICS.items()}


def run_walk(
    model: IntentModel,
    walk: Walk,
    beta: float = DEFAULT_BETA,
    dists: dict[str, FloatArray] | None = None,
    observers: Mapping[str, Observer] | None = None,
) -> WalkRun:
    """Feed a walk to the engine and evaluate the baselines on its steps.

    Args:
        model: The engine.
        walk: The walk.
        beta: Rationality of the cost-based baselines, per cell.
        dists: :func:`distances` of the model's layout (computed when omitted).
        observers: Ideal observers by method name (:data:`IDEALS`), each scored at each step
            on every pose up to the one that revealed the step.
    """
    layout = model.layout
    dists = distances(layout) if dists is None else dists
    n = len(layout.goals)
    track = new_track(model)
    rejections: Counter[str] = Counter()
    viterbi, obs, cells, froms, detected, holds, moved = [], [], [], [], [], [], []
    index = layout.cell_index
    start = -1
    for pose in walk.poses:
        result = advance(model, track, pose)
        if result.rejection is not None:
            rejections[result.rejection.code] += 1
            continue
        track = result.track
        for est in result.estimates:
            if start < 0:
                start = int(index[est.motion.cell[1], est.motion.cell[0]])
            viterbi.append(est.probabilities)
            obs.append(est.observation)
            cells.append(int(index[est.motion.next_cell[1], est.motion.next_cell[0]]))
            (x0, y0), (x1, y1) = est.motion.cell, est.motion.next_cell
            froms.append(int(index[y0, x0]))
            moved.append(math.hypot(x1 - x0, y1 - y0))
            detected.append(est.motion.detected_t_s)
            holds.append(is_held_step(model.hmm, est.motion.action))
    empty = np.zeros((0, n + 2))
    v = np.array(viterbi) if viterbi else empty
    f = forward_filter(np.array(obs), model.hmm, holds) if obs else empty
    switch_row = None
    if walk.switch_pose is not None:
        t_switch = walk.poses[walk.switch_pose].t_s
        later = [i for i, t in enumerate(detected) if t >= t_switch]
        switch_row = later[0] if later else None
    evidence_row = None
    if switch_row is not None and walk.first_goal is not None:
        evidence_row = first_step_off_paths(
            dists["cost8"][walk.first_goal], froms, cells, moved, switch_row
        )
    names = model.state_names
    irr = names.index("irrational")
    probs = {
        "engine": m.goal_probabilities(v, n),
        "forward": m.goal_probabilities(f, n),
        **{
            meth: cost_based_probabilities(d, max(start, 0), cells, beta)
            for meth, d in dists.items()
        },
    }
    if observers:
        times = np.array([p.t_s for p in walk.poses])
        rows = np.searchsorted(times, np.array(detected), side="right") - 1
        for name, observer in observers.items():
            probs[name] = observer(walk)[rows] if rows.size else np.zeros((0, n))
    return WalkRun(
        walk=walk,
        probs=probs,
        p_irrational={"engine": v[:, irr], "forward": f[:, irr]},
        irrational_first={
            "engine": np.argmax(v, axis=1) == irr if v.size else np.zeros(0, bool),
            "forward": np.argmax(f, axis=1) == irr if f.size else np.zeros(0, bool),
        },
        rejections=rejections,
        switch_row=switch_row,
        evidence_row=evidence_row,
    )


def first_step_off_paths(
    dist: FloatArray,
    froms: Sequence[int],
    cells: Sequence[int],
    moved: Sequence[float],
    from_row: int,
) -> int | None:
    """The first step at or after ``from_row`` that leaves every shortest path to a goal.

    Args:
        dist: ``(C,)`` octile distance of each cell to the goal, cells (``< 0``: unreachable).
        froms: ``(T,)`` cell index each step started from.
        cells: ``(T,)`` cell index each step ended in.
        moved: ``(T,)`` length of each step's move, cells (0 for a turn or ``stay``).
        from_row: First row to look at.

    Returns:
        The row of the first step that moved and did not bring the walker closer by exactly
        the move's length (a detour, a side step or a step back), or ``None``.

    >>> d = np.array([2.0, 1.0, 0.0, 1.0])  # four cells in a row, goal at cell 2
    >>> first_step_off_paths(d, [0, 1, 1, 2], [1, 1, 2, 3], [1.0, 0.0, 1.0, 1.0], 0)
    3
    """
    for r in range(max(from_row, 0), len(cells)):
        if moved[r] <= 0.0:
            continue
        before, after = dist[froms[r]], dist[cells[r]]
        if before < 0 or after < 0 or after + moved[r] > before + 1e-9 * max(1.0, before):
            return r
    return None


def run_walks(
    model: IntentModel,
    walks: Sequence[Walk],
    beta: float = DEFAULT_BETA,
    observers: Mapping[str, Observer] | None = None,
) -> list[WalkRun]:
    """:func:`run_walk` over every walk."""
    dists = distances(model.layout)
    return [run_walk(model, w, beta, dists, observers) for w in walks]


def methods_of(runs: Sequence[WalkRun]) -> tuple[str, ...]:
    """The methods every run has, in report order (:data:`METHODS`, then :data:`IDEALS`)."""
    if not runs:
        return METHODS
    have = set.intersection(*(set(r.probs) for r in runs))
    return tuple(meth for meth in (*METHODS, *IDEALS) if meth in have)


def _fmt(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def goal_scores(runs: Sequence[WalkRun], method: str) -> dict[str, Any]:
    """Top-1 accuracy, convergence and calibration of one method over labelled walks."""
    labelled = [r for r in runs if r.walk.true_goal is not None and r.n_steps > 0]
    checkpoints: dict[str, Any] = {}
    confidence: list[float] = []
    credit: list[float] = []
    for f in CHECKPOINTS:
        hits, brier, loss = [], [], []
        for r in labelled:
            assert r.walk.true_goal is not None
            row = m.checkpoint_row(r.n_steps, f)
            assert row is not None
            p = r.probs[method][row]
            hits.append(m.top1_credit(p, r.walk.true_goal))
            brier.append(m.brier_score(p, r.walk.true_goal))
            loss.append(m.log_loss(p, r.walk.true_goal))
            confidence.append(float(np.max(p)))
        credit += hits
        checkpoints[f"{f:.2f}"] = {
            "top1": _fmt(m.nanmean(hits)),
            "brier": _fmt(m.nanmean(brier)),
            "log_loss": _fmt(m.nanmean(loss)),
        }
    curve = []
    for f in CURVE:
        vals = [
            m.top1_at_fractions(r.probs[method], r.walk.true_goal, [f])[0]
            for r in labelled
            if r.walk.true_goal is not None
        ]
        curve.append(_fmt(m.nanmean(vals)))
    conv = [
        m.convergence_fraction(r.probs[method], r.walk.true_goal)
        for r in labelled
        if r.walk.true_goal is not None
    ]
    return {
        "n_walks": len(labelled),
        "checkpoints": checkpoints,
        "reliability": m.reliability_bins(confidence, credit),
        "curve": {"fractions": list(CURVE), "top1": curve},
        "convergence": {
            "median": m.median_with_never(conv),
            "mean_never_as_1": _fmt(m.nanmean([1.0 if c is None else c for c in conv])),
            "never": sum(c is None for c in conv),
        },
    }


def top1_covariance(runs: Sequence[WalkRun], methods: Sequence[str]) -> dict[str, Any]:
    """The sample covariance of the methods' per-walk top-1 credits, at each checkpoint.

    The methods are scored on the same walks, so a difference between two of them (or any
    weighted sum) has the standard error ``sqrt(w^T C w / n)``, ``C`` this covariance and
    ``n`` the walks: the error of a paired comparison, smaller than that of two separate
    means when the methods tend to get the same walks right.

    Returns:
        ``{"methods": [...], "n_walks": n, "checkpoints": {"0.25": (M, M) nested lists, ...}}``;
        a checkpoint's matrix is ``None`` with fewer than two walks.
    """
    labelled = [r for r in runs if r.walk.true_goal is not None and r.n_steps > 0]
    out: dict[str, Any] = {"methods": list(methods), "n_walks": len(labelled), "checkpoints": {}}
    for f in CHECKPOINTS:
        credits = np.array(
            [
                [
                    m.top1_credit(r.probs[meth][m.checkpoint_row(r.n_steps, f)], r.walk.true_goal)
                    for meth in methods
                ]
                for r in labelled
                if r.walk.true_goal is not None
            ]
        ).reshape(len(labelled), len(methods))
        cov = np.cov(credits, rowvar=False, ddof=1).reshape(len(methods), len(methods))
        out["checkpoints"][f"{f:.2f}"] = cov.tolist() if len(labelled) > 1 else None
    return out


def irrational_scores(
    runs: Sequence[WalkRun], method: str, goal_kinds: Sequence[str]
) -> dict[str, Any]:
    """AUROC of P(irrational) (max and final over the walk), false alarms and detections.

    Positives: ``aimless`` walks; negatives: walks of ``goal_kinds``. Walks without steps are
    left out (counted).
    """
    pos = [r for r in runs if r.walk.kind == "aimless" and r.n_steps > 0]
    neg = [r for r in runs if r.walk.kind in goal_kinds and r.n_steps > 0]
    out: dict[str, Any] = {"n_aimless": len(pos), "n_goal_directed": len(neg)}
    for name, pick in (("max", np.max), ("final", lambda a: a[-1])):
        out[f"auroc_{name}"] = _fmt(
            m.auroc(
                [pick(r.p_irrational[method]) for r in pos],
                [pick(r.p_irrational[method]) for r in neg],
            )
        )
    out["false_alarm_rate"] = _fmt(
        m.nanmean([float(r.irrational_first[method].any()) for r in neg])
    )
    out["detection_rate"] = _fmt(m.nanmean([float(r.irrational_first[method].any()) for r in pos]))
    out["false_alarm_by_kind"] = {
        k: _fmt(
            m.nanmean([float(r.irrational_first[method].any()) for r in neg if r.walk.kind == k])
        )
        for k in goal_kinds
    }
    return out


def change_scores(runs: Sequence[WalkRun], method: str) -> dict[str, Any]:
    """Change-of-mind delays (steps) of one method.

    ``old_goal_dropped``: on the walks where the method named the old goal first when the
    worker changed his mind, the steps from the switch until it is first no longer; and the
    same counted from the first step off every shortest path to the old goal
    (``WalkRun.evidence_row``; negative: dropped before that step, from how the walk turned
    while still on such a path), over the walks that have such a step.
    """
    delays: list[float | None] = []
    drops: list[float | None] = []
    after: list[float | None] = []  # the drop counted from the first step off the old goal's paths
    for r in runs:
        if r.walk.kind != "change" or r.switch_row is None or r.walk.true_goal is None:
            continue
        d = m.change_of_mind_delay(r.probs[method], r.walk.true_goal, r.switch_row)
        delays.append(None if d is None else float(d))
        before = r.switch_row - 1
        if (
            r.walk.first_goal is not None
            and before >= 0
            and m.is_first(r.probs[method][before], r.walk.first_goal)
        ):  # only walks where the method named the old goal when the worker changed his mind
            o = m.first_loses_first(r.probs[method], r.walk.first_goal, r.switch_row)
            drops.append(None if o is None else float(o))
            if r.evidence_row is not None:
                lag = r.evidence_row - r.switch_row
                after.append(None if o is None else float(o - lag))

    def share_within_5(values: list[float | None]) -> float | None:
        within = [float(v is not None and v <= 5) for v in values]
        return _fmt(m.nanmean(within)) if values else None

    return {
        "n_walks": len(delays),
        "median_delay_steps": m.median_with_never(delays),
        "never": sum(d is None for d in delays),
        "share_within_5": share_within_5(delays),
        "delays": delays,
        "old_goal_dropped": {
            "n_walks": len(drops),
            "median_steps": m.median_with_never(drops),
            "never": sum(d is None for d in drops),
            "share_within_5": share_within_5(drops),
            "delays": drops,
            "after_first_step_off_its_paths": {
                "n_walks": len(after),
                "median_steps": m.median_with_never(after),
                "never": sum(d is None for d in after),
                "delays": after,
            },
        },
    }


def rejection_counts(runs: Sequence[WalkRun]) -> dict[str, int]:
    """Rejected poses by reason over all walks."""
    total: Counter[str] = Counter()
    for r in runs:
        total.update(r.rejections)
    return dict(sorted(total.items()))
