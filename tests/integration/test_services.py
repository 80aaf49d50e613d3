"""The policy cache and the tracker as real processes around a real router on loopback."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from shared.keys import KeySpace
from shared.policy_store import load_tables
from shared.trajectory_file import read_trajectory
from shared.wire import ActiveLayout, ErrorReply, PoseSample, decode, encode
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    TRAJECTORY,
    Collector,
    Proc,
    client,
    free_port,
    get_one,
    policy_status,
    ready_status,
    replay_records,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()


@dataclass
class System:
    endpoint: str
    cache_dir: Path
    log_dir: Path
    router: Proc
    cache: Proc
    tracker: Proc
    session: zenoh.Session
    intents: Collector
    rejected: Collector

    def logs(self) -> str:
        return "\n".join(
            f"--- {p.name}\n{p.log()}" for p in (self.router, self.cache, self.tracker)
        )


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Iterator[System]:
    base = tmp_path_factory.mktemp("system")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cache_dir, log_dir = base / "cache", base / "logs"
    log_dir.mkdir()
    router = start_router(endpoint, log_dir)
    procs = [router]
    session = None
    try:
        session = client(endpoint)
        cache = start_service(
            "services.policy_cache", endpoint, log_dir, "--cache-dir", str(cache_dir),
            "--layout", str(LAYOUT), "--stats-period-s", "0.5",
        )  # fmt: skip
        tracker = start_service(
            "services.tracker", endpoint, log_dir, "--stats-period-s", "0.5", "--instance", "main"
        )
        procs += [cache, tracker]
        intents = Collector(session, K.all_intents())
        rejected = Collector(session, K.all_rejected())
        sys_ = System(
            endpoint, cache_dir, log_dir, router, cache, tracker, session, intents, rejected
        )
        wait_until("the tracker's token", lambda: tokens(session, K.all_services("tracker")))
        wait_until("the paper tables", lambda: ready_status(session, K, LAYOUT_ID))
        yield sys_
        assert sys_.tracker.stop() == 0, sys_.tracker.log()
        assert sys_.cache.stop() == 0, sys_.cache.log()
        procs = [router]
    finally:
        if session is not None:
            session.close()
        for p in procs[::-1]:
            if p.popen.poll() is None:
                p.stop()


@pytest.fixture(scope="module")
def expected() -> list[dict[str, Any]]:
    """``aislesight replay``'s records of the paper trajectory."""
    return replay_records(LAYOUT, TRAJECTORY)


def pose_bytes(t_s: float, x_m: float, y_m: float, heading_rad: float | None) -> bytes:
    return encode(PoseSample(t_s=t_s, x_m=x_m, y_m=y_m, heading_rad=heading_rad))


def publish_trajectory(session: zenoh.Session, workers: list[str], bad_for: str | None) -> None:
    """The paper walk for every worker, interleaved; five bad poses for ``bad_for`` mid-walk."""
    rows = read_trajectory(TRAJECTORY)
    for i, row in enumerate(rows):
        p = row.pose
        for w in workers:
            session.put(K.worker_pose(w), pose_bytes(p.t_s, p.x_m, p.y_m, p.heading_rad))
            if w == bad_for and i == 5:
                key = K.worker_pose(w)
                session.put(key, b"{not json")
                session.put(key, b'{"t_s": NaN, "x_m": 5.5, "y_m": 5.5}')
                session.put(key, pose_bytes(p.t_s + 0.1, 100.0, 5.5, 0.0))  # off the map
                session.put(key, pose_bytes(p.t_s + 0.2, 0.5, 0.5, 0.0))  # inside a rack
                other = PoseSample(t_s=p.t_s + 0.3, x_m=p.x_m, y_m=p.y_m, layout_id="other")
                session.put(key, encode(other))


def intents_of(system: System, worker: str) -> list[dict[str, Any]]:
    return system.intents.items(K.worker_intent(worker))


def differences(got: Any, exp: Any, path: str = "") -> list[str]:
    """Where ``got`` is not ``exp``, exactly (replay computes with the tables as the policy
    cache stores and serves them)."""
    if isinstance(exp, float):
        ok = isinstance(got, float) and got == exp
        return [] if ok else [f"{path}: {got!r} != {exp!r}"]
    if isinstance(exp, dict):
        if not isinstance(got, dict) or list(got) != list(exp):
            return [f"{path}: keys {list(got)} != {list(exp)}"]
        return [d for k in exp for d in differences(got[k], exp[k], f"{path}.{k}")]
    if isinstance(exp, list):
        if not isinstance(got, list) or len(got) != len(exp):
            return [f"{path}: {got!r} != {exp!r}"]
        return [
            d
            for i, (a, b) in enumerate(zip(got, exp, strict=True))
            for d in differences(a, b, f"{path}[{i}]")
        ]
    return [] if type(got) is type(exp) and got == exp else [f"{path}: {got!r} != {exp!r}"]


def assert_like_replay(got: list[dict[str, Any]], expected: list[dict[str, Any]], w: str) -> None:
    assert [g["seq"] for g in got] == list(range(1, len(expected) + 1))
    for g, e in zip(got, expected, strict=True):
        assert (g["worker_id"], g["layout_id"], g["schema_version"]) == (w, LAYOUT_ID, 1)
        assert differences({k: g[k] for k in e}, e) == [], f"step {e['step']} differs"
        assert g["track"]["step"] == e["step"]
        assert g["track"]["delta"] == list(g["probabilities"].values())


def test_intents_equal_replay_and_bad_poses_are_rejected(
    system: System, expected: list[dict[str, Any]]
) -> None:
    n = len(expected)
    assert n > 30
    publish_trajectory(system.session, ["w1", "w2"], bad_for="w2")
    wait_until(
        "both workers' intents and w2's rejections",
        lambda: (
            len(intents_of(system, "w1")) >= n
            and len(intents_of(system, "w2")) >= n
            and len(system.rejected.items(K.worker_rejected("w2"))) >= 5
        ),
    )
    assert_like_replay(intents_of(system, "w1"), expected, "w1")
    assert_like_replay(intents_of(system, "w2"), expected, "w2")
    rejections = system.rejected.items(K.worker_rejected("w2"))
    assert [r["code"] for r in rejections] == [
        "malformed_json",
        "invalid_value",
        "off_map",
        "in_rack",
        "wrong_layout",
    ]
    assert all(r["worker_id"] == "w2" and r["key"] == K.worker_pose("w2") for r in rejections)
    assert "not valid JSON" in rejections[0]["message"]
    assert "t_s" in rejections[1]["message"]
    assert "off the map" in rejections[2]["message"] and rejections[2]["t_s"] is not None
    assert "inside a rack" in rejections[3]["message"]
    assert "'other'" in rejections[4]["message"] and LAYOUT_ID in rejections[4]["message"]
    assert system.rejected.items(K.worker_rejected("w1")) == []


def test_policy_cache_answers_errors_and_registrations(system: System) -> None:
    s = system.session
    ok, payload = get_one(s, K.policy("no-such-layout"))
    assert not ok and decode(ErrorReply, payload).code == "unknown_layout"
    ok, payload = get_one(s, K.all_policies())
    assert not ok and decode(ErrorReply, payload).code == "bad_key"
    ok, payload = get_one(s, K.layouts_active())
    assert ok and json.loads(payload)["layout_id"] == LAYOUT_ID
    ok, payload = get_one(s, K.layout(LAYOUT_ID))
    assert ok and payload == LAYOUT.read_bytes()
    tiny = {"name": "tiny", "grid": ["....", ".##.", "...."],
            "goals": [{"id": "n", "cell": [1, 2]}, {"id": "s", "cell": [2, 0]}]}  # fmt: skip
    s.put(K.layout("tiny"), json.dumps(tiny).encode())
    s.put(K.layout("broken"), b'{"name": "broken", "grid": []}')
    status = wait_until("the tiny tables", lambda: ready_status(s, K, "tiny"))
    assert status.cached is False and status.key is not None and status.nbytes
    ok, payload = get_one(s, K.policy("tiny"))
    assert ok and len(payload) == status.nbytes
    assert payload == (system.cache_dir / f"{status.key}.aislpol").read_bytes()
    failed = wait_until("the broken layout's status", lambda: policy_status(s, K, "broken"))
    assert failed.state == "failed" and "grid" in failed.message
    for key in (K.policy("broken"), K.layout("broken")):  # the status and the replies agree
        ok, payload = get_one(s, key)
        assert not ok and decode(ErrorReply, payload).code == "failed", key
        assert "grid" in decode(ErrorReply, payload).message


def test_policy_cache_restart_serves_from_disk(
    system: System, expected: list[dict[str, Any]]
) -> None:
    s = system.session
    before = ready_status(s, K, LAYOUT_ID)
    assert before is not None and before.key is not None
    assert system.cache.stop() == 0, system.cache.log()
    assert "built" in system.cache.log()
    wait_until("the old cache's token to go", lambda: not tokens(s, K.all_services("policy-cache")))
    # no --layout: the registered layouts and the active id come back from the cache directory
    system.cache = start_service(
        "services.policy_cache", system.endpoint, system.log_dir, "--cache-dir",
        str(system.cache_dir),
    )  # fmt: skip
    after = wait_until("the tables after the restart", lambda: ready_status(s, K, LAYOUT_ID))
    assert after.cached is True and after.key == before.key
    ok, payload = get_one(s, K.policy(LAYOUT_ID))
    assert ok and payload == (system.cache_dir / f"{before.key}.aislpol").read_bytes()
    tables = load_tables(system.cache_dir / f"{before.key}.aislpol", expect_key=before.key)
    assert tables.goal_ids == ("G1", "G2", "G3")
    ok, payload = get_one(s, K.layouts_active())
    assert ok and json.loads(payload)["layout_id"] == LAYOUT_ID
    assert "loaded from disk" in system.cache.log()
    publish_trajectory(s, ["w3"], bad_for=None)  # the tracker still serves
    wait_until("w3's intents", lambda: len(intents_of(system, "w3")) >= len(expected))
    assert_like_replay(intents_of(system, "w3"), expected, "w3")


def test_poses_are_held_until_tables_arrive_and_the_oldest_dropped(
    system: System, tmp_path: Path
) -> None:
    """A tracker pinned to a layout nobody registered yet holds at most 3 poses (the others are
    rejected as backlog_full), then tracks the held ones once the layout is registered."""
    s = system.session
    rejected = Collector(s, K.all_rejected("late"))
    intents = Collector(s, K.all_intents("late"))
    pinned = start_service(
        "services.tracker", system.endpoint, system.log_dir, "--layout-id", "late",
        "--max-held", "3", "--instance", "pinned",
    )  # fmt: skip
    try:
        wait_until("the pinned tracker", lambda: tokens(s, K.service("tracker", "pinned")))
        rows = read_trajectory(TRAJECTORY)[:6]
        for row in rows:
            p = row.pose
            s.put(K.worker_pose("h1"), pose_bytes(p.t_s, p.x_m, p.y_m, p.heading_rad))
        key = K.worker_rejected("h1", "late")
        wait_until("three backlog_full rejections", lambda: len(rejected.items(key)) >= 3)
        dropped = rejected.items(key)
        assert [r["code"] for r in dropped] == ["backlog_full"] * 3
        assert [r["t_s"] for r in dropped] == [r.pose.t_s for r in rows[:3]]
        s.put(K.layout("late"), LAYOUT.read_bytes())

        def late_intents() -> list[dict[str, Any]]:
            return intents.items(K.worker_intent("h1", "late"))

        csv = tmp_path / "held.csv"
        lines = TRAJECTORY.read_text().splitlines()
        csv.write_text("\n".join([lines[0], *lines[4:7]]) + "\n")  # rows 3..5: the held ones
        want = replay_records(LAYOUT, csv)
        assert want
        wait_until("intents of the held poses", lambda: len(late_intents()) >= len(want))
        got = late_intents()
        assert [g["seq"] for g in got] == list(range(1, len(want) + 1))
        for g, e in zip(got, want, strict=True):
            assert differences({k: g[k] for k in e}, e) == []
        assert len(rejected.items(key)) == 3
        assert {g["layout_id"] for g in got} == {"late"}
    finally:
        assert pinned.stop() == 0, pinned.log()
        rejected.sub.undeclare()
        intents.sub.undeclare()


def test_an_eight_connected_layout_is_tracked_like_replay(system: System, tmp_path: Path) -> None:
    """A layout whose model has ``connectivity: 8``: the cache builds 11-action tables and a
    tracker pinned to it publishes replay's estimates, diagonal moves included."""
    s = system.session
    layout = tmp_path / "diag8.json"
    layout.write_text(
        json.dumps(
            {
                "name": "diag8",
                "grid": ["........", "##......", "........", "......##", "........"],
                "goals": [{"id": "ne", "cell": [7, 4]}, {"id": "e", "cell": [7, 0]}],
                "model": {"connectivity": 8},
            }
        )
    )
    csv = tmp_path / "diag8.csv"
    walk = [(i * 0.5, 0.5 + 0.7 * i, 0.5 + 0.55 * i) for i in range(8)]
    csv.write_text("t_s,x_m,y_m\n" + "".join(f"{t},{x},{y}\n" for t, x, y in walk))
    want = replay_records(layout, csv)
    assert any(r["action"] in ("up_right", "up_left", "down_right", "down_left") for r in want)
    intents = Collector(s, K.all_intents("diag8"))
    pinned = start_service(
        "services.tracker", system.endpoint, system.log_dir, "--layout-id", "diag8",
        "--instance", "diag8",
    )  # fmt: skip
    try:
        wait_until("the diag8 tracker", lambda: tokens(s, K.service("tracker", "diag8")))
        s.put(K.layout("diag8"), layout.read_bytes())
        wait_until("the diag8 tables", lambda: ready_status(s, K, "diag8"))
        for t, x, y in walk:
            s.put(K.worker_pose("d1"), pose_bytes(t, x, y, None))

        def got() -> list[dict[str, Any]]:
            return intents.items(K.worker_intent("d1", "diag8"))

        wait_until("the diagonal walk's estimates", lambda: len(got()) >= len(want))
        for g, e in zip(got(), want, strict=True):
            assert differences({k: g[k] for k in e}, e) == []
    finally:
        assert pinned.stop() == 0, pinned.log()
        intents.sub.undeclare()


def test_the_tracker_follows_activations_and_survives_an_unknown_one(system: System) -> None:
    """Last test of the module: it leaves ``tiny`` active."""
    s = system.session
    stats = Collector(s, K.service_stats("tracker", "main"))

    def models_loaded() -> int:
        items = stats.items()
        return int(items[-1]["counters"].get("models_loaded", 0)) if items else 0

    loaded = wait_until("the tracker's stats", models_loaded)
    wait_until("the tiny tables", lambda: ready_status(s, K, "tiny"))
    s.put(K.layouts_active(), encode(ActiveLayout(layout_id="tiny")))
    wait_until("the switch to tiny", lambda: models_loaded() >= loaded + 1)
    rejected = Collector(s, K.rejected())
    s.put(K.layouts_active(), encode(ActiveLayout(layout_id="nope")))  # refused, tiny stays
    refusal = wait_until("the refusal", rejected.items)
    assert refusal[0]["code"] == "unknown_layout" and refusal[0]["key"] == K.layouts_active()
    ok, payload = get_one(s, K.layouts_active())
    assert ok and decode(ActiveLayout, payload).layout_id == "tiny"
    assert models_loaded() == loaded + 1  # the tracker never followed the refused request
    s.put(K.worker_pose("t1"), pose_bytes(0.0, 0.5, 0.5, 0.0))
    s.put(K.worker_pose("t1"), pose_bytes(1.0, 1.5, 0.5, 0.0))
    got = wait_until("t1's intent", lambda: intents_of(system, "t1"))
    assert [(g["layout_id"], g["action"], g["cell"], g["next_cell"]) for g in got] == [
        ("tiny", "right", [0, 0], [1, 0])
    ]
    assert system.rejected.items(K.worker_rejected("t1")) == []
