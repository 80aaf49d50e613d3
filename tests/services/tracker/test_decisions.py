"""The tracker's decisions without a router: where a pose goes, take-overs waiting for the
live trackers' answers, counted drops, channels' depths, and the settings' one set of defaults."""

from __future__ import annotations

import doctest
import json

import pytest

from services.tracker import channels, handover, ownership, peers, tracking
from services.tracker.channels import Channel
from services.tracker.fetcher import Fetched
from services.tracker.ownership import KEEP, TRACK, WAIT, route_pose, stalled, stopped_within
from services.tracker.service import Tracker
from services.tracker.settings import Settings, default, load_settings
from services.tracker.tracking import track_pose
from services.tracker.workers import Slot
from shared.core.intent import IntentModel, new_track
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.wire import PoseSample, encode
from tests.helpers import layout_from_rows
from tests.services.test_tracker_unit import Clock, Wants

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
MODEL = IntentModel(LAY, build_policy(LAY, ModelParams()))


def test_doctests() -> None:
    for module in (channels, handover, ownership, peers, tracking):
        assert doctest.testmod(module).failed == 0, module.__name__


@pytest.mark.parametrize(
    ("owned", "tracked", "acquiring", "settling", "route"),
    [
        (False, False, False, False, KEEP),
        (True, False, True, False, KEEP),
        (True, False, False, True, WAIT),
        (True, False, False, False, TRACK),
        (True, True, False, True, TRACK),
    ],
)
def test_where_a_pose_goes(
    owned: bool, tracked: bool, acquiring: bool, settling: bool, route: str
) -> None:
    assert route_pose(owned, tracked, acquiring, settling) == route


def test_a_stall_is_a_gap_over_a_second() -> None:
    assert not stalled(1.0) and stalled(1.01)


def test_a_stop_in_the_middle_of_a_pass_is_a_stall() -> None:
    """A pass that took 3 s in which the process ran 10 ms of CPU was stopped in the middle; a
    pass in which its threads ran 2.5 s (the loop's own work, or another thread's) was not."""
    assert stalled(stopped_within(3.0, 0.01))
    assert not stalled(stopped_within(3.0, 2.5))
    assert stopped_within(0.001, 0.002) == 0.0  # CPU and wall clocks differ in resolution


def pose(t_s: float, x_m: float) -> bytes:
    return encode(PoseSample(t_s=t_s, x_m=x_m, y_m=2.5, heading_rad=0.0))


WALK = [pose(float(i), 0.5 + i) for i in range(5)]


def estimate(worker: str, upto: int) -> tuple[bytes, int]:
    """The last estimate another tracker published after the walk's poses up to ``upto``
    (index), and its ``seq``."""
    slot = None
    for i in range(upto + 1):
        result = track_pose(MODEL, "L", worker, slot, PoseSample.model_validate_json(WALK[i]))
        slot = result.slot
    assert slot is not None and slot.latest is not None
    return slot.latest, slot.seq


def fresh(clock: Clock, *flags: str) -> Tracker:
    settings = load_settings(["--instance", "u1", *flags], {})
    return Tracker(settings, Wants(), clock)


def test_take_overs_wait_for_the_live_trackers_answers() -> None:
    clock = Clock(10.0)
    t = fresh(clock)
    t.follow("L")
    t.on_fetched(Fetched("L", "k1", MODEL))
    t.prefill_started()
    key = t.keys.worker_pose("w1")
    # asked, not answered: the first pose of a worker this tracker owns is kept, not tracked
    assert t.on_pose(key, True, WALK[0], 0.0) == []
    assert not t.workers.is_tracked("w1") and t.workers.is_acquiring("w1")
    clock.now += 5.0
    assert t.take_over_due(clock.now) == [] and t.workers.is_acquiring("w1")
    body, seq = estimate("w1", 2)
    t.on_prefill_reply(t.keys.worker_intent("w1"), body, True)
    t.on_prefill_reply(t.keys.worker_intent("w2"), estimate("w2", 2)[0], False)  # other pool
    out = t.on_prefill_done()
    slot = t.workers.slot("w1")
    assert slot is not None and slot.seq == seq > 0  # resumed from the answer
    assert t.counters["workers_resumed_from_estimate"] == 1 and out == []  # pose 0 already seen
    assert not t.workers.is_kept("w2")
    got = t.on_pose(key, True, WALK[3], 0.0)
    assert got and [json.loads(o.body)["seq"] for o in got] == list(
        range(seq + 1, seq + 1 + len(got))
    )


def test_the_answers_of_a_joining_tracker_start_its_take_overs() -> None:
    clock = Clock(0.0)
    t = fresh(clock)
    t.prefill_started()
    owned = next(w for w in (f"w{i}" for i in range(50)) if t.membership.owns(w))
    t.on_prefill_reply(t.keys.worker_intent(owned), estimate(owned, 1)[0], True)
    t.settled_at = 0.3
    t.on_prefill_done()
    assert t.workers.is_acquiring(owned) and t.workers.next_due() == 0.3


def test_a_pushed_out_hand_over_pose_is_counted() -> None:
    t = fresh(Clock(0.0), "--handover-poses", "2")
    t.membership.join("zz-other")
    theirs = next(w for w in (f"w{i}" for i in range(50)) if not t.membership.owns(w))
    for i in range(5):
        t.on_pose(t.keys.worker_pose(theirs), True, pose(float(i), 0.5), 0.0)
    assert t.counters["dropped_handover_poses"] == 3
    buf = t.workers.buffer(theirs)
    assert buf is not None and len(buf.poses) == 2


def test_poses_held_without_tables_then_tracked_or_dropped_and_rejected() -> None:
    t = fresh(Clock(0.0), "--max-held", "2")
    t.prefill_started()
    t.on_prefill_done()
    t.follow("L")
    out = []
    for i in range(3):
        out += t.on_pose(t.keys.worker_pose("w1"), True, pose(float(i), 0.5 + i), 0.0)
    (rejected,) = [json.loads(o.body) for o in out]
    assert (rejected["code"], rejected["t_s"]) == ("backlog_full", 0.0)
    assert t.counters["dropped_backlog"] == 1 and len(t.backlog) == 2
    published = t.on_fetched(Fetched("L", "k1", MODEL))
    assert published and {json.loads(o.body)["seq"] for o in published} >= {1}
    assert len(t.backlog) == 0 and t.workers.is_tracked("w1")


def test_a_channel_reports_its_depth_and_counts_when_found_full() -> None:
    class Fifo:
        def __init__(self) -> None:
            self.items: list[int] = []

        def try_recv(self) -> int | None:
            return self.items.pop(0) if self.items else None

    fifo = Fifo()
    c = Channel(fifo, 3)
    assert c.try_recv() is None and c.full == 0
    fifo.items = [1, 2]
    assert c.try_recv() == 1 and c.depth() == 1 and c.full == 0
    fifo.items = [3, 4, 5, 6]
    assert [c.try_recv(), c.try_recv(), c.depth(), c.full] == [2, 3, 2, 1]
    assert [c.try_recv(), c.try_recv(), c.try_recv(), c.try_recv()] == [4, 5, 6, None]
    with pytest.raises(ValueError):
        Channel(fifo, 0)


def test_settings_defaults_are_the_fields_and_flags_override_them() -> None:
    plain = load_settings(["--instance", "u1"], {})
    assert plain == Settings(connect=plain.connect, keys=plain.keys, instance="u1")
    assert plain.handover_grace_s == default("handover_grace_s") == 0.3
    given = load_settings(["--instance", "u1", "--max-held", "7", "--lease-ms", "900"], {})
    assert (given.max_held, given.lease_ms) == (7, 900)
    from_env = load_settings(["--instance", "u1"], {"AISLESIGHT_WORKER_TTL_S": "12"})
    assert from_env.worker_ttl_s == 12.0
    flag_wins = ["--instance", "u1", "--worker-ttl-s", "3"]
    assert load_settings(flag_wins, {"AISLESIGHT_WORKER_TTL_S": "12"}).worker_ttl_s == 3.0
    for bad in (["--max-held", "0"], ["--lease-ms", "100"], ["--worker-ttl-s", "0"]):
        with pytest.raises(SystemExit):
            load_settings(bad, {})


def test_the_slot_of_a_resumed_worker_keeps_its_seq() -> None:
    t = fresh(Clock(0.0))
    t.workers.start("w", Slot(new_track(MODEL), 9), 0.0, resumed=True)
    assert t.workers.was_resumed("w")
    t.workers.clear_resumed()
    assert not t.workers.was_resumed("w")
