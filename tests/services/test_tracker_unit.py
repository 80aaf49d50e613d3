"""The tracker's logic without a router: a recording stand-in for the zenoh session and an
injected clock."""

from __future__ import annotations

import json
from typing import Any

from services.tracker.app import TrackerService
from services.tracker.fetcher import Fetched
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


class Recorder:
    """What the tracker puts, and the tokens it declares (a zenoh session's surface)."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, dict[str, Any]]] = []
        self.tokens: set[str] = set()

    def put(self, key: str, body: bytes, **_: object) -> None:
        self.puts.append((key, json.loads(body)))

    def liveliness(self) -> Recorder:
        return self

    def declare_token(self, key: str) -> Token:
        self.tokens.add(key)
        return Token(self, key)

    def on(self, suffix: str) -> list[dict[str, Any]]:
        return [body for key, body in self.puts if key.endswith(suffix)]


class Token:
    def __init__(self, owner: Recorder, key: str) -> None:
        self.owner, self.key = owner, key

    def undeclare(self) -> None:
        self.owner.tokens.discard(self.key)


class Clock:
    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def tracker(clock: Clock) -> tuple[TrackerService, Recorder]:
    session = Recorder()
    settings = load_settings(["--instance", "u1", "--worker-ttl-s", "5"], {})
    svc = TrackerService(session, settings, clock=clock)  # type: ignore[arg-type]
    svc.follow("L")
    svc.on_fetched(Fetched("L", "key-1", MODEL))
    return svc, session


def feed(svc: TrackerService, worker: str, pose: Pose) -> None:
    body = PoseSample(t_s=pose.t_s, x_m=pose.x_m, y_m=pose.y_m, heading_rad=pose.heading_rad)
    svc.handle(worker, svc.keys.worker_pose(worker), encode(body), 0.0)


def test_a_worker_gets_replays_estimates_then_expires_on_the_injected_clock() -> None:
    clock = Clock(100.0)
    svc, session = tracker(clock)
    for pose in POSES:
        feed(svc, "w1", pose)
    track, want = new_track(MODEL), []
    for pose in POSES:
        track, estimates, _ = advance(MODEL, track, pose)
        want += [estimate_record(MODEL, e) for e in estimates]
    got = session.on("workers/w1/intent")
    assert [g["seq"] for g in got] == list(range(1, len(want) + 1)) and want
    assert [{k: g[k] for k in w} for g, w in zip(got, want, strict=True)] == want
    assert svc.declare_tokens(8) and session.tokens == {"aislesight/workers/w1/tracked/u1"}
    clock.now += 4.0
    svc.sweep(clock.now)
    assert not session.on("workers/w1/expired")
    clock.now += 2.0
    svc.sweep(clock.now)
    (expired,) = session.on("workers/w1/expired")
    assert (expired["reason"], expired["last_seq"], expired["idle_s"]) == (
        "timeout",
        len(want),
        6.0,
    )
    assert not session.tokens and "w1" not in svc.tracks


def test_a_bad_pose_is_rejected_and_the_track_kept() -> None:
    svc, session = tracker(Clock(0.0))
    feed(svc, "w2", POSES[0])
    feed(svc, "w2", Pose(1.0, 100.0, 2.5, 0.0))
    (rejected,) = session.on("workers/w2/rejected")
    assert rejected["code"] == "off_map" and svc.tracks["w2"].motion.last_t_s == 0.0
