"""Render an evaluation report: Markdown tables, top-1 accuracy per fraction, reliability."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from shared.evaluation import summary
from shared.evaluation.harness import (
    BASELINES,
    CHECKPOINTS,
    IDEAL,
    IDEAL_UNTOLD,
    IDEALS,
    METHOD_LABELS,
    METHODS,
)

ALL_METHODS = (*METHODS, *IDEALS)


def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "never"
    return f"{x:.{digits}f}"


def _margin(row: dict[str, Any]) -> str:
    """``+0.125 ± 0.041``: a check's margin and its standard error (``n/a`` where missing)."""
    if row.get("margin") is None:
        return "n/a"
    text = f"{row['margin']:+.3f}"
    return text if row.get("se") is None else f"{text} ± {row['se']:.3f}"


def _accuracy_table(variants: dict[str, Any]) -> list[str]:
    head = ["method", "variant"] + [f"top-1 @{int(f * 100)}%" for f in CHECKPOINTS]
    head += ["conv. median", "never", "Brier @50%", "log-loss @50%"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for meth in ALL_METHODS:
        for vname, v in variants.items():
            if meth not in v["methods"]:
                continue  # the ideal observer is scored on each variant's own steps
            sc = v["methods"][meth]
            cps = sc["checkpoints"]
            row = [METHOD_LABELS[meth], f"on {vname}'s steps" if meth in IDEALS else vname]
            row += [_num(cps[f"{f:.2f}"]["top1"]) for f in CHECKPOINTS]
            row += [
                _num(sc["convergence"]["median"], 2),
                f"{sc['convergence']['never']}/{sc['n_walks']}",
                _num(cps["0.50"]["brier"]),
                _num(cps["0.50"]["log_loss"]),
            ]
            lines.append("| " + " | ".join(row) + " |")
    return lines


def thor_markdown(section: dict[str, Any]) -> list[str]:
    """The THÖR part of the report."""
    lines = ["## THÖR experiment 1, run 2", ""]
    if "skipped" in section:
        return [*lines, f"Skipped: {section['skipped']}.", ""]
    for vname, v in section["variants"].items():
        d = v["dataset"]
        lines.append(
            f"- `{vname}`: {d['layout']}; {d['segments']} segments, "
            f"{d['dropped_no_goal_within_3.5m']} dropped (no goal within 3.5 m), "
            f"{d['labelled']} labelled, {d['without_steps']} without any step; "
            f"{d['poses']} poses, {d['steps']} steps; "
            f"rejected poses {d['rejected_poses'] or 'none'}"
        )
    lines += ["", *_accuracy_table(section["variants"]), ""]
    return lines


def warehouse_markdown(section: dict[str, Any]) -> list[str]:
    """One generated suite and seed of the report."""
    if "skipped" in section:
        return [f"Skipped: {section['skipped']}.", ""]
    d = section["dataset"]
    walks = ", ".join(f"{n} {k}" for k, n in d["walks"].items())
    lines = [
        f"## Generated walks: `{d.get('suite', 'warehouse')}`, seed {d['seed']}",
        "",
        f"{d['layout']} ({'read from the data dir' if d['from_file'] else 'generated twin'}), "
        f"{len(d['goals'])} goals, seed {d['seed']}: {walks}; {d['poses']} poses.",
        "",
        *(
            [
                "Variants that differ only in THÖR-only settings are not repeated: "
                + ", ".join(f"`{a}` = `{b}`" for a, b in section["same_as"].items())
                + ".",
                "",
            ]
            if section.get("same_as")
            else []
        ),
        "Goal-directed walks (shortest, noisy, suboptimal):",
        "",
        *_accuracy_table(section["variants"]),
        "",
        "Irrational detection (aimless vs goal-directed walks) and change of mind:",
        "",
    ]
    head = [
        "method",
        "variant",
        "AUROC max P(irr)",
        "AUROC final P(irr)",
        "false alarms",
        "aimless detected",
        "change delay median",
        "never",
        "share ≤ 5 steps",
        "old goal dropped: walks",
        "median",
        "share ≤ 5 steps",
        "median from the first step off its paths",
    ]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for meth in ALL_METHODS:
        for vname, v in section["variants"].items():
            if meth not in v["change_of_mind"]:
                continue
            irr = v["irrational"].get(meth)
            ch = v["change_of_mind"][meth]
            row = [METHOD_LABELS[meth], f"on {vname}'s steps" if meth in IDEALS else vname]
            if irr is None:
                row += ["n/a"] * 4
            else:
                row += [
                    _num(irr["auroc_max"]),
                    _num(irr["auroc_final"]),
                    _num(irr["false_alarm_rate"]),
                    _num(irr["detection_rate"]),
                ]
            row += [
                _num(ch["median_delay_steps"], 1),
                f"{ch['never']}/{ch['n_walks']}",
                _num(ch["share_within_5"], 2),
                f"{ch['old_goal_dropped']['n_walks']}/{ch['n_walks']}",
                _num(ch["old_goal_dropped"]["median_steps"], 1),
                _num(ch["old_goal_dropped"]["share_within_5"], 2),
                _num(
                    ch["old_goal_dropped"]
                    .get("after_first_step_off_its_paths", {})
                    .get("median_steps"),
                    1,
                ),
            ]
            lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    return lines


def summary_markdown(report: dict[str, Any], recommended: str | None) -> list[str]:
    """Per suite and seed: top-1 and its share of the ideal observer, calibration; then the
    floors and aims of the recommended variant."""
    head = ["suite", "seed", "method", "variant"]
    head += [f"top-1 @{int(f * 100)}% (share of ideal)" for f in CHECKPOINTS]
    head += ["Brier @50%", "log-loss @50%"]
    lines = ["## Summary per suite and seed", "", "| " + " | ".join(head) + " |"]
    lines.append("|" + "---|" * len(head))
    for suite, seed, sec in summary.sections(report):
        for meth in ALL_METHODS:
            for vi, (vname, v) in enumerate(sec["variants"].items()):
                meths = v["methods"]
                if meth not in meths or (meth in (*BASELINES, "forward") and vi > 0):
                    continue
                label = f"on {vname}'s steps" if meth in IDEALS else vname
                row = [suite, seed, METHOD_LABELS[meth], label]
                for cp in summary.CP:
                    share = summary.share_of_ideal(meths, meth, cp)
                    extra = "" if share is None or meth == IDEAL else f" ({share:.2f})"
                    row.append(_num(summary.top1(meths, meth, cp)) + extra)
                cps = meths[meth]["checkpoints"]["0.50"]
                row += [_num(cps["brier"]), _num(cps["log_loss"])]
                lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    if recommended is None:
        return lines
    lines += [f"## Floors, aims and calibration of `{recommended}`", ""]
    lines += [
        "| suite | seed | kind | check | value | target | margin ± SE | met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.floors_and_aims(report, recommended):
        met = {True: "yes", False: "**no**", None: "n/a"}[r["met"]]
        target = "n/a" if r["target"] is None else _num(r["target"])
        lines.append(
            f"| {r['suite']} | {r['seed']} | {r['kind']} | {r['check']} | "
            f"{_num(r['value'])} | {target} | {_margin(r)} | {met} |"
        )
    lines.append("")
    return lines


def report_markdown(report: dict[str, Any], recommended: str | None = None) -> str:
    """The whole report as Markdown (floors and aims for ``recommended``, when given)."""
    lines = ["# aislesight evaluation results", ""]
    if "thor" in report:
        lines += thor_markdown(report["thor"])
    for seeds in report.get("generated", {}).values():
        for section in seeds.values():
            lines += warehouse_markdown(section)
    if report.get("generated") or "variants" in report.get("thor", {}):
        lines += summary_markdown(report, recommended)
    return "\n".join(lines)


def plot_accuracy(report: dict[str, Any], path: str | Path) -> None:
    """Top-1 accuracy against fraction observed, one panel per suite.

    One solid line per variant for the engine (the first variant thicker); the forward filter
    and the cost baselines of the first variant only (the other variants' are in the tables),
    in grey. One legend below the
    panels, so no line is hidden.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []
    for suite, seed, sec in summary.sections(report):
        if suite == "thor":
            panels.append(("THÖR exp. 1", sec["variants"]))
        elif seed == min(report["generated"][suite]):
            panels.append((f"{suite}, seed {seed}, goal-directed", sec["variants"]))
    if not panels:
        return
    names = list(dict.fromkeys(n for _, variants in panels for n in variants))
    tab20 = plt.get_cmap("tab20")
    palette = [tab20(i) for i in range(20) if i not in (14, 15)]  # greys are the baselines
    cols = min(len(panels), 2)
    n_rows = -(-len(panels) // cols)
    fig, axes2 = plt.subplots(n_rows, cols, figsize=(6.5 * cols, 4.2 * n_rows + 1.5), squeeze=False)
    axes = [list(axes2.ravel())]
    for ax in axes[0][len(panels) :]:
        ax.axis("off")
    baselines = {
        "forward": ("--", "0.35"),
        "cost": (":", "0.2"),
        "cost8": ("-.", "0.2"),
        IDEAL: ("-", "0.0"),
        IDEAL_UNTOLD: ("-", "0.6"),
    }
    for ax, (title, variants) in zip(axes[0], panels, strict=False):
        for vi, (vname, v) in enumerate(variants.items()):
            for meth in ALL_METHODS:
                if (meth != "engine" and vi > 0) or meth not in v["methods"]:
                    continue
                curve = v["methods"][meth]["curve"]
                ys = [float("nan") if y is None else y for y in curve["top1"]]
                style: str = "-"
                colour: Any = palette[names.index(vname) % len(palette)]
                if meth != "engine":
                    style, colour = baselines[meth]
                label = f"{METHOD_LABELS[meth]} [{vname}]" if meth != "engine" else vname
                width = 2.4 if vi == 0 and meth == "engine" else 1.3  # the base variant stands out
                ax.plot(
                    curve["fractions"], ys, style, color=colour, label=label, linewidth=width,
                    zorder=3 if width > 2 else 2,
                )  # fmt: skip
        ax.set_title(title)
        ax.set_xlabel("fraction of the walk observed")
        ax.set_ylabel("top-1 accuracy")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    handles, labels = {}, []
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    ncol = 4
    fig.legend(
        [handles[lab] for lab in labels], labels, loc="lower center", ncol=ncol, fontsize=7,
        title="engine per variant (solid); baselines of the first variant (grey)",
        title_fontsize=7, frameon=False,
    )  # fmt: skip
    rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0.0, min(0.5, (0.045 * rows + 0.04) / n_rows), 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_reliability(report: dict[str, Any], variant: str, path: str | Path) -> None:
    """Reliability diagram of the top-ranked goal over every generated suite and seed: for
    ``variant``'s engine, the cost baselines and the ideal observer, the mean top-1 credit
    against the mean confidence per bin (the four checkpoints pooled), with the bins' counts.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, hist) = plt.subplots(
        2, 1, figsize=(6.0, 7.0), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.plot([0, 1], [0, 1], color="0.7", linewidth=1, label="perfect calibration")
    styles = {
        "engine": ("o-", "C0"),
        "cost": ("s:", "C1"),
        "cost8": ("^-.", "C2"),
        IDEAL: ("d--", "k"),
        IDEAL_UNTOLD: ("v:", "0.45"),
    }
    width = 0.02
    for i, (meth, (style, colour)) in enumerate(styles.items()):
        bins = summary.pooled_reliability(report, variant, meth)
        if not bins:
            continue
        pts = [
            (c / n, k / n, n)
            for c, k, n in zip(bins["confidence"], bins["credit"], bins["count"], strict=True)
            if n > 0
        ]
        ece = summary.expected_calibration_error(bins)
        name = METHOD_LABELS[meth] + (f" [{variant}]" if meth == "engine" else "")
        ax.plot(
            [p[0] for p in pts], [p[1] for p in pts], style, color=colour,
            label=f"{name} (ECE {ece:.3f})",
        )  # fmt: skip
        shift = (i - (len(styles) - 1) / 2) * width
        centres = [(j + 0.5) / len(bins["count"]) + shift for j in range(len(bins["count"]))]
        hist.bar(centres, bins["count"], width=width, color=colour)
    ax.set_ylabel("top-1 accuracy (ties split)")
    ax.set_title("reliability of the top-ranked goal, generated suites, all seeds")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    hist.set_xlabel("probability of the top-ranked goal")
    hist.set_ylabel("estimates")
    hist.set_yscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
