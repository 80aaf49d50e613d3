"""Figures: the map with the walked path, and the desire probabilities over the steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.core.hmm import viterbi_path
from shared.core.intent import Estimate, IntentModel

GOAL_COLOURS = (
    "#1f77b4",
    "#2ca02c",
    "#d4a017",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#ff7f0e",
    "#7f7f7f",
)
UNKNOWN_COLOUR = "black"
IRRATIONAL_COLOUR = "red"


def state_colours(n_goals: int) -> list[str]:
    """Colour of every hidden state: goals (cycled), unknown black, irrational red."""
    return [GOAL_COLOURS[i % len(GOAL_COLOURS)] for i in range(n_goals)] + [
        UNKNOWN_COLOUR,
        IRRATIONAL_COLOUR,
    ]


def plot_replay(
    model: IntentModel, estimates: list[Estimate], path: str | Path, title: str = ""
) -> None:
    """Write a PNG: map with the path (left) and probabilities per step (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    layout = model.layout
    colours = state_colours(len(layout.goals))
    fig, (ax_map, ax_p) = plt.subplots(
        1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1, 1.4]}
    )
    ax_map.imshow(
        np.where(layout.free, 0.93, 0.1),
        cmap="gray",
        vmin=0,
        vmax=1,
        origin="lower",
        extent=(-0.5, layout.width - 0.5, -0.5, layout.height - 0.5),
    )
    for i, goal in enumerate(layout.goals):
        ax_map.add_patch(
            Rectangle((goal.cell[0] - 0.5, goal.cell[1] - 0.5), 1, 1, color=colours[i])
        )
        ax_map.annotate(goal.id, goal.cell, ha="center", va="center", fontsize=7, color="white")
    if estimates:
        xs = [e.motion.cell[0] for e in estimates] + [estimates[-1].motion.next_cell[0]]
        ys = [e.motion.cell[1] for e in estimates] + [estimates[-1].motion.next_cell[1]]
        ax_map.plot(xs, ys, "-", color="tab:red", lw=1.5)
        ks = np.array([e.motion.heading for e in estimates]) * np.pi / 4
        ax_map.quiver(
            xs[:-1],
            ys[:-1],
            np.cos(ks),
            np.sin(ks),
            angles="xy",
            scale_units="xy",
            scale=2.2,
            width=0.004,
            color="tab:red",
        )
        ax_map.plot(xs[0], ys[0], "o", color="tab:green", ms=8)
    ax_map.set_title("layout and path")
    ax_map.set_xlabel("x (cells)")
    ax_map.set_ylabel("y (cells)")
    steps = [e.step for e in estimates]
    probs = np.array([e.probabilities for e in estimates]) if estimates else np.zeros((0, 1))
    for i, name in enumerate(model.state_names):
        if estimates:
            ax_p.plot(steps, probs[:, i], "-o", ms=3, color=colours[i], label=f"P({name})")
    if estimates:
        best = viterbi_path([e.backpointer for e in estimates], estimates[-1].probabilities)
        ax_p.scatter(
            steps,
            [-0.06] * len(steps),
            c=[colours[s] for s in best],
            marker="s",
            s=14,
            label="Viterbi sequence",
        )
    ax_p.set_ylim(-0.1, 1.02)
    ax_p.set_xlabel("step")
    ax_p.set_ylabel("probability")
    ax_p.set_title("desire estimates")
    ax_p.grid(alpha=0.3)
    ax_p.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
