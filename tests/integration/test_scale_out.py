"""Several trackers, kill -9, expiry, a layout change mid-walk and a site prefix: real
processes around a real router on loopback."""

from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from services.tracker.membership import owner
from shared.core.carry import carry_track
from shared.core.intent import IntentModel, advance
from shared.estimate_record import estimate_record
from shared.fast.build import build_policy_fast
from shared.keys import KeySpace, root_for
from shared.layout_file import load_layout, parse_layout_json
from shared.policy_store import as_stored, policy_key
from shared.wire import (
    ActiveLayout,
    IntentEstimate,
    PoseSample,
    decode,
    encode,
    track_from_state,
)
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROWS,
    Collector,
    Proc,
    by_seq,
    client,
    free_port,
    get_one,
    paper_records,
    publish_rows,
    ready_status,
    replay_fields_equal,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()


@dataclass
class Bus:
    endpoint: str
    log_dir: Path
    cache_dir: Path
    session: zenoh.Session
    intents: Collector


@pytest.fixture(scope="module")
def bus(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bus]:
    base = tmp_path_factory.mktemp("scale")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log_dir, cache_dir = base / "logs", base / "cache"
    log_dir.mkdir()
    router = start_router(endpoint, log_dir)
    procs: list[Proc] = [router]
    session = None
    try:
        session = client(endpoint)
        cache = start_service(
            "services.policy_cache", endpoint, log_dir, "--cache-dir", str(cache_dir),
            "--layout", str(LAYOUT),
        )  # fmt: skip
        procs.append(cache)
        wait_until("the paper tables", lambda: ready_status(session, K, LAYOUT_ID), timeout_s=60)
        yield Bus(endpoint, log_dir, cache_dir, session, Collector(session, K.all_intents()))
        assert cache.stop() == 0, cache.log()
        procs.remove(cache)
    finally:
        if session is not None:
            session.close()
        for p in procs[::-1]:
            if p.popen.poll() is None:
                p.stop()


def tracker(bus: Bus, instance: str, *extra: str) -> Proc:
    proc = start_service(
        "services.tracker", bus.endpoint, bus.log_dir, "--instance", instance,
        "--stats-period-s", "0.25", *extra,
    )  # fmt: skip
    wait_until(
        f"tracker {instance}'s token", lambda: tokens(bus.session, K.service("tracker", instance))
    )
    return proc


def stats(session: zenoh.Session, instance: str) -> dict[str, int]:
    """The next counters the tracker publishes (every 0.25 s)."""
    c = Collector(session, K.service_stats("tracker", instance))
    try:
        got = wait_until(f"{instance}'s stats", c.items, timeout_s=5)
        return dict(got[-1]["counters"])
    finally:
        c.sub.undeclare()


def tracked(session: zenoh.Session) -> dict[str, list[str]]:
    """Worker -> instances holding a ``tracked`` token for it."""
    out: dict[str, list[str]] = {}
    for key in tokens(session, K.all_tracked()):
        parsed = K.tracked_of(key)
        assert parsed is not None, key
        out.setdefault(parsed[0], []).append(parsed[1])
    return out


def split_workers(prefix: str, a: str, b: str, n: int) -> tuple[list[str], list[str]]:
    """``n`` worker ids that tracker ``a`` owns and ``n`` that ``b`` owns, with both live."""
    candidates = [f"{prefix}{i}" for i in range(40)]
    return (
        [w for w in candidates if owner(w, {a, b}) == a][:n],
        [w for w in candidates if owner(w, {a, b}) == b][:n],
    )


def wait_for_owners(
    bus: Bus, workers: list[str], pool: set[str], what: str
) -> dict[str, list[str]]:
    """Wait until each worker is tracked by exactly its rendezvous owner in ``pool``; returns
    that ownership."""
    expected = {w: [owner(w, pool)] for w in workers}
    wait_until(what, lambda: tracked(bus.session) == expected)
    return expected


def wait_for_rows(bus: Bus, workers: list[str], want: list[dict[str, Any]], last: int) -> None:
    """Wait until every worker's estimates of the poses up to ``ROWS[last]`` have arrived
    (``want``: replay's records of the whole walk): the trackers are done with them."""
    n = len([r for r in want if r["detected_t_s"] <= ROWS[last].pose.t_s])
    assert n > 0

    def arrived() -> bool:
        return all(len(by_seq(bus.intents.items(K.worker_intent(w)))) >= n for w in workers)

    wait_until(f"the estimates of rows 0..{last}", arrived)


def assert_every_walk_equals_replay(
    bus: Bus, workers: list[str], want: list[dict[str, Any]]
) -> None:
    """Wait for every worker's whole walk, then compare it, deduplicated by seq, with replay."""

    def complete() -> bool:
        return all(len(by_seq(bus.intents.items(K.worker_intent(w)))) >= len(want) for w in workers)

    wait_until("every worker's estimates", complete)
    for w in workers:
        replay_fields_equal(by_seq(bus.intents.items(K.worker_intent(w))), want)


def test_two_trackers_share_workers_hand_over_and_survive_kill_9(bus: Bus) -> None:
    """t1 alone; t2 joins mid-walk (half the workers move to it); t1 is killed with SIGKILL
    (its workers continue on t2; how soon is measured by ``bench/tracker_failover.py``). Every
    worker's estimates, deduplicated by seq, equal ``replay``'s exactly: nothing dropped,
    nothing tracked twice, no reset."""
    want = paper_records()
    on_t1, on_t2 = split_workers("sw", "so-t1", "so-t2", 3)
    workers = on_t1 + on_t2
    t1 = tracker(bus, "so-t1", "--handover-grace-s", "0.3")
    t2: Proc | None = None
    try:
        publish_rows(bus.session, workers, range(0, 12))
        wait_until("t1 tracks all six", lambda: sorted(tracked(bus.session)) == sorted(workers))
        t2 = tracker(bus, "so-t2", "--handover-grace-s", "0.3")
        expected_owners = {w: ["so-t1"] for w in on_t1} | {w: ["so-t2"] for w in on_t2}
        wait_until("the hand-over to t2", lambda: tracked(bus.session) == expected_owners)
        publish_rows(bus.session, workers, range(12, 24))
        wait_for_rows(bus, workers, want, 23)  # everything published so far is tracked
        t1.popen.kill()  # SIGKILL: no goodbye, no hand-over message
        t1.popen.wait()
        publish_rows(bus.session, workers, range(24, len(ROWS)))
        assert_every_walk_equals_replay(bus, workers, want)
        assert tracked(bus.session) == {w: ["so-t2"] for w in workers}
        counters = stats(bus.session, "so-t2")
        assert counters["workers_resumed"] >= 6, counters  # 3 at the join, 3 after the kill
        assert counters["workers"] == 6 and counters["trackers_live"] == 1
        assert counters.get("foreign_intents_for_tracked", 0) == 0, counters
    finally:
        if t1.popen.poll() is None:
            t1.stop()
        if t2 is not None:
            assert t2.stop() == 0, t2.log()


def test_a_hung_tracker_loses_its_workers_to_the_survivor(bus: Bus) -> None:
    """SIGSTOP (a hung process keeps its TCP connection): the 2 s lease expires its session,
    the survivor takes its workers over from their last estimates (how soon is measured by
    ``bench/tracker_failover.py --hang``)."""
    want = paper_records()
    both = {"so-h1", "so-h2"}
    hung_workers, others = split_workers("hw", "so-h1", "so-h2", 2)
    workers = hung_workers + others
    h1 = tracker(bus, "so-h1")
    h2 = tracker(bus, "so-h2")
    try:
        publish_rows(bus.session, workers, range(0, 12))
        wait_for_owners(bus, workers, both, "both trackers")
        wait_for_rows(bus, workers, want, 11)
        h1.popen.send_signal(signal.SIGSTOP)
        publish_rows(bus.session, workers, range(12, len(ROWS)), pause_s=0.1)
        assert_every_walk_equals_replay(bus, workers, want)
        assert tracked(bus.session) == {w: ["so-h2"] for w in workers}
    finally:
        h1.popen.kill()  # never resumed: a resumed one would rejoin (see docs/contract.md)
        h1.popen.wait()
        assert h2.stop() == 0, h2.log()


def test_a_hung_tracker_that_comes_back_takes_its_workers_back_consistently(bus: Bus) -> None:
    """SIGSTOP, the survivor takes over, SIGCONT: the returning tracker notices its stall,
    lets every track go and takes its workers back from the survivor's newer states. No seq is
    ever published with two different contents, and every walk still equals replay's."""
    want = paper_records()
    both = {"so-b1", "so-b2"}
    first, second = split_workers("bw", "so-b1", "so-b2", 2)
    workers = first + second
    b1 = tracker(bus, "so-b1")
    b2 = tracker(bus, "so-b2")
    try:
        publish_rows(bus.session, workers, range(0, 10))
        expected_owners = wait_for_owners(bus, workers, both, "both trackers")
        b1.popen.send_signal(signal.SIGSTOP)
        publish_rows(bus.session, workers, range(10, 20), pause_s=0.3)  # 3 s: b2 takes over
        assert tracked(bus.session) == {w: ["so-b2"] for w in workers}
        b1.popen.send_signal(signal.SIGCONT)
        wait_until("b1 back", lambda: tracked(bus.session) == expected_owners, timeout_s=20)
        publish_rows(bus.session, workers, range(20, len(ROWS)), pause_s=0.1)
        assert_every_walk_equals_replay(bus, workers, want)  # repeated seqs: same content
        assert stats(bus.session, "so-b1")["stalls"] >= 1
    finally:
        if b1.popen.poll() is None:
            b1.popen.send_signal(signal.SIGCONT)
            assert b1.stop() == 0, b1.log()
        assert b2.stop() == 0, b2.log()


def test_a_tracker_that_stops_cleanly_hands_its_workers_over(bus: Bus) -> None:
    want = paper_records()
    both = {"so-c1", "so-c2"}
    first, second = split_workers("cw", "so-c1", "so-c2", 2)
    workers = first + second
    c1 = tracker(bus, "so-c1")
    c2 = tracker(bus, "so-c2")
    try:
        publish_rows(bus.session, workers, range(0, 15))
        wait_for_owners(bus, workers, both, "both trackers")
        assert c2.stop() == 0, c2.log()  # SIGTERM: leaves the pool, publishes hand-overs
        publish_rows(bus.session, workers, range(15, len(ROWS)))
        assert_every_walk_equals_replay(bus, workers, want)
        counters = stats(bus.session, "so-c1")
        assert counters["workers_resumed_from_handover"] == 2, counters
        assert tracked(bus.session) == {w: ["so-c1"] for w in workers}
    finally:
        if c2.popen.poll() is None:
            c2.stop()
        assert c1.stop() == 0, c1.log()


def test_a_tracker_pinned_to_a_layout_is_a_pool_of_its_own(bus: Bus) -> None:
    """Both pools track every worker, each in its own namespace: the active pool's tokens and
    estimates under ``workers/``, the pinned pool's under ``pinned/{layout_id}/workers/``."""
    a = tracker(bus, "so-a")
    pin = tracker(bus, "so-pin", "--layout-id", LAYOUT_ID)
    pinned_intents = Collector(bus.session, K.all_intents(LAYOUT_ID))
    try:
        workers = [f"pw{i}" for i in range(6)]
        publish_rows(bus.session, workers, range(0, 6))

        def pinned_tracked() -> dict[str, list[str]]:
            out: dict[str, list[str]] = {}
            for key in tokens(bus.session, K.all_tracked(LAYOUT_ID)):
                parsed = K.tracked_of(key, LAYOUT_ID)
                assert parsed is not None, key
                out.setdefault(parsed[0], []).append(parsed[1])
            return out

        every = {w: ["so-a"] for w in workers}
        wait_until("every worker tracked by so-a", lambda: tracked(bus.session) == every)
        pinned_every = {w: ["so-pin"] for w in workers}
        wait_until("every worker tracked by so-pin", lambda: pinned_tracked() == pinned_every)
        assert stats(bus.session, "so-a")["trackers_live"] == 1
        assert stats(bus.session, "so-pin")["trackers_live"] == 1
        pools = tokens(bus.session, "aislesight/trackers/*/*")
        assert sorted(pools) == [
            K.tracker_member("active", "so-a"),
            K.tracker_member(f"layout-{LAYOUT_ID}", "so-pin"),
        ]
        for w in workers:  # one seq stream per key
            for items in (
                bus.intents.items(K.worker_intent(w)),
                pinned_intents.items(K.worker_intent(w, LAYOUT_ID)),
            ):
                seqs = [i["seq"] for i in items]
                assert seqs == list(range(1, len(seqs) + 1)) and seqs, w
    finally:
        pinned_intents.sub.undeclare()
        assert pin.stop() == 0, pin.log()
        assert a.stop() == 0, a.log()


def test_idle_and_departed_workers_are_expired_and_reported(bus: Bus) -> None:
    t = tracker(bus, "so-exp", "--worker-ttl-s", "1.0")
    expired = Collector(bus.session, K.all_expired())
    try:
        alive = bus.session.liveliness().declare_token(K.worker_alive("leaver"))
        publish_rows(bus.session, ["idle", "leaver"], range(0, 6))
        wait_until("both tracked", lambda: {"idle", "leaver"} <= set(tracked(bus.session)))
        alive.undeclare()
        gone = wait_until("leaver's expiry", lambda: expired.items(K.worker_expired("leaver")))
        assert gone[0]["reason"] == "gone" and gone[0]["instance"] == "so-exp"
        assert gone[0]["last_seq"] >= 1 and gone[0]["last_t_s"] == ROWS[5].pose.t_s
        late = wait_until("idle's expiry", lambda: expired.items(K.worker_expired("idle")))
        assert late[0]["reason"] == "timeout" and late[0]["idle_s"] > 1.0
        wait_until("no tracked tokens left", lambda: not tracked(bus.session))
        # a worker seen again after its expiry starts a new track
        n = len(bus.intents.items(K.worker_intent("idle")))
        publish_rows(bus.session, ["idle"], range(0, 3))
        again = wait_until(
            "idle's new track", lambda: bus.intents.items(K.worker_intent("idle"))[n:]
        )
        assert again[0]["seq"] == 1 and again[0]["step"] == 1
        counters = stats(bus.session, "so-exp")
        assert counters["workers_expired_gone"] == 1 and counters["workers_expired_timeout"] >= 1
    finally:
        expired.sub.undeclare()
        assert t.stop() == 0, t.log()


def moved_layout() -> dict[str, Any]:
    """The paper layout with one rack tile moved (off the walk): (16, 3) blocked, (12, 3) free."""
    doc = json.loads(LAYOUT.read_text())
    grid = [list(r) for r in doc["grid"]]
    row = len(grid) - 1 - 3
    assert grid[row][16] == "." and grid[row][12] == "#"
    grid[row][16], grid[row][12] = "#", "."
    doc["grid"] = ["".join(r) for r in grid]
    doc["name"] = "paper-moved"
    return doc


def test_a_layout_change_mid_walk_keeps_each_belief(bus: Bus) -> None:
    """Half the walk on the paper layout, then a rack moves: the next estimates continue the
    same track (seq and step go on) from the belief carried onto the new tables."""
    t = tracker(bus, "so-lay")
    s = bus.session
    try:
        publish_rows(s, ["mover"], range(0, 18))
        want = [r for r in paper_records() if r["detected_t_s"] <= ROWS[17].pose.t_s]
        key = K.worker_intent("mover")
        wait_until("the first half", lambda: len(by_seq(bus.intents.items(key))) >= len(want))
        first = by_seq(bus.intents.items(key))
        replay_fields_equal(first, want)
        loaded = stats(s, "so-lay")["models_loaded"]
        doc = moved_layout()
        s.put(K.layout("paper-moved"), json.dumps(doc).encode())
        wait_until("the moved tables", lambda: ready_status(s, K, "paper-moved"), timeout_s=60)
        s.put(K.layouts_active(), encode(ActiveLayout(layout_id="paper-moved")))
        wait_until("the switch", lambda: stats(s, "so-lay")["models_loaded"] > loaded)
        publish_rows(s, ["mover"], range(18, len(ROWS)))

        # what must come: the last state, carried onto the moved layout, then the rest
        moved = parse_layout_json(json.dumps(doc), "moved")
        tables = build_policy_fast(moved.layout, moved.model)
        tables = as_stored(tables, policy_key(moved.layout, moved.model), moved.model)
        model = IntentModel(moved.layout, tables, moved.hmm, moved.tracking)
        last = decode(IntentEstimate, json.dumps(first[-1]))
        old_goals = load_layout(LAYOUT).layout.goal_ids
        track = carry_track(track_from_state(last.track, len(old_goals)), old_goals, model)
        rest: list[dict[str, Any]] = []
        for row in ROWS[18:]:
            track, ests, rejection = advance(model, track, row.pose)
            assert rejection is None
            rest += [estimate_record(model, e) for e in ests]
        assert rest
        total = len(first) + len(rest)
        wait_until("the second half", lambda: len(by_seq(bus.intents.items(key))) >= total)
        second = by_seq(bus.intents.items(key))[len(first) :]
        assert [g["seq"] for g in second] == list(range(len(first) + 1, total + 1))
        assert {g["layout_id"] for g in second} == {"paper-moved"}
        for g, e in zip(second, rest, strict=True):
            assert {k: g[k] for k in e} == e, f"step {e['step']} differs"
        assert second[0]["step"] == first[-1]["step"] + 1  # the same track, not a new one
    finally:
        s.put(K.layouts_active(), encode(ActiveLayout(layout_id=LAYOUT_ID)))
        assert t.stop() == 0, t.log()


def test_a_site_prefix_keeps_sites_apart(bus: Bus) -> None:
    """Services started with --site dc-9 live under site/dc-9/aislesight; the default root
    sees none of it."""
    site = KeySpace(root_for("dc-9"))
    s = bus.session
    cache = start_service(
        "services.policy_cache", bus.endpoint, bus.log_dir, "--site", "dc-9",
        "--cache-dir", str(bus.cache_dir / "dc-9"), "--layout", str(LAYOUT),
    )  # fmt: skip
    t = start_service("services.tracker", bus.endpoint, bus.log_dir, "--site", "dc-9")
    site_intents = Collector(s, site.all_intents())
    try:
        wait_until("the site's tracker", lambda: tokens(s, site.all_services("tracker")))
        wait_until("the site's tables", lambda: ready_status(s, site, LAYOUT_ID), timeout_s=60)
        n_default = len(bus.intents.items())
        for i in range(len(ROWS)):
            p = ROWS[i].pose
            body = encode(PoseSample(t_s=p.t_s, x_m=p.x_m, y_m=p.y_m, heading_rad=p.heading_rad))
            s.put(site.worker_pose("s1"), body)
        want = paper_records()
        key = site.worker_intent("s1")
        wait_until("the site's estimates", lambda: len(site_intents.items(key)) >= len(want))
        replay_fields_equal(site_intents.items(key), want)
        assert len(bus.intents.items()) == n_default  # nothing under the default root
        ok, payload = get_one(s, site.layouts_active())
        assert ok and json.loads(payload)["layout_id"] == LAYOUT_ID
    finally:
        site_intents.sub.undeclare()
        assert t.stop() == 0, t.log()
        assert cache.stop() == 0, cache.log()


def test_the_trackers_answer_a_query_for_the_latest_estimates(bus: Bus) -> None:
    t = tracker(bus, "so-q")
    try:
        publish_rows(bus.session, ["q1", "q2"], range(0, 8))
        wait_for_rows(bus, ["q1", "q2"], paper_records(), 7)
        replies = {
            str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes())
            for r in bus.session.get(K.all_intents(), timeout=2.0)
            if r.ok is not None
        }
        for w in ("q1", "q2"):
            last = [i for i in bus.intents.items(K.worker_intent(w)) if i["track"]["resumable"]]
            assert replies[K.worker_intent(w)] == last[-1]
        ok, payload = get_one(bus.session, K.worker_intent("q2"))
        assert ok and json.loads(payload)["worker_id"] == "q2"
    finally:
        assert t.stop() == 0, t.log()
