"""``up``'s status line: rates from two stats messages, the top rejection, the layout state."""

from __future__ import annotations

import doctest

from services.cli import status_line
from services.cli.status_line import (
    InstanceStats,
    StackStatus,
    StatsSample,
    all_stats,
    format_status,
    summarise,
    with_sample,
)
from shared.keys import KeySpace, root_for
from shared.wire import PolicyStatus


def test_doctests() -> None:
    assert doctest.testmod(status_line).failed == 0


def tracker(t0: float, c0: dict[str, int], t1: float, c1: dict[str, int]) -> InstanceStats:
    first = with_sample(None, "tracker", StatsSample(t0, c0))
    return with_sample(first, "tracker", StatsSample(t1, c1))


def test_rates_are_the_growth_between_the_last_two_messages() -> None:
    a = tracker(0.0, {"intents_published": 10, "workers": 1}, 5.0, {"intents_published": 30,
                "workers": 2, "rejected_jump": 1})  # fmt: skip
    b = tracker(1.0, {"intents_published": 0, "rejected_jump": 0, "rejected_off_map": 2},
                6.0, {"intents_published": 9, "rejected_jump": 1, "rejected_off_map": 3,
                      "workers": 1})  # fmt: skip
    cache = with_sample(None, "policy-cache", StatsSample(0.0, {"rejected_invalid_layout": 0}))
    s = summarise([a, b, cache], "paper-20x20", {})
    assert s.workers == 3
    assert s.estimates_per_s == (20 + 9) / 5.0
    assert s.rejections_per_s == (0.2 + 0.2) + 0.2  # a new counter counts from 0
    assert s.top_rejection == ("jump", 0.4)
    assert s.layout_id == "paper-20x20" and s.layout is None


def test_one_message_or_a_restarted_counter_gives_no_rate() -> None:
    one = with_sample(None, "tracker", StatsSample(0.0, {"intents_published": 5, "workers": 2}))
    reset = tracker(0.0, {"intents_published": 50}, 5.0, {"intents_published": 3})
    assert one.rate("intents_published") is None
    assert reset.rate("intents_published") is None
    s = summarise([one], None, {})
    assert s.workers == 2 and s.estimates_per_s is None and s.top_rejection is None


def test_format_shows_the_layout_state() -> None:
    building = PolicyStatus(layout_id="L", state="building", phase="orientations", progress=0.4)
    status = StackStatus(workers=1, estimates_per_s=0.0, layout_id="L", layout=building)
    assert format_status("09:00:00", status) == (
        "[09:00:00] 1 worker tracked · 0.0 estimates/s · rejections 0/s"
        " · layout L building (orientations 40%)"
    )
    assert format_status("t", StackStatus()).endswith(
        "0 workers tracked · - estimates/s · rejections 0/s · no active layout yet"
    )
    failed = StackStatus(layout_id="L", layout=PolicyStatus(layout_id="L", state="failed"))
    assert format_status("t", failed).endswith("layout L failed")
    unknown = StackStatus(layout_id="L", unreadable=2, restarts=(("tracker-1", 2), ("x", 0)))
    assert format_status("t", unknown).endswith(
        "layout L (status not known yet) · restarts tracker-1 2 · 2 unreadable messages ignored"
    )


def test_format_names_the_top_rejection() -> None:
    status = StackStatus(workers=3, estimates_per_s=5.83, rejections_per_s=0.25,
                         top_rejection=("jump", 0.2))  # fmt: skip
    assert " · rejections 0.2/s (jump 0.2) · " in format_status("t", status)


def test_stats_keys_match_every_instance() -> None:
    for keys in (KeySpace(), KeySpace(root_for("dc-3"))):
        expr = all_stats(keys)
        assert expr == keys.all_services() + "/stats"
        assert expr.replace("*", "x") == keys.service_stats("x", "x")
