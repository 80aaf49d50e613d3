"""The tracker's logic without a router: its handlers return what to publish, the time comes
from an injected clock."""

from __future__ import annotations

import json
from typing import Any

from services.tracker.fetcher import Fetched
from services.tracker.outgoing import Outgoing
from services.tracker.service import Tracker
from services.tracker.settings import load_settings
from shared.core.intent import IntentModel, advance, new_track
from shared.core.motion import Pose
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.estimate_record import estimate_record
from shared.wire import PoseSample, encode
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
MODEL = IntentModel(LAY, build_policy(LAY, ModelParams()))
POSES = [Pose(0.0, 0.5, 2.5, 0.0), Pose(1.0, 1.5, 2.5, 0.0), Pose(2.0, 2.5, 2.5, 0.0)]


class Clock:
    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class Wants:
    """The fetch thread's surface: what the tracker asked it for."""

    def __init__(self) -> None:
        self.layouts: list[str] = []
        self.active: list[bool] = []

    def want_active(self, wanted: bool = True) -> None:
        self.active.append(wanted)

    def want(self, layout_id: str) -> None:
        self.layouts.append(layout_id)


class Token:
    def __init__(self, tokens: set[str], key: str) -> None:
        self.tokens, self.key = tokens, key
        tokens.add(key)

    def undeclare(self) -> None:
        self.tokens.discard(self.key)


def on(out: list[Outgoing], suffix: str) -> list[dict[str, Any]]:
    return [json.loads(o.body) for o in out if o.key.endswith(suffix)]


def tracker(clock: Clock, *flags: str) -> Tracker:
    settings = load_settings(["--instance", "u1", "--worker-ttl-s", "5", *flags], {})
    t = Tracker(settings, Wants(), clock)
    t.prefill_started()
    t.on_prefill_done()
    t.follow("L")
    t.on_fetched(Fetched("L", "key-1", MODEL))
    return t


def pose_bytes(pose: Pose) -> bytes:
    body = PoseSample(t_s=pose.t_s, x_m=pose.x_m, y_m=pose.y_m, heading_rad=pose.heading_rad)
    return encode(body)


def feed(t: Tracker, worker: str, pose: Pose) -> list[Outgoing]:
    return t.on_pose(t.keys.worker_pose(worker), True, pose_bytes(pose), 0.0)


def test_a_worker_gets_replays_estimates_then_expires_on_the_injected_clock() -> None:
    clock = Clock(100.0)
    t = tracker(clock)
    out: list[Outgoing] = []
    for pose in POSES:
        out += feed(t, "w1", pose)
    track, want = new_track(MODEL), []
    for pose in POSES:
        track, estimates, _ = advance(MODEL, track, pose)
        want += [estimate_record(MODEL, e) for e in estimates]
    got = on(out, "workers/w1/intent")
    assert [g["seq"] for g in got] == list(range(1, len(want) + 1)) and want
    assert [{k: g[k] for k in w} for g, w in zip(got, want, strict=True)] == want
    assert all(o.tagged and o.t0 == 0.0 for o in out)
    tokens: set[str] = set()
    t.workers.declare_tokens(8, lambda w: Token(tokens, t.keys.worker_tracked(w, "u1")))
    assert tokens == {"aislesight/workers/w1/tracked/u1"}
    clock.now += 4.0
    assert not on(t.sweep(clock.now), "workers/w1/expired")
    clock.now += 2.0
    (expired,) = on(t.sweep(clock.now), "workers/w1/expired")
    assert (expired["reason"], expired["last_seq"], expired["idle_s"]) == (
        "timeout",
        len(want),
        6.0,
    )
    assert not tokens and not t.workers.is_tracked("w1")


def test_a_bad_pose_is_rejected_and_the_track_kept() -> None:
    t = tracker(Clock(0.0))
    feed(t, "w2", POSES[0])
    out = feed(t, "w2", Pose(1.0, 100.0, 2.5, 0.0))
    (rejected,) = on(out, "workers/w2/rejected")
    assert rejected["code"] == "off_map" and not out[0].tagged
    slot = t.workers.slot("w2")
    assert slot is not None and slot.track.motion.last_t_s == 0.0
    assert t.counters["rejected_off_map"] == 1
