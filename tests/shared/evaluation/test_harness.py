"""The evaluation harness, walk generation, THÖR labelling and the report, on tiny maps."""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from services.cli.evaluate_cmd import parse_variants
from shared.core.generator import warehouse_layout
from shared.core.intent import IntentModel
from shared.core.layout import Layout
from shared.core.motion import Pose
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.evaluation.harness import Settings, Walk, apply_overrides, goal_scores, run_walk
from shared.evaluation.report import plot_accuracy, plot_reliability, report_markdown
from shared.evaluation.suite import default_data_dir, evaluate_thor, evaluate_warehouse
from shared.evaluation.synthetic import WalkConfig, WalkGenerator, pick_goals
from shared.evaluation.thor import ThorRow, label_segments, load_thor, thor_available
from tests.helpers import layout_from_rows

ROWS = ["........", ".##..##.", "........", ".##..##.", "........"]
LAY = layout_from_rows(ROWS, {"east": (7, 2), "west": (0, 2)})


@pytest.fixture(scope="module")
def model() -> IntentModel:
    return IntentModel(LAY, build_policy(LAY, ModelParams()))


def straight_east(y: float = 2.5) -> tuple[Pose, ...]:
    return tuple(Pose(float(i), 0.5 + i, y, 0.0) for i in range(8))


def test_run_walk_scores_all_methods_on_the_same_steps(model: IntentModel) -> None:
    run = run_walk(model, Walk("w", "shortest", straight_east(), 0))
    assert run.n_steps == 7
    assert {k: v.shape for k, v in run.probs.items()} == {
        "engine": (7, 2),
        "forward": (7, 2),
        "cost": (7, 2),
        "cost8": (7, 2),
    }
    for probs in run.probs.values():
        assert probs.sum(axis=1) == pytest.approx(np.ones(7))
        assert int(np.argmax(probs[-1])) == 0  # walking east, east goal first at the end
    assert not run.rejections
    scores = goal_scores([run], "cost")
    assert scores["checkpoints"]["1.00"]["top1"] == 1.0
    assert scores["n_walks"] == 1


def test_pose_in_a_rack_is_counted_and_skipped(model: IntentModel) -> None:
    poses = list(straight_east())
    poses.insert(2, Pose(1.7, 1.5, 3.5, 0.0))  # cell (1, 3) is a rack
    run = run_walk(model, Walk("w", "thor", tuple(poses), 0))
    assert run.rejections == {"in_rack": 1}
    assert run.n_steps == 7


def test_walk_without_steps_is_left_out(model: IntentModel) -> None:
    run = run_walk(model, Walk("w", "thor", (Pose(0.0, 0.5, 2.5, None),), 0))
    assert run.n_steps == 0
    assert goal_scores([run], "engine")["n_walks"] == 0


def test_switch_row_is_the_first_step_revealed_after_the_switch(model: IntentModel) -> None:
    run = run_walk(model, Walk("w", "change", straight_east(), 0, first_goal=1, switch_pose=3))
    assert run.switch_row == 2  # poses 1, 2 give steps 0, 1; pose 3 gives step 2


def test_overrides_and_variants() -> None:
    s = apply_overrides(Settings(), {"gamma": "0.99", "stay_after_s": "0.8", "heading": "given"})
    assert s.model.gamma == 0.99 and s.tracking.stay_after_s == 0.8 and s.heading == "given"
    assert apply_overrides(Settings(), {"vision_range_m": "none"}).model.vision_range_m is None
    with pytest.raises(ValueError, match="unknown setting"):
        apply_overrides(Settings(), {"nope": "1"})
    ext = apply_overrides(
        Settings(),
        {
            "stay_holds_belief": "true",
            "observation_gain": "2",
            "goal_stay": "0.7",
            "goal_switch": "0.1",
        },
    )
    assert ext.hmm.stay_holds_belief is True and ext.hmm.observation_gain == 2.0
    assert ext.hmm.goal_switch == 0.1 and ext.hmm.goal_stay == 0.7
    v = parse_variants(["fov_deg=180"], ["wide:gamma=0.99,eps_r=2"])
    assert list(v) == ["custom", "wide"]
    assert v["wide"].model.fov_deg == 180 and v["wide"].model.eps_r == 2.0
    assert list(parse_variants([], [])) == ["defaults"]


@pytest.fixture(scope="module")
def small_warehouse() -> Layout:
    lay = warehouse_layout(2, 2, 4, 2, 2, 2, 1, seed=0)
    return Layout("small", lay.free, pick_goals(np.array(lay.free), 3, seed=1))


def test_generated_walks_are_deterministic_and_end_on_their_goal(small_warehouse: Layout) -> None:
    cfg = WalkConfig(n_per_kind=3, n_change=3, n_aimless=3, aimless_steps=10, min_distance=5)
    walks = WalkGenerator(small_warehouse, cfg, seed=3).walks()
    again = WalkGenerator(small_warehouse, cfg, seed=3).walks()
    assert [w.poses for w in walks] == [w.poses for w in again]
    assert [w.kind for w in walks].count("aimless") == 3
    free = np.array(small_warehouse.free)
    for w in walks:
        cells = [(math.floor(p.x_m), math.floor(p.y_m)) for p in w.poses]
        assert all(free[y, x] for x, y in cells), w.id
        assert all(
            max(abs(a[0] - b[0]), abs(a[1] - b[1])) <= 1 for a, b in itertools.pairwise(cells)
        ), w.id
        if w.true_goal is not None:
            assert cells[-1] == small_warehouse.goals[w.true_goal].cell, w.id


def test_warehouse_suite_and_report(small_warehouse: Layout, tmp_path: Path) -> None:
    cfg = WalkConfig(n_per_kind=2, n_change=2, n_aimless=4, aimless_steps=12, min_distance=5)
    variants = parse_variants([], ["g99:gamma=0.99"])
    section = evaluate_warehouse(
        tmp_path, variants, build_policy, seed=0, cfg=cfg, layout=small_warehouse
    )
    assert section["dataset"]["walks"]["aimless"] == 4
    v = section["variants"]["defaults"]
    assert v["methods"]["engine"]["n_walks"] == 6
    assert v["methods"]["ideal"]["n_walks"] == 6
    assert v["methods"]["ideal_untold"]["n_walks"] == 6
    assert "old_goal_dropped" in v["change_of_mind"]["ideal_untold"]
    assert 0.0 <= v["irrational"]["engine"]["auroc_max"] <= 1.0
    assert "cost" not in v["irrational"]
    assert "skipped" in evaluate_warehouse(tmp_path, variants, build_policy, suite="maze")
    report = {
        "generated": {"small": {"0": section}},
        "thor": evaluate_thor(tmp_path, variants, build_policy),
    }
    assert "not found" in report["thor"]["skipped"]
    text = report_markdown(report, "g99")
    assert (
        "Skipped" in text
        and "| engine | g99 |" in text
        and "| ideal observer | on g99's steps |" in text
        and "| ideal observer, kind not told | on g99's steps |" in text
        and "| reference | ideal observer, kind not told: old goal dropped" in text
        and "| evidence | old goal dropped ≤ 2 steps after the first step off" in text
        and "| margin ± SE |" in text
    )
    assert " ± " in text.split("Floors, aims and calibration")[1]  # the top-1 checks have one
    assert "Floors, aims and calibration of `g99`" in text
    json.dumps(report)
    plot_accuracy(report, tmp_path / "a.png")
    assert (tmp_path / "a.png").stat().st_size > 1000
    plot_reliability(report, "g99", tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 1000


def row(t: float, pid: str, x: float, y: float, speed: float = 1.0) -> ThorRow:
    return ThorRow(t, pid, x, y, speed, 0.5)


def test_thor_labelling_rule() -> None:
    goals = [("G1", 0.0, 0.0), ("G2", 10.0, 0.0)]
    rows = [
        row(0.0, "a", 5.0, 0.0),
        row(0.4, "a", 8.0, 0.0, 0.0),  # 2 m from G2
        row(0.0, "b", 5.0, 0.0),
        row(0.4, "b", 5.0, 4.0),  # 6.4 m from either
        row(0.0, "c", 3.0, 0.0),  # 3 m from G1
    ]
    segs = label_segments(rows, goals, ("G1", "G2"), heading="given")
    assert segs.n_segments == 3 and segs.dropped == ("b",)
    assert [(w.id, w.true_goal) for w in segs.walks] == [("thor-a", 1), ("thor-c", 0)]
    assert [p.heading_rad for p in segs.walks[0].poses] == [0.5, None]  # none when standing
    motion = label_segments(rows, goals, ("G1", "G2"))
    assert all(p.heading_rad is None for w in motion.walks for p in w.poses)


def test_real_thor_segments_load() -> None:
    thor_dir = default_data_dir() / "thor"
    reason = thor_available(thor_dir)
    if reason is not None:
        pytest.skip(f"real data not available: {reason} (set AISLESIGHT_DATA_DIR)")
    imported, segs = load_thor(thor_dir)
    assert imported.layout.cell_size_m == 0.5 and len(imported.layout.goals) == 5
    assert 0 < len(segs.walks) <= segs.n_segments
    assert len(segs.walks) + len(segs.dropped) == segs.n_segments


def test_change_scores_on_a_hand_made_walk() -> None:
    """Old goal 0, new goal 1, switch at row 1: goal 0 stops being first at row 2 (a tie is
    not first), goal 1 is first from row 3 on; delays 1 and 2 steps. The drop of the old goal
    counts only where it was first before the switch (not in the second walk)."""
    from collections import Counter

    from shared.evaluation.harness import WalkRun, change_scores

    probs = np.array([[0.8, 0.2], [0.7, 0.3], [0.5, 0.5], [0.3, 0.7], [0.2, 0.8]])
    walk = Walk("c", "change", (), true_goal=1, first_goal=0, switch_pose=0)
    run = WalkRun(walk, {"engine": probs}, {}, {}, Counter(), switch_row=1)
    never = WalkRun(walk, {"engine": probs[:, ::-1].copy()}, {}, {}, Counter(), switch_row=1)
    scores = change_scores([run, never], "engine")
    assert scores["delays"] == [2.0, None]
    assert scores["old_goal_dropped"]["delays"] == [1.0]
    assert scores["old_goal_dropped"]["n_walks"] == 1
    assert scores["old_goal_dropped"]["share_within_5"] == 1.0
    assert scores["never"] == 1 and scores["old_goal_dropped"]["never"] == 0


def test_the_documented_evaluation_command_parses() -> None:
    """The commands in docs/evaluation.md name only valid settings: the one at the top runs the
    three profiles over several seeds, and the variant sweep's 8-connected variants set what
    their names say."""
    import re

    doc = (Path(__file__).resolve().parents[3] / "docs" / "evaluation.md").read_text()
    blocks = doc.split("```")[1::2]
    top = parse_variants([], re.findall(r"--variant (\S+)", blocks[0]))
    assert "aislesight evaluate all" in blocks[0] and blocks[0].count("--seed") >= 3
    assert top["planning"].hmm.inference == "planning" and top["open-floor"].hmm.window == 8
    block = next(b for b in blocks if "--variant c8:" in b)
    assert "aislesight evaluate all" in block
    variants = re.findall(r"--variant (\S+)", block)
    parsed = parse_variants([], variants)
    assert len(parsed) == len(variants) + 1 and "defaults" in parsed
    assert parsed["c8"].model.connectivity == 8
    floor = parsed["open-floor"]
    assert (floor.model.connectivity, floor.hmm.window, floor.hmm.phi_threshold) == (8, 8, 0.6)
    assert floor.tracking.heading_hysteresis_deg == 20 and floor.hmm.inference == "viterbi"
    assert parsed["open-floor-fwd"].hmm.inference == "forward"


def test_the_recommended_open_floor_model_section_is_the_measured_variant() -> None:
    """The layout-file ``model`` snippet shown for open floors sets exactly the variant whose
    figures docs/evaluation.md reports."""
    import re

    from shared.layout_file import parse_layout_json

    doc = (Path(__file__).resolve().parents[3] / "docs" / "evaluation.md").read_text()
    snippets = [b.split("\n", 1)[1] for b in doc.split("```")[1::2] if b.startswith("json")]
    shown = [s for s in snippets if '"window": 8' in s]
    assert len(shown) == 1
    model = json.loads("{" + shown[0].strip() + "}")["model"]
    text = json.dumps({"name": "t", "grid": ["..."], "goals": [{"id": "g", "cell": [2, 0]}]})
    loaded = parse_layout_json(text[:-1] + ', "model": ' + json.dumps(model) + "}")
    measured = parse_variants([], [re.findall(r"--variant (open-floor:\S+)", doc)[0]])
    v = measured["open-floor"]
    assert (loaded.model, loaded.hmm, loaded.tracking) == (v.model, v.hmm, v.tracking)


def test_the_builder_gives_the_stored_tables_with_or_without_a_cache(tmp_path: Path) -> None:
    from shared.core.params import ModelParams
    from shared.evaluation.harness import make_builder
    from tests.helpers import layout_from_rows

    lay = layout_from_rows(["....", ".#..", "...."], {"a": (3, 2), "b": (0, 0)})
    params = ModelParams()
    plain = make_builder(None)(lay, params)
    cached = make_builder(tmp_path)(lay, params)
    again = make_builder(tmp_path)(lay, params)  # a hit
    for name in ("q", "v", "theta_goal"):
        assert np.array_equal(getattr(plain, name), getattr(cached, name)), name
        assert np.array_equal(getattr(cached, name), getattr(again, name)), name


def test_first_step_off_paths_finds_the_first_detour() -> None:
    import doctest

    from shared.evaluation import harness
    from shared.evaluation.harness import first_step_off_paths

    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner()
    for test in finder.find(harness.first_step_off_paths, globs={"np": np, **vars(harness)}):
        runner.run(test)
    assert runner.failures == 0 and runner.tries == 2
    # octile distances to a goal at (2, 2) on an open 3 x 3 floor, cells y * 3 + x
    dist = np.array([max(abs(2 - x), abs(2 - y)) + (math.sqrt(2) - 1) * min(abs(2 - x), abs(2 - y))
                     for y in range(3) for x in range(3)])  # fmt: skip
    diag, straight = math.sqrt(2.0), 1.0
    # (0,1) -> (1,2) diagonal, (1,2) -> (2,2) east: a shortest path
    assert first_step_off_paths(dist, [3, 7], [7, 8], [diag, straight], 0) is None
    # (0,1) -> (1,1) east is on another shortest path; (1,1) -> (0,1) is a step back; a turn
    # on the spot (no move) is never off the paths
    froms, tos, moved = [3, 4, 4, 3], [4, 4, 3, 4], [straight, 0.0, straight, straight]
    assert first_step_off_paths(dist, froms, tos, moved, 0) == 2
    assert first_step_off_paths(dist, froms, tos, moved, 3) is None
    # (0,0) -> (1,0) east is not: the diagonal alone is the shortest way from (0,0)
    assert first_step_off_paths(dist, [0], [1], [straight], 0) == 0
    unreachable = dist.copy()
    unreachable[5] = -1.0
    assert first_step_off_paths(unreachable, [4], [5], [straight], 0) == 0


def test_evidence_row_is_the_first_step_away_from_the_old_goal(model: IntentModel) -> None:
    west = run_walk(model, Walk("w", "change", straight_east(), 0, first_goal=1, switch_pose=3))
    assert west.switch_row == 2 and west.evidence_row == 2  # every step east leaves "west"
    east = run_walk(model, Walk("e", "change", straight_east(), 1, first_goal=0, switch_pose=3))
    assert east.evidence_row is None  # walking east never leaves a shortest path to "east"
    plain = run_walk(model, Walk("s", "shortest", straight_east(), 0))
    assert plain.evidence_row is None


def test_the_drop_is_also_counted_from_the_first_step_off_the_old_goals_paths() -> None:
    from collections import Counter

    from shared.evaluation.harness import WalkRun, change_scores

    probs = np.array([[0.8, 0.2], [0.7, 0.3], [0.6, 0.4], [0.3, 0.7], [0.2, 0.8]])
    walk = Walk("c", "change", (), true_goal=1, first_goal=0, switch_pose=0)
    late = WalkRun(walk, {"engine": probs}, {}, {}, Counter(), switch_row=1, evidence_row=2)
    early = WalkRun(walk, {"engine": probs}, {}, {}, Counter(), switch_row=1, evidence_row=4)
    none = WalkRun(walk, {"engine": probs}, {}, {}, Counter(), switch_row=1)
    dropped = change_scores([late, early, none], "engine")["old_goal_dropped"]
    assert dropped["delays"] == [2.0, 2.0, 2.0]  # first no longer at row 3
    after = dropped["after_first_step_off_its_paths"]
    assert after["delays"] == [1.0, -1.0] and after["n_walks"] == 2  # the third has no such step
    assert after["median_steps"] == 0.0


def test_paired_standard_error_is_that_of_the_per_walk_differences() -> None:
    from collections import Counter

    from shared.evaluation.harness import WalkRun, top1_covariance
    from shared.evaluation.summary import paired_se

    rng = np.random.default_rng(3)
    runs = []
    for i in range(30):
        walk = Walk(f"w{i}", "shortest", (), true_goal=int(rng.integers(3)))
        probs = {meth: rng.dirichlet(np.ones(3), size=5) for meth in ("engine", "cost8", "ideal")}
        probs["cost8"][:, 2] = probs["cost8"][:, 1]  # ties, split in the credit
        runs.append(WalkRun(walk, probs, {}, {}, Counter(), switch_row=None))
    cov = top1_covariance(runs, ("engine", "cost8", "ideal"))
    assert cov["n_walks"] == 30
    from shared.evaluation import metrics as m

    for cp in ("0.25", "1.00"):
        credit = {
            meth: np.array(
                [
                    m.top1_credit(r.probs[meth][m.checkpoint_row(5, float(cp))], r.walk.true_goal)
                    for r in runs
                ]
            )
            for meth in ("engine", "cost8", "ideal")
        }
        diff = credit["engine"] - credit["cost8"]
        v = {"top1_covariance": cov}
        assert paired_se(v, {"engine": 1.0, "cost8": -1.0}, cp) == pytest.approx(
            diff.std(ddof=1) / math.sqrt(30)
        )
        half = credit["engine"] - 0.5 * credit["cost8"] - 0.5 * credit["ideal"]
        weights = {"engine": 1.0, "cost8": -0.5, "ideal": -0.5}
        assert paired_se(v, weights, cp) == pytest.approx(half.std(ddof=1) / math.sqrt(30))
    assert paired_se({"top1_covariance": cov}, {"engine": 1.0, "cost": -1.0}, "0.25") is None
    assert paired_se({}, {"engine": 1.0}, "0.25") is None
