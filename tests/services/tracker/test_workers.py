"""The table of workers: one record per worker, moved only by the table's rules."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from services.tracker.workers import Slot, Workers
from shared.core.intent import IntentModel, new_track
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["....", "...."], {"a": (3, 1), "b": (0, 0)})
TRACK = new_track(IntentModel(LAY, build_policy(LAY, ModelParams())))


class Token:
    def __init__(self, log: list[str], worker: str) -> None:
        self.log, self.worker = log, worker

    def undeclare(self) -> None:
        self.log.append(f"-{self.worker}")


def declarer(log: list[str]) -> Callable[[str], Token]:
    def declare(worker: str) -> Token:
        log.append(f"+{worker}")
        return Token(log, worker)

    return declare


def test_start_takes_the_buffer_away_and_makes_the_token_due() -> None:
    w = Workers(max_poses=4)
    w.keep("a", 1.0).keep_pose("k", b"p")
    w.acquire("a", 2.0)
    w.start("a", Slot(TRACK, 3, b"e3"), 5.0)
    assert w.is_tracked("a") and not w.is_kept("a") and not w.is_acquiring("a")
    assert w.counts() == (1, 0, 0) and w.tokens_due()
    log: list[str] = []
    assert w.declare_tokens(8, declarer(log)) == 1 and log == ["+a"] and not w.tokens_due()


def test_let_go_keeps_the_last_estimate_and_when_it_was_seen() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK, 7, b"e7"), 5.0)
    log: list[str] = []
    w.declare_tokens(8, declarer(log))
    slot, buf = w.let_go("a")
    assert slot.seq == 7 and list(buf.intents) == [b"e7"] and buf.last_seen == 5.0
    assert log == ["+a", "-a"] and not w.is_tracked("a") and w.is_kept("a")


def test_a_token_due_but_never_declared_is_not_declared_after_let_go() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK), 0.0)
    w.let_go("a")
    log: list[str] = []
    assert w.declare_tokens(8, declarer(log)) == 0 and log == []


def test_a_tracked_worker_has_no_buffer_and_only_a_buffered_one_is_acquired() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK), 0.0)
    with pytest.raises(ValueError, match="tracked here"):
        w.keep("a", 1.0)
    with pytest.raises(ValueError, match="no buffer"):
        w.acquire("b", 1.0)


def test_expire_ends_a_tracked_worker_with_its_idle_time() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK, 2), 10.0)
    w.touch("a", 12.0)
    log: list[str] = []
    w.declare_tokens(8, declarer(log))
    ended = w.expire("a", 15.5)
    assert ended.slot is not None and ended.slot.seq == 2 and ended.idle_s == 3.5
    assert log == ["+a", "-a"] and w.counts() == (0, 0, 0)
    w.keep("b", 1.0)
    w.acquire("b", 2.0)
    assert w.expire("b", 3.0).slot is None and w.counts() == (0, 0, 0)


def test_forget_drops_buffers_only() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK), 0.0)
    w.keep("b", 0.0)
    w.acquire("b", 1.0)
    w.forget("a")
    w.forget("b")
    assert w.is_tracked("a") and w.counts() == (1, 0, 0)


def test_take_overs_fall_due_on_time_and_only_once() -> None:
    w = Workers(max_poses=4)
    for worker, at in (("a", 1.0), ("b", 2.0)):
        w.keep(worker, 0.0)
        w.acquire(worker, at)
    assert w.next_due() == 1.0 and w.due(0.5) == []
    assert w.due(1.0) == ["a"] and w.next_due() == 2.0 and w.due(1.5) == []
    assert w.is_kept("a")  # its buffer stays until it is taken
    buf = w.take("b")
    assert buf is not None and w.next_due() is None and not w.is_kept("b")


def test_idle_workers_and_buffers() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK), 0.0)
    w.start("b", Slot(TRACK), 4.0)
    w.keep("c", 0.0)
    w.keep("d", 4.0)
    assert w.idle(5.5, 5.0) == ["a"]
    assert w.forget_idle(5.5, 5.0) == 1 and w.kept() == ["d"]


def test_carry_replaces_every_track_and_latest_lists_resumable_estimates() -> None:
    w = Workers(max_poses=4)
    w.start("a", Slot(TRACK, 1, b"e1"), 0.0)
    w.start("b", Slot(TRACK), 0.0)
    other = new_track(IntentModel(LAY, build_policy(LAY, ModelParams())))
    assert w.carry(lambda t: other) == 2
    assert all(s is not None and s.track is other for s in (w.slot("a"), w.slot("b")))
    assert list(w.latest()) == [("a", b"e1")]


def test_the_hand_over_buffer_says_when_it_pushes_a_pose_out() -> None:
    w = Workers(max_poses=2)
    buf = w.keep("a", 0.0)
    assert [buf.keep_pose(f"k{i}", b"p") for i in range(4)] == [False, False, True, True]
    assert [k for k, _ in buf.poses] == ["k2", "k3"]
