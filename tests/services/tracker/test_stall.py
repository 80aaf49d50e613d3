"""A stall of the tracker's own loop that nobody covered: it lets its workers go, takes them
back after the grace period from its own state and replays the poses kept meanwhile. Wherever
the stall falls in a walk, what the subscriber sees (estimates by ``seq``, repeats identical)
is the uninterrupted walk's, also when it falls before the worker's first estimate."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from services.tracker.fetcher import Fetched
from services.tracker.ownership import STALL_GRACE_S
from services.tracker.service import Tracker
from services.tracker.settings import load_settings
from shared.core.intent import IntentModel
from shared.core.policy import build_policy
from shared.layout_file import load_layout
from shared.trajectory_file import read_trajectory
from shared.wire import PoseSample, encode
from tests.services.test_tracker_unit import Clock, Wants

PAPER = Path(__file__).resolve().parents[3] / "examples" / "paper"


@pytest.fixture(scope="module")
def paper() -> tuple[IntentModel, list[PoseSample]]:
    loaded = load_layout(PAPER / "layout.json")
    tables = build_policy(loaded.layout, loaded.model)
    model = IntentModel(loaded.layout, tables, loaded.hmm, loaded.tracking)
    rows = read_trajectory(PAPER / "trajectory.csv")
    samples = [
        PoseSample(t_s=r.pose.t_s, x_m=r.pose.x_m, y_m=r.pose.y_m, heading_rad=r.pose.heading_rad)
        for r in rows
    ]
    return model, samples


def walk(model: IntentModel, poses: list[PoseSample], stall_after: int | None) -> list[Any]:
    """The estimates published for one worker walking ``poses`` (one a second), the loop
    stalling after pose ``stall_after`` with no other tracker to take the worker over."""
    clock = Clock(0.0)
    t = Tracker(load_settings(["--instance", "u1", "--worker-ttl-s", "600"], {}), Wants(), clock)
    t.prefill_started()
    t.on_prefill_done()
    t.follow("L")
    t.on_fetched(Fetched("L", "key-1", model))
    out = []
    for i, pose in enumerate(poses):
        clock.now = float(i)
        out += t.on_pose(t.keys.worker_pose("w1"), True, encode(pose), 0.0)
        if i == stall_after:
            t.on_stall(2.0, clock.now)
            t.prefill_started()  # asked the live trackers again: nobody answers
            out += t.on_prefill_done()
    clock.now += STALL_GRACE_S + 1.0
    out += t.take_over_due(clock.now)
    estimates = [json.loads(o.body) for o in out if o.key.endswith("workers/w1/intent")]
    by_seq: dict[int, Any] = {}
    for e in estimates:
        assert by_seq.setdefault(e["seq"], e) == e, f"seq {e['seq']} published twice, differently"
    return [by_seq[s] for s in sorted(by_seq)]


def test_a_stall_anywhere_in_a_walk_changes_no_estimate(
    paper: tuple[IntentModel, list[PoseSample]],
) -> None:
    model, poses = paper
    want = walk(model, poses, None)
    assert len(want) > 20
    for k in range(len(poses)):
        got = walk(model, poses, k)
        assert [g["seq"] for g in got] == list(range(1, len(want) + 1)), f"stall after pose {k}"
        assert got == want, f"stall after pose {k}"
