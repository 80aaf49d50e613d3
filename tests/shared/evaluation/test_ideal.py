"""The human-looking walk process and the ideal observer that inverts it exactly."""

import itertools
import math
from collections import Counter, defaultdict

import numpy as np
import pytest

from shared.core.generator import warehouse_layout
from shared.core.layout import Layout
from shared.evaluation.harness import Walk
from shared.evaluation.ideal import IdealObserver
from shared.evaluation.summary import floors_and_aims
from shared.evaluation.synthetic import (
    WalkConfig,
    WalkGenerator,
    headings,
    move_probabilities,
    pick_goals,
    switch_probabilities,
)


@pytest.fixture(scope="module")
def tiny() -> Layout:
    lay = warehouse_layout(2, 1, 2, 1, 1, 1, 1, seed=0)
    return Layout("tiny", lay.free, pick_goals(np.array(lay.free), 3, seed=2))


def test_rule_keeps_a_gaining_direction_and_draws_otherwise() -> None:
    gain = np.array([[1, 0, 0, 1, 1, 0, 0, 0]], dtype=bool)
    free = np.ones((1, 8), dtype=bool)
    assert move_probabilities(gain, free, np.array([3]))[0].tolist() == [0, 0, 0, 1, 0, 0, 0, 0]
    drawn = move_probabilities(gain, free, np.array([1]))[0]
    assert drawn == pytest.approx([1 / 3, 0, 0, 1 / 3, 1 / 3, 0, 0, 0])
    detour = move_probabilities(gain, free, np.array([-1]), detour_p=0.5)[0]
    assert detour.sum() == pytest.approx(1.0) and detour[1] == pytest.approx(0.5 / 5)
    assert not move_probabilities(np.zeros((1, 8), bool), free, np.array([0])).any()


def test_switch_index_distribution() -> None:
    p = switch_probabilities(10, (0.35, 0.6))
    assert p.sum() == pytest.approx(1.0)
    assert p[4] == pytest.approx(0.1 / 0.25) and p[6] == pytest.approx(0.05 / 0.25)
    assert p[3] == 0.0 and p[7] == 0.0


def test_heading_turns_through_intermediate_headings() -> None:
    h = headings([(0, 0), (1, 0), (1, 1), (1, 2), (1, 3), (1, 2), (1, 1), (1, 0)])
    deg = [round(math.degrees(a)) % 360 for a in h]
    assert deg == [0, 0, 45, 90, 90, 135, 180, 225]  # reversal: counter-clockwise, 45° a pose


def test_walks_are_human_looking_shortest_paths(tiny: Layout) -> None:
    cfg = WalkConfig(n_per_kind=6, n_change=6, n_aimless=2, aimless_steps=8, min_distance=4)
    gen = WalkGenerator(tiny, cfg, seed=1)
    walks = gen.walks()
    assert [w.poses for w in walks] == [w.poses for w in WalkGenerator(tiny, cfg, 1).walks()]
    pr = gen.process
    for w in walks:
        cells = [(math.floor(p.x_m), math.floor(p.y_m)) for p in w.poses]
        assert all(
            max(abs(a[0] - b[0]), abs(a[1] - b[1])) <= 1 for a, b in itertools.pairwise(cells)
        )
        if w.kind == "shortest":
            assert w.true_goal is not None and cells[-1] == tiny.goals[w.true_goal].cell
            start = int(tiny.cell_index[cells[0][1], cells[0][0]])
            assert len(cells) - 1 == pr.n_moves(w.true_goal, start)
        if w.kind == "change":
            assert w.first_goal != w.true_goal and w.switch_pose is not None


def _prefix(walk: Walk, n: int) -> tuple[tuple[int, int], ...]:
    cells = [(math.floor(p.x_m), math.floor(p.y_m)) for p in walk.poses]
    out = [cells[0]]
    for c in cells[1:]:
        if c != out[-1]:
            out.append(c)
    return tuple(out[: n + 1])


def test_ideal_posterior_matches_the_frequencies_of_the_process(tiny: Layout) -> None:
    """Monte Carlo: among many walks drawn by the generator that share a prefix, the goals'
    frequencies are the observer's posterior after that prefix (shortest and change walks)."""
    cfg = WalkConfig(min_distance=4)
    gen = WalkGenerator(tiny, cfg, seed=5)
    obs = IdealObserver(tiny, cfg)
    n_goals = len(tiny.goals)
    groups: dict[tuple, Counter[int]] = defaultdict(Counter)
    walks: dict[tuple, Walk] = {}
    for _ in range(6000):
        g = int(gen.rng.integers(n_goals))
        w = Walk("s", "shortest", gen._poses(gen.shortest(g)), g)
        key = ("shortest", _prefix(w, 2))
        groups[key][g] += 1
        walks.setdefault(key, w)
        a = int(gen.rng.integers(n_goals))
        cells, switch, b = gen.change(a)
        w = Walk("c", "change", gen._poses(cells), b, a, switch)
        t = 4
        key = ("change", _prefix(w, t))
        groups[key][a if switch - 1 >= t else b] += 1
        walks.setdefault(key, w)
    checked = 0
    for key, counts in groups.items():
        n = sum(counts.values())
        if n < 150 or len(key[1]) < (3 if key[0] == "shortest" else 5):
            continue
        w = walks[key]
        cells, prefix = obs.cells_of(w)
        pose = int(np.flatnonzero(prefix == len(key[1]) - 1)[0])
        post = obs.goal_posterior(w)[pose]
        freq = np.array([counts[g] / n for g in range(n_goals)])
        tol = 4.0 * np.sqrt(post * (1.0 - post) / n) + 0.01
        assert np.all(np.abs(post - freq) <= tol), (key, post, freq)
        checked += 1
    assert checked >= 4


def test_floors_and_aims_on_a_hand_made_report() -> None:
    def meth(top: float, brier: float = 0.5) -> dict:
        cp = {"top1": top, "brier": brier, "log_loss": 1.0}
        return {"checkpoints": {k: cp for k in ("0.25", "0.50", "0.75", "1.00")}}

    methods = {
        "engine": meth(0.8, 0.4),
        "cost": meth(0.5),
        "cost8": meth(0.6),
        "ideal": meth(0.9),
        "ideal_untold": meth(0.55),
    }
    variant = {
        "methods": methods,
        "irrational": {"engine": {"auroc_max": 0.97, "false_alarm_rate": 0.1}},
        "change_of_mind": {
            "engine": {"median_delay_steps": 6.0, "old_goal_dropped": {"median_steps": None}},
            "ideal": {"median_delay_steps": 5.0},
            "ideal_untold": {"old_goal_dropped": {"median_steps": 1.0}},
        },
        "by_kind_top1": {
            "shortest": {"engine": {"0.75": {"top1": 0.85}}, "ideal": {"0.75": {"top1": 1.0}}}
        },
    }
    report = {"generated": {"maze": {"0": {"variants": {"p": variant}}}}}
    rows = {r["check"]: r for r in floors_and_aims(report, "p")}
    assert rows["top-1 @50% ≥ best cost baseline"]["met"] is True
    assert rows["top-1 @50% ≥ half-way to the ideal observer"]["target"] == pytest.approx(0.75)
    assert rows["false alarms ≤ 5 %"]["met"] is False
    assert rows["old goal dropped ≤ 2 steps (median)"]["met"] is False  # never
    assert rows["shortest: top-1 @75% ≥ 0.9 × ideal"]["met"] is False
    assert rows["new goal first within 1.5 × ideal's median delay"]["met"] is True
    assert rows["Brier @50% below every cost baseline"]["met"] is True
    ref = "ideal observer, kind not told: "
    assert rows[ref + "top-1 @50% ≥ best cost baseline"]["met"] is False  # 0.55 < 0.6
    assert rows[ref + "top-1 @50% ≥ best cost baseline"]["kind"] == "reference"
    assert rows[ref + "old goal dropped ≤ 2 steps (median)"]["met"] is True


def _walk_of(gen: WalkGenerator, kind: str, goal: int) -> Walk:
    if kind == "change":
        cells, switch, b = gen.change(goal)
        return Walk("c", "change", gen._poses(cells), b, goal, switch)
    cells = {"shortest": gen.shortest, "noisy": gen.noisy, "suboptimal": gen.suboptimal}[kind](goal)
    noise = (gen.cfg.noisy_pos_sigma_m, gen.cfg.noisy_heading_sigma_deg)
    return Walk(kind[0], kind, gen._poses(cells, noise if kind == "noisy" else None), goal)


def test_untold_posterior_with_one_kind_is_the_told_posterior(tiny: Layout) -> None:
    """Told a single kind through the prior, the observer that is not told the kind is the one
    that is: the stands and the pose noise say nothing about the goal."""
    cfg = WalkConfig(min_distance=4)
    gen = WalkGenerator(tiny, cfg, seed=3)
    obs = IdealObserver(tiny, cfg)
    for kind in ("shortest", "noisy", "suboptimal", "change"):
        for g in range(len(tiny.goals)):
            w = _walk_of(gen, kind, g)
            told = obs.goal_posterior(w)
            untold = obs.untold_posterior(w, {kind: 1.0})
            assert untold.shape == told.shape
            np.testing.assert_allclose(untold, told, atol=1e-9)


def test_untold_posterior_reads_the_kind_from_the_poses(tiny: Layout) -> None:
    """A pause rules out every kind but ``noisy``, and the noisier poses of a ``noisy`` walk
    say which kind it is: the observer not told the kind then agrees with the one told it."""
    cfg = WalkConfig(min_distance=4, pause_p=0.5)
    gen = WalkGenerator(tiny, cfg, seed=4)
    obs = IdealObserver(tiny, cfg)
    w = _walk_of(gen, "noisy", 0)
    assert obs.kind_prior() == pytest.approx(
        {k: 0.25 for k in ("shortest", "noisy", "suboptimal", "change")}
    )
    np.testing.assert_allclose(obs.untold_posterior(w)[-1], obs.goal_posterior(w)[-1], atol=1e-6)
    with pytest.raises(ValueError, match="no kind"):
        obs.untold_posterior(w, {"change": 0.0})


def test_untold_posterior_matches_the_frequencies_of_the_mixture(tiny: Layout) -> None:
    """Monte Carlo: walks of every goal-directed kind drawn in the configuration's shares; among
    those that share their first poses' cells, the frequencies of the goal the walker is heading
    for at the last of them are the posterior of the observer not told the kind. The noisy
    walks' pose noise is the others' here, so that the cells say all."""
    cfg = WalkConfig(
        min_distance=4, noisy_pos_sigma_m=0.1, noisy_heading_sigma_deg=8.0, pause_p=0.3
    )
    gen = WalkGenerator(tiny, cfg, seed=6)
    obs = IdealObserver(tiny, cfg)
    n_goals = len(tiny.goals)
    kinds = ("shortest", "noisy", "suboptimal", "change")
    poses = 5
    groups: dict[tuple, Counter[int]] = defaultdict(Counter)
    walks: dict[tuple, Walk] = {}
    for _ in range(16000):
        kind = kinds[int(gen.rng.integers(len(kinds)))]
        w = _walk_of(gen, kind, int(gen.rng.integers(n_goals)))
        if len(w.poses) < poses:
            continue
        key = tuple((math.floor(p.x_m), math.floor(p.y_m)) for p in w.poses[:poses])
        now = w.true_goal
        if w.kind == "change" and w.switch_pose is not None and w.switch_pose > poses - 1:
            now = w.first_goal
        assert now is not None
        groups[key][now] += 1
        walks.setdefault(key, w)
    checked = 0
    for key, counts in groups.items():
        n = sum(counts.values())
        if n < 150:
            continue
        post = obs.untold_posterior(walks[key])[poses - 1]
        freq = np.array([counts[g] / n for g in range(n_goals)])
        tol = 4.0 * np.sqrt(post * (1.0 - post) / n) + 0.01
        assert np.all(np.abs(post - freq) <= tol), (key, post, freq)
        checked += 1
    assert checked >= 4
