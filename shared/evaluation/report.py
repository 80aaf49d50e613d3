"""Render an evaluation report: Markdown tables and a PNG of top-1 accuracy per fraction."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from shared.evaluation.harness import CHECKPOINTS, METHOD_LABELS, METHODS


def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "never"
    return f"{x:.{digits}f}"


def _accuracy_table(variants: dict[str, Any]) -> list[str]:
    head = ["method", "variant"] + [f"top-1 @{int(f * 100)}%" for f in CHECKPOINTS]
    head += ["conv. median", "never", "Brier @50%", "log-loss @50%"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for meth in METHODS:
        for vname, v in variants.items():
            sc = v["methods"][meth]
            cps = sc["checkpoints"]
            row = [METHOD_LABELS[meth], vname]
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
    """The warehouse part of the report."""
    d = section["dataset"]
    walks = ", ".join(f"{n} {k}" for k, n in d["walks"].items())
    lines = [
        "## Synthetic walks on the Moving AI warehouse",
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
    ]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for meth in METHODS:
        for vname, v in section["variants"].items():
            irr = v["irrational"].get(meth)
            ch = v["change_of_mind"][meth]
            row = [METHOD_LABELS[meth], vname]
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
            ]
            lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    return lines


def report_markdown(report: dict[str, Any]) -> str:
    """The whole report as Markdown."""
    lines = ["# aislesight evaluation results", ""]
    if "thor" in report:
        lines += thor_markdown(report["thor"])
    if "warehouse" in report:
        lines += warehouse_markdown(report["warehouse"])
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
    if "thor" in report and "variants" in report["thor"]:
        panels.append(("THÖR exp. 1", report["thor"]["variants"]))
    if "warehouse" in report:
        panels.append(("warehouse, goal-directed walks", report["warehouse"]["variants"]))
    if not panels:
        return
    names = list(dict.fromkeys(n for _, variants in panels for n in variants))
    tab20 = plt.get_cmap("tab20")
    palette = [tab20(i) for i in range(20) if i not in (14, 15)]  # greys are the baselines
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.5), squeeze=False)
    baselines = {"forward": ("--", "0.35"), "cost": (":", "0.2"), "cost8": ("-.", "0.2")}
    for ax, (title, variants) in zip(axes[0], panels, strict=True):
        for vi, (vname, v) in enumerate(variants.items()):
            for meth in METHODS:
                if meth != "engine" and vi > 0:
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
    fig.tight_layout(rect=(0.0, min(0.5, 0.045 * rows + 0.04), 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
