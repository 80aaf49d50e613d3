"""Across suites and seeds: shares of the ideal observer, the floors and aims, calibration.

Pure functions over the report mapping that ``aislesight evaluate`` writes (``results.json``):
``report["thor"]["variants"][v]`` and ``report["generated"][suite][seed]["variants"][v]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from shared.evaluation.harness import BASELINES, CHECKPOINTS, IDEAL, IDEAL_UNTOLD

CP = tuple(f"{f:.2f}" for f in CHECKPOINTS)
EVIDENCE_DROP = "old goal dropped ≤ 2 steps after the first step off its shortest paths (median)"


def sections(report: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """``(suite, seed, section)`` of every suite evaluated (THÖR's seed is ``-``)."""
    thor = report.get("thor", {})
    if "variants" in thor:
        yield "thor", "-", thor
    for suite, seeds in report.get("generated", {}).items():
        for seed, sec in seeds.items():
            if "variants" in sec:
                yield suite, seed, sec


def top1(methods: dict[str, Any], meth: str, cp: str) -> float | None:
    """Top-1 of one method at one checkpoint (``None`` when absent)."""
    if meth not in methods:
        return None
    value = methods[meth]["checkpoints"][cp]["top1"]
    return None if value is None else float(value)


def best_baseline_name(methods: dict[str, Any], cp: str, key: str = "top1") -> str | None:
    """The cost baseline with the best value at a checkpoint (highest top-1, lowest
    Brier/log-loss; the first of :data:`BASELINES` on a tie)."""
    vals = {
        b: float(methods[b]["checkpoints"][cp][key])
        for b in BASELINES
        if b in methods and methods[b]["checkpoints"][cp][key] is not None
    }
    if not vals:
        return None
    sign = 1.0 if key == "top1" else -1.0
    return max(vals, key=lambda b: sign * vals[b])


def best_baseline(methods: dict[str, Any], cp: str, key: str = "top1") -> float | None:
    """The best cost baseline's value at a checkpoint (highest top-1, lowest Brier/log-loss)."""
    name = best_baseline_name(methods, cp, key)
    return None if name is None else float(methods[name]["checkpoints"][cp][key])


def paired_se(variant: dict[str, Any], weights: dict[str, float], cp: str) -> float | None:
    """Standard error of ``Σ_m w_m top-1(m)`` over the walks all methods were scored on.

    From the variant's ``top1_covariance`` (:func:`shared.evaluation.harness.top1_covariance`):
    ``sqrt(w^T C w / n)``. ``None`` where the covariance or a method is missing.
    """
    cov = variant.get("top1_covariance")
    if not cov or cov["checkpoints"].get(cp) is None or not cov["n_walks"]:
        return None
    names = cov["methods"]
    if any(meth not in names for meth in weights):
        return None
    w = np.array([weights.get(meth, 0.0) for meth in names])
    var = float(w @ np.asarray(cov["checkpoints"][cp]) @ w)
    return math.sqrt(max(var, 0.0) / cov["n_walks"])


def share_of_ideal(methods: dict[str, Any], meth: str, cp: str) -> float | None:
    """``top-1(method) / top-1(ideal)`` at a checkpoint."""
    a, b = top1(methods, meth, cp), top1(methods, IDEAL, cp)
    return None if a is None or not b else a / b


def _check(
    name: str,
    value: float | None,
    target: float | None,
    higher: bool = True,
    se: float | None = None,
) -> dict[str, Any]:
    met = None  # no target: not measurable here
    if target is not None:  # a missing value is a delay of "never" or no walk: missed
        met = value is not None and (value >= target - 1e-12 if higher else value <= target + 1e-12)
    margin = None
    if value is not None and target is not None:
        margin = value - target if higher else target - value
    return {"check": name, "value": value, "target": target, "met": met, "margin": margin, "se": se}


def floors_and_aims(report: dict[str, Any], variant: str) -> list[dict[str, Any]]:
    """Every floor and aim of the recommended variant, per suite and seed.

    Rows of kind ``evidence`` count the old goal's drop from the first step that leaves every
    shortest path to it, not from the switch: the steps a walk stays on a shortest path to
    both goals after the switch are steps no observer can see the change in.

    Rows of kind ``reference`` ask the same of the ideal observer not told the kind
    (:mod:`shared.evaluation.ideal`: the best reading of the generator's mix of goal-directed
    walks as a whole). Where it misses a floor, meeting the floor takes a trade that the best
    reading of the whole mix does not make (a goal dropped sooner on change walks is also
    dropped sooner on walks that keep to it).

    Returns:
        Rows ``{"suite", "seed", "kind" (floor/aim/evidence/reference/calibration), "check",
        "value", "target", "met", "margin", "se"}``; ``met`` is ``None`` where a value is missing;
        ``margin`` is how far the value is on the right side of the target (negative: missed);
        ``se`` is the standard error of the margin of a top-1 check against a baseline (the
        walks are the same for every method: :func:`paired_se`), ``None`` for the others.
    """
    rows: list[dict[str, Any]] = []

    def add(suite: str, seed: str, kind: str, row: dict[str, Any]) -> None:
        rows.append({"suite": suite, "seed": seed, "kind": kind, **row})

    for suite, seed, sec in sections(report):
        v = sec["variants"].get(variant)
        if v is None:
            continue
        meths = v["methods"]
        for cp in CP:
            name = f"top-1 @{int(float(cp) * 100)}% ≥ best cost baseline"
            best = best_baseline_name(meths, cp)
            se = None if best is None else paired_se(v, {"engine": 1.0, best: -1.0}, cp)
            add(
                suite,
                seed,
                "floor",
                _check(name, top1(meths, "engine", cp), best_baseline(meths, cp), se=se),
            )
        if suite == "thor":
            add(suite, seed, "aim", _check("top-1 @50% ≥ 0.80", top1(meths, "engine", "0.50"), 0.8))
            add(suite, seed, "aim", _check("top-1 @75% ≥ 0.90", top1(meths, "engine", "0.75"), 0.9))
            continue
        for cp in ("0.50", "0.75"):
            base, ideal = best_baseline(meths, cp), top1(meths, IDEAL, cp)
            target = None if base is None or ideal is None else base + 0.5 * (ideal - base)
            name = f"top-1 @{int(float(cp) * 100)}% ≥ half-way to the ideal observer"
            best = best_baseline_name(meths, cp)
            weights = {"engine": 1.0, IDEAL: -0.5, **({} if best is None else {best: -0.5})}
            se = None if target is None else paired_se(v, weights, cp)
            add(suite, seed, "floor", _check(name, top1(meths, "engine", cp), target, se=se))
        irr = v["irrational"]["engine"]
        add(suite, seed, "floor", _check("irrational AUROC ≥ 0.95", irr["auroc_max"], 0.95))
        add(
            suite, seed, "floor",
            _check("false alarms ≤ 5 %", irr["false_alarm_rate"], 0.05, higher=False),
        )  # fmt: skip
        ch = v["change_of_mind"]
        dropped = ch["engine"]["old_goal_dropped"]["median_steps"]
        add(
            suite, seed, "floor", _check("old goal dropped ≤ 2 steps (median)", dropped, 2.0, False)
        )
        off = ch["engine"]["old_goal_dropped"].get("after_first_step_off_its_paths", {})
        add(
            suite, seed, "evidence",
            _check(EVIDENCE_DROP, off.get("median_steps"), 2.0, higher=False),
        )  # fmt: skip
        shortest = v["by_kind_top1"]["shortest"]
        eng, ide = shortest["engine"]["0.75"]["top1"], shortest.get(IDEAL, {}).get("0.75", {})
        ide_v = ide.get("top1") if ide else None
        aim = None if ide_v is None else 0.9 * ide_v
        add(suite, seed, "aim", _check("shortest: top-1 @75% ≥ 0.9 × ideal", eng, aim))
        ideal_delay = ch.get(IDEAL, {}).get("median_delay_steps")
        add(
            suite, seed, "aim",
            _check(
                "new goal first within 1.5 × ideal's median delay",
                ch["engine"]["median_delay_steps"],
                None if ideal_delay is None else 1.5 * ideal_delay,
                higher=False,
            ),
        )  # fmt: skip
        if IDEAL_UNTOLD in meths:
            ref = "ideal observer, kind not told"
            for cp in CP:
                name = f"{ref}: top-1 @{int(float(cp) * 100)}% ≥ best cost baseline"
                value = top1(meths, IDEAL_UNTOLD, cp)
                best = best_baseline_name(meths, cp)
                se = None if best is None else paired_se(v, {IDEAL_UNTOLD: 1.0, best: -1.0}, cp)
                add(suite, seed, "reference", _check(name, value, best_baseline(meths, cp), se=se))
            drop = ch.get(IDEAL_UNTOLD, {}).get("old_goal_dropped", {}).get("median_steps")
            name = f"{ref}: old goal dropped ≤ 2 steps (median)"
            add(suite, seed, "reference", _check(name, drop, 2.0, higher=False))
            off = ch.get(IDEAL_UNTOLD, {}).get("old_goal_dropped", {})
            off = off.get("after_first_step_off_its_paths", {})
            name = f"{ref}: {EVIDENCE_DROP}"
            add(suite, seed, "reference", _check(name, off.get("median_steps"), 2.0, higher=False))
        for key, label in (("brier", "Brier"), ("log_loss", "log-loss")):
            add(
                suite, seed, "calibration",
                _check(
                    f"{label} @50% below every cost baseline",
                    meths["engine"]["checkpoints"]["0.50"][key],
                    best_baseline(meths, "0.50", key),
                    higher=False,
                ),
            )  # fmt: skip
    return rows


def pooled_reliability(report: dict[str, Any], variant: str, meth: str) -> dict[str, list[float]]:
    """A method's reliability sums added over every generated suite and seed (THÖR apart)."""
    total: dict[str, list[float]] = {}
    for suite, _seed, sec in sections(report):
        v = sec["variants"].get(variant)
        if suite == "thor" or v is None or meth not in v["methods"]:
            continue
        for key, vals in v["methods"][meth]["reliability"].items():
            total[key] = [
                a + b for a, b in zip(total.get(key, [0.0] * len(vals)), vals, strict=True)
            ]
    return total


def expected_calibration_error(bins: dict[str, list[float]]) -> float | None:
    """``Σ_b (n_b / n) |accuracy_b − confidence_b|`` of :func:`pooled_reliability` sums."""
    n = sum(bins.get("count", []))
    if not n:
        return None
    return sum(abs(k - c) for c, k in zip(bins["confidence"], bins["credit"], strict=True)) / float(
        n
    )
