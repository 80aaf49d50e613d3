"""``aislesight evaluate``: score the recogniser, two baselines and two ideal observers (told
the walk's kind, and not told it) on THÖR and on generated walks (Moving AI warehouses and a
maze).

Writes ``results.md`` (tables, the summary per suite and seed, the floors and aims),
``results.json`` (every number), ``accuracy.png`` (top-1 accuracy against fraction observed)
and ``reliability.png`` (reliability diagram) into ``--out``, and prints the tables. See
``docs/evaluation.md`` for the metrics and the data.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from services.cli.output import write_atomically
from shared.evaluation.harness import Settings, apply_overrides, make_builder
from shared.evaluation.report import plot_accuracy, plot_reliability, report_markdown
from shared.evaluation.suite import (
    GENERATED_SUITES,
    default_data_dir,
    evaluate_thor,
    evaluate_warehouse,
)
from shared.evaluation.synthetic import WalkConfig


def add_parser(sub: Any) -> None:
    """Register the sub-command."""
    p = sub.add_parser(
        "evaluate",
        help="measure top-1 accuracy, calibration, change of mind and irrational detection",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="settings (--set, --variant): any field of ModelParams (fov_deg, gamma, eps_r, "
        "vision_range_m, slip_eps, ...), HmmParams (goal_stay, window, phi_threshold, ...; "
        "extensions, off by default: goal_switch, observation_gain, emission_power, "
        "stay_holds_belief, inference=forward) or TrackingParams "
        "(stay_after_s, cell_hysteresis, min_motion_m, ...), plus cell_size_m (THÖR map "
        "import, default 0.5), heading (THÖR: motion or given, default motion) and beta "
        "(cost-based baseline, per cell, default 0.1).",
    )
    p.add_argument(
        "suite",
        choices=("thor", *GENERATED_SUITES, "generated", "all"),
        help="what to evaluate: THÖR, one generated suite, every generated suite, or all",
    )
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="data folder with thor/ and maps/movingai/ (default: $AISLESIGHT_DATA_DIR or "
        "shared/data beside the repository)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/evaluation"), help="output folder (out/evaluation)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a setting of the base variant (repeatable); the base is then 'custom'",
    )
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="NAME:KEY=VALUE[,KEY=VALUE...]",
        help="also evaluate a named variant: the base with these changes (repeatable)",
    )
    p.add_argument(
        "--seed",
        dest="seeds",
        type=int,
        action="append",
        default=None,
        help="seed of the generated goals and walks (repeatable; default 0)",
    )
    p.add_argument(
        "--recommended",
        default=None,
        metavar="NAME",
        help="the variant whose floors and aims are checked (default: 'planning' if given, "
        "else the base)",
    )
    p.add_argument(
        "--walks", type=int, default=40, help="warehouse walks per goal-directed kind (40)"
    )
    p.add_argument("--cache-dir", type=Path, default=None, help="policy cache (default: none)")
    p.set_defaults(run=run)


def _pairs(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"expected KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def parse_variants(overrides: list[str], variants: list[str]) -> dict[str, Settings]:
    """The named settings to evaluate: the base first, then each ``--variant``.

    Raises:
        ValueError: on a malformed item or an unknown setting.
    """
    base_changes = _pairs(overrides)
    base = apply_overrides(Settings(), base_changes)
    out = {("custom" if base_changes else "defaults"): base}
    for spec in variants:
        name, sep, body = spec.partition(":")
        if not sep or not name.strip():
            raise ValueError(f"expected NAME:KEY=VALUE[,KEY=VALUE...], got {spec!r}")
        out[name.strip()] = apply_overrides(base, _pairs([b for b in body.split(",") if b]))
    return out


def run(args: argparse.Namespace) -> int:
    """Execute ``evaluate``; returns the exit status."""
    try:
        variants = parse_variants(args.overrides, args.variant)
    except ValueError as exc:
        print(f"aislesight evaluate: {exc}", file=sys.stderr)
        return 2
    data_dir = args.data_dir or default_data_dir()
    build = make_builder(args.cache_dir)
    start = time.perf_counter()
    report: dict[str, Any] = {"data_dir_found": data_dir.is_dir()}
    if args.suite in ("thor", "all"):
        report["thor"] = evaluate_thor(data_dir, variants, build)
        if "skipped" in report["thor"]:
            print(
                f"aislesight evaluate: THÖR skipped: {report['thor']['skipped']}", file=sys.stderr
            )
    if args.suite in GENERATED_SUITES:
        suites: tuple[str, ...] = (args.suite,)
    elif args.suite in ("generated", "all"):
        suites = tuple(GENERATED_SUITES)
    else:
        suites = ()
    cfg = WalkConfig(n_per_kind=args.walks)
    for suite in suites:
        report.setdefault("generated", {})[suite] = {}
        for seed in args.seeds or [0]:
            print(f"aislesight evaluate: {suite}, seed {seed}", file=sys.stderr)
            section = evaluate_warehouse(data_dir, variants, build, seed, cfg, suite=suite)
            if "skipped" in section:
                print(
                    f"aislesight evaluate: {suite} skipped: {section['skipped']}", file=sys.stderr
                )
            report["generated"][suite][str(seed)] = section
    report["seconds"] = time.perf_counter() - start
    recommended = args.recommended or (
        "planning" if "planning" in variants else next(iter(variants))
    )
    report["recommended"] = recommended
    args.out.mkdir(parents=True, exist_ok=True)
    text = report_markdown(report, recommended)
    as_json = json.dumps(report, indent=1) + "\n"
    write_atomically(args.out / "results.md", lambda t: t.write_text(text + "\n", "utf-8"))
    write_atomically(args.out / "results.json", lambda t: t.write_text(as_json, "utf-8"))
    write_atomically(args.out / "accuracy.png", lambda t: plot_accuracy(report, t))
    if report.get("generated"):
        write_atomically(
            args.out / "reliability.png", lambda t: plot_reliability(report, recommended, t)
        )
    print(text)
    print(f"written to {args.out} in {report['seconds']:.1f} s", file=sys.stderr)
    return 0
