"""Which cached tables an incremental rebuild starts from."""

from services.policy_cache.seeds import Seed, Seeds
from shared.core.params import ModelParams
from tests.helpers import layout_from_rows

ROWS = ["..........", ".###..###.", "..........", ".###..###.", ".........."]
GOALS = {"a": (0, 0), "b": (9, 4)}


def lay(rows: list[str], goals: dict[str, tuple[int, int]] = GOALS):  # type: ignore[no-untyped-def]
    return layout_from_rows(rows, goals)


def test_the_fewest_changed_tiles_with_the_same_model_win() -> None:
    seeds = Seeds()
    base = lay(ROWS)
    one = lay([ROWS[0], "..###.###.", *ROWS[2:]])  # 2 tiles from base
    seeds.add(Seed("base", base, "k0"), ModelParams())
    seeds.add(Seed("one", one, "k1"), ModelParams())
    target = lay([ROWS[0], "..###.###.", ROWS[2], "..###.###.", ROWS[4]])  # 2 from one, 4 from base
    found = seeds.closest(target, ModelParams(), "k2")
    assert found is not None and found.layout_id == "one"
    assert seeds.closest(target, ModelParams(connectivity=8), "k2") is None  # another model
    assert seeds.closest(one, ModelParams(), "k1").layout_id == "base"  # never itself


def test_nothing_close_enough_or_no_goal_kept_gives_none() -> None:
    seeds = Seeds()
    seeds.add(Seed("base", lay(ROWS), "k0"), ModelParams())
    far = lay(["..........", "..........", "..........", ".###..###.", ".........."])  # 6 of 50
    assert seeds.closest(far, ModelParams(), "k9") is None
    moved_goals = lay(ROWS, {"a": (1, 0), "b": (8, 4)})
    assert seeds.closest(moved_goals, ModelParams(), "k8") is None
    wider = lay([r + "." for r in ROWS])
    assert seeds.closest(wider, ModelParams(), "k7") is None


def test_only_the_most_recent_are_kept_and_a_bad_one_is_forgotten() -> None:
    seeds = Seeds(kept=2)
    for i in range(3):
        seeds.add(Seed(f"s{i}", lay(ROWS), f"k{i}"), ModelParams())
    target = lay([ROWS[0], "..###.###.", *ROWS[2:]])
    assert seeds.closest(target, ModelParams(), "x").layout_id == "s2"  # latest on a tie
    seeds.forget("k2")
    assert seeds.closest(target, ModelParams(), "x").layout_id == "s1"
    seeds.forget("k1")
    assert seeds.closest(target, ModelParams(), "x") is None  # k0 was dropped when k2 came
