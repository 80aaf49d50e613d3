"""The hostile-input generator itself: each input's promised code is what the decoders and the
core give it, every valid pose is accepted, and the same seed gives the same inputs. (The
services are checked against the same inputs over zenoh in ``test_fuzz_zenoh.py``.)"""

from __future__ import annotations

import random

import pytest

from services.policy_cache.registry import parse_registration
from shared.core.motion import MotionState, Pose, ingest_pose
from shared.core.params import TrackingParams
from shared.keys import KeySpace, valid_id
from shared.layout_file import LayoutFileError, load_layout
from shared.wire import ActiveLayout, WireError, decode, decode_pose
from tests.integration.support import LAYOUT, LAYOUT_ID, ROWS
from tests.reliability import hostile

K = KeySpace()
FLOOR = hostile.Floor.of(load_layout(LAYOUT).layout)


def pose_code(payload: bytes | None, st: MotionState) -> tuple[str | None, MotionState]:
    """The code the tracker of the active layout gives a pose, as the contract states it."""
    if payload is None:
        return "not_a_put", st
    try:
        p = decode_pose(payload)
    except WireError as exc:
        return exc.code, st
    if p.layout_id is not None and p.layout_id != LAYOUT_ID:
        return "wrong_layout", st
    pose = Pose(p.t_s, p.x_m, p.y_m, p.heading_rad)
    st2, _, rejection = ingest_pose(FLOOR.layout, TrackingParams(), st, pose, 4)
    return (None, st2) if rejection is None else (rejection.code, st)


def test_every_pose_gets_the_promised_code_and_the_walk_is_untouched() -> None:
    rng = random.Random(7)
    streams = hostile.walk_inputs(rng, FLOOR, K, ["a", "b", "c", "d"], ROWS, 30, 5)
    kinds = set()
    for stream in streams:
        st = MotionState()
        accepted = 0
        for item in stream:
            code, st = pose_code(item.payload, st)
            assert code == item.code, (item.kind, item.payload and item.payload[:200])
            accepted += code is None
            kinds.add(item.kind)
        assert accepted == len(ROWS)
    assert kinds == {"valid", *hostile.POSE_KINDS}


def test_the_same_seed_gives_the_same_inputs() -> None:
    def make(seed: int) -> list[hostile.Input]:
        rng = random.Random(seed)
        return [i for s in hostile.walk_inputs(rng, FLOOR, K, ["a"], ROWS, 5) for i in s]

    assert make(3) == make(3)
    assert make(3) != make(4)


def test_ids_are_valid_or_not_as_promised() -> None:
    rng = random.Random(1)
    ids = hostile.odd_worker_ids(rng, 30)
    assert len(set(ids)) == 30 and all(valid_id(i) for i in ids)
    assert max(map(len, ids)) == 128
    for key in hostile.bad_worker_keys(rng, K, 200):
        assert not valid_id(key.split("/")[2])


@pytest.mark.parametrize("seed", [0, 1])
def test_every_cache_request_is_refused_with_its_code(seed: int) -> None:
    rng = random.Random(seed)
    for item in hostile.cache_requests(rng, K, 400, LAYOUT_ID):
        layout_id = K.layout_of(item.key)
        if layout_id is None:
            assert item.code == "bad_key"
        elif item.payload is None:
            assert item.code == "not_a_put"
        elif layout_id != "active":
            with pytest.raises((LayoutFileError, ValueError)):
                parse_registration(layout_id, item.payload.decode("utf-8"))
            assert item.code == "invalid_layout"
        else:
            try:
                wanted = decode(ActiveLayout, item.payload)
            except WireError as exc:
                assert exc.code == item.code, item
            else:
                if wanted.instance is not None:
                    assert item.code == "not_a_request"
                else:
                    assert item.code == "unknown_layout" and wanted.layout_id != LAYOUT_ID
