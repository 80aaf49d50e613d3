"""Which layout is followed, when to fetch, and when tracks are carried to new tables."""

from __future__ import annotations

from services.tracker.fetcher import Fetched
from services.tracker.follow import Following
from shared.core.intent import IntentModel
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.wire import PolicyStatus
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["....", "...."], {"a": (3, 1), "b": (0, 0)})
OTHER_GOALS = layout_from_rows(["....", "...."], {"a": (3, 1), "c": (0, 1)})
MODEL = IntentModel(LAY, build_policy(LAY, ModelParams()))
MODEL_C = IntentModel(OTHER_GOALS, build_policy(OTHER_GOALS, ModelParams()))


def status(layout_id: str, key: str, state: str = "ready") -> PolicyStatus:
    return PolicyStatus.model_validate({"layout_id": layout_id, "key": key, "state": state})


def test_switching_drops_the_model_and_a_pinned_tracker_never_switches() -> None:
    f = Following(None)
    assert f.switch("L") and f.active == "L" and not f.switch("L")
    f.load(Fetched("L", "k1", MODEL), has_tracks=False)
    assert f.switch("M") and (f.active, f.model, f.model_key) == ("M", None, None)
    pinned = Following("P")
    assert pinned.active == "P" and not pinned.switch("L") and pinned.active == "P"


def test_only_the_active_layouts_new_tables_are_wanted_and_refetched() -> None:
    f = Following(None)
    f.switch("L")
    assert not f.wanted(Fetched("M", "k1", MODEL)) and f.wanted(Fetched("L", "k1", MODEL))
    f.load(Fetched("L", "k1", MODEL), has_tracks=False)
    assert not f.wanted(Fetched("L", "k1", MODEL)) and f.wanted(Fetched("L", "k2", MODEL))
    assert f.refetch(status("L", "k2")) and not f.refetch(status("L", "k1"))
    assert not f.refetch(status("M", "k2")) and not f.refetch(status("L", "k2", "building"))


def test_tracks_are_carried_when_the_tables_the_layout_or_the_goals_change() -> None:
    f = Following(None)
    f.switch("L")
    assert f.load(Fetched("L", "k1", MODEL), has_tracks=True) is None  # the first tables
    assert f.load(Fetched("L", "k2", MODEL), has_tracks=True) == ("a", "b")  # replaced
    assert f.load(Fetched("L", "k3", MODEL), has_tracks=False) is None  # nobody to carry
    f.switch("M")
    assert f.load(Fetched("M", "k4", MODEL_C), has_tracks=True) == ("a", "b")
    assert (f.layout, f.goals, f.model_key) == ("M", ("a", "c"), "k4")
