"""Over 10,000 hostile inputs through a real router into real service processes (policy cache,
tracker, gateway), interleaved on the same workers' keys with their valid walks
(``tests/reliability/hostile.py``, seeded). Checked: no process dies; every bad input gets
the rejection the contract names, on the right key, in order, and the counter of its code
(tracker, policy cache, gateway metrics) moves by exactly the number sent; nothing else is
rejected and no internal error is counted; every worker's estimates are exactly ``replay``'s
for the valid walk; hostile samples on the trackers' own keys of those workers (estimates,
hand-overs, expiries) are ignored without an internal error; the registered layout and the
active one are untouched; queries with odd selectors get the answers the contract promises."""

from __future__ import annotations

import json
import random
import re
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh

from shared.keys import KeySpace, pool_name
from shared.layout_file import load_layout
from shared.wire import ErrorReply, decode
from tests.gateway.support import Stack, stack
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROWS,
    Collector,
    by_seq,
    client,
    get_one,
    paper_records,
    replay_fields_equal,
    wait_until,
)
from tests.reliability import hostile

SEED = 20261215
WORKERS = 24
PER_GAP = 10
BAD_KEYS = 400
CACHE_REQUESTS = 1200
PEER_PER_WORKER = 30
POOL = pool_name(None).encode()
"""The attachment of a tracker of the default pool (a tracker reads its peers' keys only
from trackers of its pool)."""
K = KeySpace()
BLOCK = zenoh.CongestionControl.BLOCK
WINDOW = 512


class Stats:
    """The latest ``ServiceStats`` counters of every service instance."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self.latest: dict[str, dict[str, int]] = {}
        self.sub = session.declare_subscriber(K.all_service_stats(), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        body = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.latest[body["service"]] = dict(body["counters"])

    def of(self, service: str) -> dict[str, int]:
        with self._lock:
            return dict(self.latest.get(service, {}))


def metric_by_reason(text: str, name: str) -> Counter[str]:
    """``{reason: value}`` of a Prometheus counter family with a ``reason`` label."""
    found: Counter[str] = Counter()
    for m in re.finditer(rf'^aislesight_{name}_total\{{reason="([^"]+)"\}} (\S+)$', text, re.M):
        found[m.group(1)] = int(float(m.group(2)))
    return found


def delta(after: dict[str, int], before: dict[str, int], prefix: str) -> Counter[str]:
    """The change of every counter named ``prefix<code>``, by code (zeros left out)."""
    out: Counter[str] = Counter()
    for name, value in after.items():
        if name.startswith(prefix) and value != before.get(name, 0):
            out[name[len(prefix) :]] = value - before.get(name, 0)
    return out


@pytest.fixture(scope="module")
def gw(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with stack(tmp_path_factory.mktemp("fuzz")) as s:
        yield s


@pytest.fixture(scope="module")
def plan() -> dict[str, Any]:
    """Every input, in the order it is sent, and the workers with a valid walk."""
    rng = random.Random(SEED)
    floor = hostile.Floor.of(load_layout(LAYOUT).layout)
    workers = hostile.odd_worker_ids(rng, WORKERS)
    walks = hostile.walk_inputs(rng, floor, K, workers, ROWS, PER_GAP, padded_every=9)
    for worker, walk in zip(workers, walks, strict=True):
        first = next(n for n, i in enumerate(walk) if i.code is None)  # tracked from there on
        for item in hostile.peer_inputs(rng, K, worker, PEER_PER_WORKER, POOL):
            walk.insert(rng.randrange(first + 1, len(walk)), item)
    bad_keys = [
        hostile.Input(key, hostile.pose_body(1.0, 5.5, 5.5, 0.0), "bad_key", "bad_worker_id")
        for key in hostile.bad_worker_keys(rng, K, BAD_KEYS)
    ]
    cache = hostile.cache_requests(rng, K, CACHE_REQUESTS, LAYOUT_ID)
    inputs = list(hostile.interleave(rng, [*walks, bad_keys, cache]))
    return {"workers": workers, "inputs": inputs}


def send(session: zenoh.Session, inputs: list[hostile.Input], answered: Callable[[], int]) -> None:
    """Send every input, never more than ``WINDOW`` rejections ahead of those ``answered``
    (a bounded burst: what a burst beyond the machine's capacity loses is the load tests'
    subject, not this one's)."""
    sent = 0
    for n, item in enumerate(inputs):
        sent += item.code is not None
        if n % 64 == 0 and sent - answered() > WINDOW:
            floor = sent - WINDOW // 2
            wait_until("the services to catch up", lambda f=floor: answered() >= f)
        if item.payload is None:
            session.delete(item.key, congestion_control=BLOCK, attachment=item.attachment)
        else:
            session.put(
                item.key, item.payload, congestion_control=BLOCK, attachment=item.attachment
            )


def test_hostile_inputs_are_each_rejected_and_valid_walks_come_out_as_replay(
    gw: Stack, plan: dict[str, Any], request: pytest.FixtureRequest
) -> None:
    s = gw.session
    inbox = client(gw.endpoint)  # a supervisor's session, apart from the sender's
    request.addfinalizer(inbox.close)
    inputs: list[hostile.Input] = plan["inputs"]
    workers: list[str] = plan["workers"]
    bad = [i for i in inputs if i.code is not None]
    peer = [i for i in inputs if i.kind.startswith("peer_")]
    assert len(peer) == WORKERS * PEER_PER_WORKER
    assert len(bad) >= 10_000
    pose_bad = [i for i in bad if i.key.endswith("/pose")]
    cache_bad = [i for i in bad if not i.key.endswith("/pose")]
    worker_keys = {K.worker_pose(w): w for w in workers}

    stats = Stats(inbox)
    per_worker = Collector(inbox, K.all_rejected())
    site_wide = Collector(inbox, K.rejected())
    intents = Collector(inbox, K.all_intents())
    original = get_one(s, K.layout(LAYOUT_ID))
    wait_until("both services' stats", lambda: stats.of("tracker") and stats.of("policy-cache"))
    time.sleep(0.6)  # one more stats period: the baseline is the latest
    tracker0, cache0 = stats.of("tracker"), stats.of("policy-cache")
    metrics0 = gw.http.get("/metrics").text

    start = time.monotonic()
    send(s, inputs, lambda: len(per_worker.pairs()) + len(site_wide.pairs()))
    want_pose = hostile.codes(pose_bad)
    want_cache = hostile.codes(cache_bad)

    def settled() -> bool:
        t, c = stats.of("tracker"), stats.of("policy-cache")
        got_t, got_c = delta(t, tracker0, "rejected_"), delta(c, cache0, "rejected_")
        return sum(got_t.values()) >= len(pose_bad) and sum(got_c.values()) >= len(cache_bad)

    wait_until("every rejection to be counted", settled, timeout_s=120)
    wait_until(
        "every site-wide rejection", lambda: len(site_wide.items()) >= BAD_KEYS + len(cache_bad)
    )
    valid_per_worker = len(paper_records())

    def estimates(worker: str) -> list[Any]:  # the trackers' own, not the hostile ones
        items = intents.items(K.worker_intent(worker))
        return [v for v in items if isinstance(v, dict) and "probabilities" in v]

    wait_until(
        "every estimate",
        lambda: sum(len(estimates(w)) for w in workers) >= WORKERS * valid_per_worker,
        timeout_s=60,
    )
    elapsed = time.monotonic() - start
    time.sleep(1.2)  # anything extra would have arrived by now (two stats periods)

    for name, proc in gw.procs.items():
        assert proc.popen.poll() is None, f"{name} died:\n{proc.log()[-4000:]}"

    # counters: exactly one per input, by code; no internal error anywhere
    tracker1, cache1 = stats.of("tracker"), stats.of("policy-cache")
    assert delta(tracker1, tracker0, "rejected_") == want_pose
    assert delta(cache1, cache0, "rejected_") == want_cache
    assert tracker1["internal_errors"] == tracker0["internal_errors"]
    assert cache1["internal_errors"] == cache0["internal_errors"]
    valid = [i for i in inputs if i.code is None and not i.kind.startswith("peer_")]
    # hostile estimates, hand-overs and expiries of tracked workers were read and ignored
    assert tracker1["foreign_intents_for_tracked"] > tracker0["foreign_intents_for_tracked"]
    assert tracker1["tracks_found_stale"] == tracker0["tracks_found_stale"]
    assert tracker1["poses_accepted"] - tracker0["poses_accepted"] == len(valid)

    # per-worker rejections: on the worker's key, in the order sent, with the code promised
    got: dict[str, list[str]] = {}
    for key, r in per_worker.pairs():
        worker = K.worker_of(key, "rejected")
        assert worker in workers and r["worker_id"] == worker, (key, r)
        assert r["key"] == K.worker_pose(worker)
        got.setdefault(worker, []).append(r["code"])
    for worker in workers:
        sent = [i for i in pose_bad if worker_keys.get(i.key) == worker]
        assert got.get(worker, []) == [i.code for i in sent], worker

    # site-wide rejections: each publisher's in the order sent
    site = site_wide.pairs()
    assert all(r["worker_id"] is None for _, r in site)
    bad_key_poses = [(r["key"], r["code"]) for _, r in site if "/workers/" in r["key"]]
    assert bad_key_poses == [(i.key, i.code) for i in pose_bad if i.key not in worker_keys]
    cache_got = [(r["key"], r["code"]) for _, r in site if "/workers/" not in r["key"]]
    assert cache_got == [(i.key, i.code) for i in cache_bad]

    # the gateway counted every one of them by code
    metrics1 = gw.http.get("/metrics").text
    per_worker_codes = hostile.codes([i for i in pose_bad if i.key in worker_keys])
    site_codes = want_cache + Counter({"bad_key": BAD_KEYS})
    got_poses = metric_by_reason(metrics1, "poses_rejected")
    got_poses.subtract(metric_by_reason(metrics0, "poses_rejected"))
    got_site = metric_by_reason(metrics1, "requests_rejected")
    got_site.subtract(metric_by_reason(metrics0, "requests_rejected"))
    assert +got_poses == per_worker_codes
    assert +got_site == site_codes

    # every valid walk came out exactly as replay gives it
    want = paper_records()
    for worker in workers:
        mine = estimates(worker)
        assert len(mine) == len(want), worker
        replay_fields_equal(by_seq(mine), want)

    # nothing a hostile input did changed what is registered and active
    assert get_one(s, K.layout(LAYOUT_ID)) == original
    ok, active = get_one(s, K.layouts_active())
    assert ok and json.loads(active)["layout_id"] == LAYOUT_ID
    print(f"{len(inputs)} inputs ({len(bad)} hostile) handled in {elapsed:.1f} s")


ODD_SELECTORS = [
    (K.root + "/policy/nope", "unknown_layout"),
    (K.root + "/policy/nope?garbage=%00&x", "unknown_layout"),
    (K.root + "/layouts/nope", "unknown_layout"),
    (K.root + "/policy/nope/status", "unknown_layout"),
    (K.root + "/policy/" + "x" * 129, "bad_key"),
    (K.root + "/policy/*", "bad_key"),
    (K.root + "/layouts/" + "y" * 200, "bad_key"),
    (K.root + "/layouts/bad-q", "failed"),
    (K.root + "/policy/bad-q", "failed"),
    (K.root + "/layouts/" + LAYOUT_ID + "?x=1;y=2", None),
    (K.root + "/layouts/active?", None),
    (K.root + "/policy/" + LAYOUT_ID + "/status", None),
    (K.root + "/policy/*/status?_time=[now(-1h)..]", None),
    (K.root + "/policy/bad-$*/status", None),
]
"""``get`` selectors and the error code of the policy cache's reply (``None``: ok replies)."""


def test_queries_with_odd_selectors_get_their_answer(gw: Stack) -> None:
    s = gw.session
    s.put(K.layout("bad-q"), b"{not a layout")
    wait_until("bad-q refused", lambda: get_one(s, K.policy_status("bad-q"))[0])
    stats = Stats(s)
    wait_until("the cache's stats", lambda: stats.of("policy-cache"))
    time.sleep(0.6)
    before = stats.of("policy-cache")
    rounds = 20
    for _ in range(rounds):
        for selector, code in ODD_SELECTORS:
            replies = list(s.get(selector, timeout=5.0))
            assert replies, selector
            for reply in replies:
                if code is None:
                    assert reply.ok is not None, (selector, reply.err and reply.err.payload)
                else:
                    assert reply.err is not None, selector
                    err = decode(ErrorReply, reply.err.payload.to_bytes())
                    assert err.code == code, (selector, err)
    want = Counter(c for _, c in ODD_SELECTORS if c is not None)
    want = Counter({k: v * rounds for k, v in want.items()})
    wait_until(
        "the error replies' counters",
        lambda: (
            sum(delta(stats.of("policy-cache"), before, "error_replies_").values())
            >= sum(want.values())
        ),
    )
    time.sleep(1.2)
    assert delta(stats.of("policy-cache"), before, "error_replies_") == want
    assert stats.of("policy-cache")["internal_errors"] == before["internal_errors"]
    for name, proc in gw.procs.items():
        assert proc.popen.poll() is None, f"{name} died:\n{proc.log()[-4000:]}"
