"""docs/contract.md, checked the way a supervisor written from it alone would: a real router,
the policy cache, a tracker of the active layout and a tracker pinned to the same layout, as
real processes on loopback."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from services.policy_cache.app import COUNTERS as CACHE_COUNTERS
from services.tracker.stats import COUNTERS, GAUGES, POSE_TO_ESTIMATE_BUCKETS_S
from shared.keys import KeySpace
from shared.wire import ActiveLayout, ErrorReply, PolicyStatus, PoseSample, decode, encode
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROOT,
    ROWS,
    Collector,
    Proc,
    client,
    free_port,
    get_one,
    paper_records,
    policy_status,
    publish_rows,
    ready_status,
    replay_fields_equal,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()
CONTRACT = (ROOT / "docs" / "contract.md").read_text()
TINY = {
    "name": "tiny",
    "grid": ["....", ".##.", "...."],
    "goals": [{"id": "n", "cell": [1, 2]}, {"id": "s", "cell": [2, 0]}],
}
TTL_S = 1.5


@dataclass
class Site:
    endpoint: str
    log_dir: Path
    session: zenoh.Session
    procs: dict[str, Proc]
    first_stats: dict[str, dict[str, Any]]
    """The first ``ServiceStats`` each instance published (before any pose)."""

    def start(self, name: str, module: str, *extra: str) -> Proc:
        self.procs[name] = start_service(module, self.endpoint, self.log_dir, *extra)
        return self.procs[name]


class FirstStats:
    """The first stats message of every instance (recorded from before the services start)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.seen: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(K.root + "/services/*/*/stats", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        body = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.seen.setdefault(body["instance"], body)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    base = tmp_path_factory.mktemp("contract")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log_dir = base / "logs"
    log_dir.mkdir()
    router = start_router(endpoint, log_dir)
    session = None
    site_: Site | None = None
    try:
        session = client(endpoint)
        first = FirstStats(session)
        site_ = Site(endpoint, log_dir, session, {"router": router}, first.seen)
        site_.start(
            "tracker", "services.tracker", "--instance", "ca", "--stats-period-s", "0.25",
            "--worker-ttl-s", str(TTL_S),
        )  # fmt: skip
        site_.start(
            "pinned", "services.tracker", "--instance", "cp", "--layout-id", LAYOUT_ID,
            "--stats-period-s", "0.25",
        )  # fmt: skip
        wait_until("both trackers' stats", lambda: {"ca", "cp"} <= set(first.seen))
        site_.start(
            "cache", "services.policy_cache", "--instance", "cc", "--cache-dir",
            str(base / "cache"), "--layout", str(LAYOUT), "--stats-period-s", "0.25",
        )  # fmt: skip
        wait_until("the paper tables", lambda: ready_status(session, K, LAYOUT_ID), timeout_s=60)
        wait_until("the trackers", lambda: len(tokens(session, K.all_tracker_members())) == 2)
        yield site_
        for name in ("pinned", "tracker", "cache"):
            assert site_.procs[name].stop() == 0, site_.procs[name].log()
    finally:
        if session is not None:
            session.close()
        if site_ is not None:
            for p in list(site_.procs.values())[::-1]:
                if p.popen.poll() is None:
                    p.stop()
        elif router.popen.poll() is None:
            router.stop()


def stats_of(site: Site, service: str, instance: str) -> dict[str, Any]:
    c = Collector(site.session, K.service_stats(service, instance))
    try:
        return dict(wait_until(f"{instance}'s stats", c.items, timeout_s=5)[-1])
    finally:
        c.sub.undeclare()


def pose(t_s: float, x_m: float, y_m: float, heading_rad: float | None = 0.0, **kw: Any) -> bytes:
    return encode(PoseSample(t_s=t_s, x_m=x_m, y_m=y_m, heading_rad=heading_rad, **kw))


def tracked_by(session: zenoh.Session, worker: str, layout_id: str | None = None) -> list[str]:
    pattern = K.worker_tracked(worker, "any", layout_id).rsplit("/", 1)[0] + "/*"
    return sorted(k.rsplit("/", 1)[1] for k in tokens(session, pattern))


# --- one key, one seq stream ---------------------------------------------------------------
def test_a_pinned_pool_publishes_under_its_layout_and_workers_intent_is_one_stream(
    site: Site,
) -> None:
    """Both pools track the same walk on the same layout; ``workers/*/intent`` carries exactly
    the active pool's stream (seq 1, 2, 3, ... once each), the pinned pool's goes to
    ``pinned/{layout_id}/...``; each worker has one ``tracked`` token per namespace."""
    s = site.session
    active = Collector(s, K.all_intents())
    pinned = Collector(s, K.all_intents(LAYOUT_ID))
    try:
        want = paper_records()
        publish_rows(s, ["one"], range(len(ROWS)))
        for c, ns in ((active, None), (pinned, LAYOUT_ID)):
            key = K.worker_intent("one", ns)
            wait_until(f"the walk on {key}", lambda c=c, key=key: len(c.items(key)) >= len(want))
            time.sleep(0.2)
            got = c.items(key)
            assert [g["seq"] for g in got] == list(range(1, len(want) + 1)), key  # no repeats
            replay_fields_equal(got, want)
        assert [k for k, _ in active.pairs()] == [K.worker_intent("one")] * len(want)
        assert tokens(s, K.all_tracked()) == [K.worker_tracked("one", "ca")]
        assert tokens(s, K.all_tracked(LAYOUT_ID)) == [K.worker_tracked("one", "cp", LAYOUT_ID)]
        assert tokens(s, K.all_pinned_trackers()) == [K.pinned_tracker(LAYOUT_ID, "cp")]
    finally:
        active.sub.undeclare()
        pinned.sub.undeclare()


def test_a_custom_pool_pinned_elsewhere_keeps_its_poses(site: Site) -> None:
    """A tracker pinned with ``--layout-id side --pool custom``: the active pool leaves poses
    for ``side`` to it (no ``wrong_layout``), whatever the pinned pool's name."""
    s = site.session
    s.put(K.layout("side"), json.dumps(TINY | {"name": "side"}).encode())
    wait_until("the side tables", lambda: ready_status(s, K, "side"), timeout_s=60)
    rejected = Collector(s, K.worker_rejected("cu1"))
    side = Collector(s, K.all_intents("side"))
    proc = site.start(
        "custom", "services.tracker", "--instance", "cx", "--layout-id", "side", "--pool", "custom"
    )
    try:
        wait_until("the pinned token", lambda: tokens(s, K.pinned_tracker("side", "cx")))
        wait_until("the pool token", lambda: tokens(s, K.tracker_member("custom", "cx")))
        time.sleep(0.3)  # the active tracker has seen the token too
        s.put(K.worker_pose("cu1"), pose(0.0, 0.5, 0.5, layout_id="side"))
        s.put(K.worker_pose("cu1"), pose(1.0, 1.5, 0.5, layout_id="side"))
        s.put(K.worker_pose("cu1"), pose(2.0, 1.5, 0.5, layout_id="nowhere"))  # nobody's
        got = wait_until("the side estimate", lambda: side.items(K.worker_intent("cu1", "side")))
        assert [(g["layout_id"], g["action"]) for g in got] == [("side", "right")]
        refused = wait_until("the wrong_layout rejection", rejected.items)
        time.sleep(0.3)
        assert [r["code"] for r in rejected.items()] == ["wrong_layout"]
        assert "'nowhere'" in refused[0]["message"]
    finally:
        assert proc.stop() == 0, proc.log()
        rejected.sub.undeclare()
        side.sub.undeclare()


# --- poses ---------------------------------------------------------------------------------
def test_poses_are_decoded_strictly(site: Site) -> None:
    s = site.session
    key = K.worker_pose("strict")
    rejected = Collector(s, K.worker_rejected("strict"))
    intents = Collector(s, K.worker_intent("strict"))
    try:
        s.put(key, pose(0.0, 5.5, 5.5))
        for bad in (
            b'{"t_s": 1, "x_m": 6.5, "y_m": 5.5, "heading_rad": 0}',
            b'{"schema_version": 1, "t_s": 1, "x_m": true, "y_m": 5.5}',
            b'{"schema_version": 1, "t_s": 1, "x_m": 6.5, "y_m": "5.5"}',
            b'{"schema_version": 0, "t_s": 1, "x_m": 6.5, "y_m": 5.5}',
            b'{"schema_version": 1, "t_s": 1, "x_m": 6.5, "y_m": 5.5, "layout_id": 3}',
        ):
            s.put(key, bad)
        # a newer version with a field this tracker does not know is accepted
        s.put(key, b'{"schema_version": 2, "t_s": 1, "x_m": 6.5, "y_m": 5.5, "heading_rad": 0,'
                   b' "floor": 3}')  # fmt: skip
        got = wait_until("the five rejections", lambda: len(rejected.items()) >= 5)
        got = rejected.items()
        assert [r["code"] for r in got] == ["invalid_payload"] * 5
        fields = ("schema_version", "x_m", "y_m", "schema_version", "layout_id")
        for r, field in zip(got, fields, strict=True):
            assert field in r["message"] and r["t_s"] is None and r["key"] == key
        assert "required" in got[0]["message"].lower()
        est = wait_until("the estimate of the newer pose", intents.items)
        assert [(e["action"], e["cell"], e["next_cell"]) for e in est] == [
            ("right", [5, 5], [6, 5])
        ]
    finally:
        rejected.sub.undeclare()
        intents.sub.undeclare()


def test_a_pose_on_a_bad_worker_key_is_rejected_once_per_namespace(site: Site) -> None:
    s = site.session
    bad = f"{K.root}/workers/{'x' * 129}/pose"
    site_wide = Collector(s, K.rejected())
    pinned = Collector(s, K.rejected(LAYOUT_ID))
    try:
        s.put(bad, pose(0.0, 5.5, 5.5))
        got = wait_until("the bad_key rejection", site_wide.items)
        wait_until("the pinned pool's", pinned.items)
        time.sleep(0.3)
        for c in (site_wide, pinned):
            [r] = c.items()
            assert (r["code"], r["worker_id"], r["key"], r["t_s"]) == ("bad_key", None, bad, None)
        assert got[0]["schema_version"] == 1
    finally:
        site_wide.sub.undeclare()
        pinned.sub.undeclare()


def test_estimates_carry_the_trackers_timestamp(site: Site) -> None:
    """Stamped by the tracker's session (not by the router on the way): consumers can tell
    an estimate's age."""
    s = site.session
    stamps: list[Any] = []
    sub = s.declare_subscriber(K.worker_intent("stamped"), lambda smp: stamps.append(smp.timestamp))
    try:
        publish_rows(s, ["stamped"], range(6))
        wait_until("stamped estimates", lambda: stamps)
        routers = {str(z) for z in s.info.routers_zid()}
        assert routers
        for ts in stamps:
            assert ts is not None
            assert str(ts).split("/")[1] not in routers
            assert abs(ts.get_time().timestamp() - time.time()) < 10.0
    finally:
        sub.undeclare()


def test_worker_ttl_counts_from_the_last_accepted_pose(site: Site) -> None:
    """Rejected poses do not keep a track alive; a worker with no accepted pose has no track:
    no ``tracked`` token, no ``expired``."""
    s = site.session
    expired = Collector(s, K.all_expired())
    try:
        s.put(K.worker_pose("ttl-a"), pose(0.0, 5.5, 5.5))
        wait_until("ttl-a's token", lambda: tracked_by(s, "ttl-a") == ["ca"])
        t0 = time.monotonic()
        t = 1.0
        while not expired.items(K.worker_expired("ttl-a")):  # expired while still rejecting
            assert time.monotonic() - t0 < TTL_S + 2.5, "ttl-a was kept alive"
            s.put(K.worker_pose("ttl-a"), pose(t, 100.0, 5.5))  # off the map: rejected
            s.put(K.worker_pose("ttl-b"), pose(t, 100.0, 5.5))
            assert not tracked_by(s, "ttl-b")
            t += 0.2
            time.sleep(0.2)
        gone = expired.items(K.worker_expired("ttl-a"))
        assert gone[0]["reason"] == "timeout" and gone[0]["idle_s"] > TTL_S
        assert gone[0]["last_t_s"] == 0.0 and gone[0]["last_seq"] == 0
        assert not tracked_by(s, "ttl-a")
        assert expired.items(K.worker_expired("ttl-b")) == []
    finally:
        expired.sub.undeclare()


# --- the policy cache ----------------------------------------------------------------------
def test_every_refused_request_is_answered_on_rejected(site: Site) -> None:
    s = site.session
    rejected = Collector(s, K.rejected())
    active = Collector(s, K.layouts_active())
    try:
        requests: list[tuple[str, bytes | None, str]] = [
            (f"{K.root}/layouts/{'x' * 129}", json.dumps(TINY).encode(), "bad_key"),
            (f"{K.root}/layouts/a/b", json.dumps(TINY).encode(), "bad_key"),
            (K.layout("tiny"), None, "not_a_put"),
            (K.layout("no-doc"), b"\xff not a document", "invalid_layout"),
            (K.layouts_active(), b"{not json", "malformed_json"),
            (K.layouts_active(), b'{"schema_version": 1}', "invalid_payload"),
            (K.layouts_active(), encode(ActiveLayout(layout_id="nope")), "unknown_layout"),
            (
                K.layouts_active(),
                encode(ActiveLayout(layout_id=LAYOUT_ID, instance="impostor")),
                "not_a_request",
            ),
        ]
        for key, payload, _ in requests:
            if payload is None:
                s.delete(key)
            else:
                s.put(key, payload)
        wait_until("every refusal", lambda: len(rejected.items()) >= len(requests))
        time.sleep(0.3)
        got = rejected.items()
        assert [(r["key"], r["code"]) for r in got] == [(k, c) for k, _, c in requests]
        assert all(r["worker_id"] is None and r["message"] for r in got)

        # followers can tell requests (no instance) from the cache's announcements, and the
        # cache announced nothing after refusing
        def announcements() -> list[dict[str, Any]]:
            return [a for a in active.items() if a.get("instance") == "cc"]

        assert announcements() == []
        # an accepted request is answered by an announcement, even for the active layout
        s.put(K.layouts_active(), encode(ActiveLayout(layout_id=LAYOUT_ID)))
        ann = wait_until("the announcement", announcements)
        assert ann == [{"schema_version": 1, "layout_id": LAYOUT_ID, "instance": "cc"}]
        ok, payload = get_one(s, K.layouts_active())
        assert ok and json.loads(payload) == ann[0]
    finally:
        rejected.sub.undeclare()
        active.sub.undeclare()


def test_an_invalid_document_fails_consistently(site: Site) -> None:
    """Status, ``get policy/{id}`` and ``get layouts/{id}`` agree; a refused document never
    replaces a registered one."""
    s = site.session
    rejected = Collector(s, K.rejected())
    try:
        s.put(K.layout("broken"), b'{"name": "broken", "grid": []}')
        failed = wait_until("the failed status", lambda: policy_status(s, K, "broken"))
        assert failed.state == "failed" and "grid" in failed.message
        for key in (K.policy("broken"), K.layout("broken")):
            ok, payload = get_one(s, key)
            err = decode(ErrorReply, payload)
            assert not ok and err.code == "failed" and "grid" in err.message, key
        before = ready_status(s, K, LAYOUT_ID)
        s.put(K.layout(LAYOUT_ID), b'{"name": "paper-20x20", "grid": ["#"]}')
        wait_until("two refusals", lambda: len(rejected.items()) >= 2)
        assert [r["code"] for r in rejected.items()] == ["invalid_layout"] * 2
        assert ready_status(s, K, LAYOUT_ID) == before
        ok, payload = get_one(s, K.layout(LAYOUT_ID))
        assert ok and payload == LAYOUT.read_bytes()
        ok, payload = get_one(s, K.policy("never-put"))
        assert not ok and decode(ErrorReply, payload).code == "unknown_layout"
        ok, payload = get_one(s, K.layout("never-put"))
        assert not ok and decode(ErrorReply, payload).code == "unknown_layout"
        ok, payload = get_one(s, K.policy_status("never-put"))
        assert not ok and decode(ErrorReply, payload).code == "unknown_layout"
    finally:
        rejected.sub.undeclare()


def test_every_registration_publishes_the_status(site: Site) -> None:
    """Re-registering an identical document publishes its (ready) status again; a new one
    goes building (``queued``, then the build's phases, ``cached``, ``nbytes``, ``build_s``
    null) to ready; the key's id wins over the document's ``name``."""
    s = site.session
    status = Collector(s, K.all_policy_status())
    try:
        s.put(K.layout(LAYOUT_ID), LAYOUT.read_bytes())
        again = wait_until("the status again", lambda: status.items(K.policy_status(LAYOUT_ID)))
        assert again[0]["state"] == "ready" and again[0]["key"] == ready_status(s, K, LAYOUT_ID).key
        doc = TINY | {"name": "some-other-name", "grid": ["......", ".##...", "......"]}
        s.put(K.layout("key-wins"), json.dumps(doc).encode())
        key = K.policy_status("key-wins")
        wait_until("key-wins ready", lambda: any(x["state"] == "ready" for x in status.items(key)))
        seen = [decode(PolicyStatus, json.dumps(x)) for x in status.items(key)]
        building, ready = seen[:-1], seen[-1]
        assert building[0].phase == "queued" and building[0].progress == 0.0
        assert {b.phase for b in building} <= {"queued", "vision-biased paths", "value iteration"}
        for b in building:
            assert b.state == "building" and b.key == ready.key
            assert (b.cached, b.nbytes, b.build_s) == (None, None, None)
        assert (ready.phase, ready.progress, ready.cached) == ("done", 1.0, False)
        assert ready.nbytes and ready.build_s is not None
        ok, payload = get_one(s, K.layout("key-wins"))
        assert ok and json.loads(payload)["name"] == "some-other-name"
        ok, payload = get_one(s, K.layout("some-other-name"))
        assert not ok and decode(ErrorReply, payload).code == "unknown_layout"
    finally:
        status.sub.undeclare()


# --- stats ---------------------------------------------------------------------------------
def documented_counters(service: str) -> set[str]:
    """The counter names of one service's table in docs/contract.md."""
    section = CONTRACT.split(f"<!-- counters:{service} -->")[1].split("<!-- /counters -->")[0]
    names: set[str] = set()
    for row in re.findall(r"^\| `([^|]+)` \|", section, flags=re.M):
        names |= set(re.findall(r"[a-z_]+", row.replace("`", " ")))
    return names


def test_every_counter_is_present_from_the_start_and_documented(site: Site) -> None:
    tracker_names = set(COUNTERS) | set(GAUGES)
    for inst in ("ca", "cp"):
        first = site.first_stats[inst]
        assert set(first["counters"]) == tracker_names, inst
        assert all(first["counters"][k] == 0 for k in COUNTERS), inst
    assert set(site.first_stats["cc"]["counters"]) == set(CACHE_COUNTERS)
    assert documented_counters("tracker") == tracker_names
    assert documented_counters("policy-cache") == set(CACHE_COUNTERS)
    # after all the traffic of this module: still exactly the declared set
    now = stats_of(site, "tracker", "ca")
    assert set(now["counters"]) == tracker_names
    assert now["counters"]["rejected_invalid_payload"] >= 5
    assert set(stats_of(site, "policy-cache", "cc")["counters"]) == set(CACHE_COUNTERS)


def test_the_pose_to_estimate_histogram(site: Site) -> None:
    now = stats_of(site, "tracker", "ca")
    h = now["histograms"]["pose_to_estimate"]
    assert h["buckets_s"] == list(POSE_TO_ESTIMATE_BUCKETS_S)
    assert len(h["counts"]) == len(h["buckets_s"]) + 1
    assert sum(h["counts"]) == h["count"] == now["counters"]["intents_published"] > 0
    assert 0.0 < h["sum_s"] < h["count"] * 1.0
    assert site.first_stats["ca"]["histograms"]["pose_to_estimate"]["count"] == 0
