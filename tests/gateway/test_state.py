"""The gateway's in-memory state: estimates per worker (deduplicated by seq), bounded
history, expiry, eviction, layouts and services; bad payloads are counted, never raised."""

from __future__ import annotations

import json
from typing import Any

from services.gateway.state import GatewayState
from shared.wire import PolicyStatus, Rejection, WorkerExpired, encode

BASE: dict[str, Any] = {
    "schema_version": 1, "layout_id": "L", "step": 1, "t_s": 0.0, "detected_t_s": 0.5,
    "cell": [1, 2], "heading": 0, "next_cell": [2, 2], "next_heading": 0, "action": "right",
    "observation": {"a": 1.0}, "consistent": {"a": True},
    "probabilities": {"a": 0.9, "unknown": 0.1, "irrational": 0.0}, "most_likely": "a",
    "phi": 1.0,
    "track": {"delta": [0.9, 0.1, 0.0], "recent": [[1.0]], "step": 1,
              "motion": {"cell": [2, 2], "heading": 0}, "resumable": True},
}  # fmt: skip


def estimate(worker: str, seq: int, step: int | None = None) -> bytes:
    return json.dumps({**BASE, "worker_id": worker, "seq": seq, "step": step or seq}).encode()


def state(**kw: int) -> GatewayState:
    return GatewayState(kw.get("history", 4), kw.get("max_workers", 100), kw.get("buffer", 64))


def test_the_latest_estimate_is_kept_as_published_and_duplicates_are_dropped() -> None:
    st = state()
    for seq in (1, 2, 2, 3, 1):
        st.on_intent(estimate("w1", seq, step=seq + 10), now_s=float(seq))
    entry = st.worker("w1")
    assert entry is not None and entry.latest.seq == 3
    assert entry.latest_json == estimate("w1", 3, step=13)
    assert st.counters["estimates_duplicate"] == 2
    assert st.counters["estimates_received"] == 3
    assert st.log.next_index == 3


def test_a_gap_in_seq_is_counted_and_a_new_track_replaces_the_old() -> None:
    st = state()
    st.on_intent(estimate("w1", 1), 0.0)
    st.on_intent(estimate("w1", 4), 0.0)
    assert st.counters["estimate_seq_gaps"] == 1
    st.on_intent(estimate("w1", 1, step=1), 0.0)  # seq and step 1: a new track
    entry = st.worker("w1")
    assert entry is not None and entry.latest.seq == 1


def test_history_is_bounded_and_resume_points_after_the_named_estimate() -> None:
    st = state(history=3)
    for seq in range(1, 6):
        st.on_intent(estimate("w1", seq), 0.0)
    history = st.history("w1", 10)
    assert history is not None and [json.loads(p)["seq"] for p in history] == [3, 4, 5]
    assert st.resume_index("w1", 4) == 4  # log index of seq 4 is 3: resume at 4
    assert st.resume_index("w1", 1) is None  # no longer in the history
    assert st.resume_index("w9", 1) is None


def test_bad_payloads_are_counted_and_change_nothing() -> None:
    st = state()
    assert st.on_intent(b"{not json", 0.0) is None
    assert st.on_intent(json.dumps({**BASE, "worker_id": "w1"}).encode(), 0.0) is None  # no seq
    assert st.on_rejected(b"[]", site_wide=False) is None
    assert st.on_expired(b'{"worker_id": 3}') is None
    assert st.on_status(b"null") is None
    assert st.on_stats(b"", 0.0) is None
    assert st.workers == {} and st.log.next_index == 0
    assert st.counters["estimates_invalid"] == 2
    for name in ("rejections_invalid", "expired_invalid", "statuses_invalid", "stats_invalid"):
        assert st.counters[name] == 1


def test_expiry_forgets_the_worker_unless_newer_estimates_arrived_since() -> None:
    st = state()
    st.on_intent(estimate("w1", 1), 0.0)
    st.on_intent(estimate("w1", 2), 0.0)
    stale = WorkerExpired(worker_id="w1", reason="timeout", idle_s=31.0, last_seq=1, instance="t")
    st.on_expired(encode(stale))
    assert st.worker("w1") is not None
    current = stale.model_copy(update={"last_seq": 2})
    st.on_expired(encode(current))
    assert st.worker("w1") is None
    assert st.log.next_index == 4  # two intents, two expired events


def test_idle_workers_are_forgotten_and_the_oldest_evicted_beyond_the_cap() -> None:
    st = state(max_workers=2)
    st.on_intent(estimate("a", 1), 0.0)
    st.on_intent(estimate("b", 1), 5.0)
    st.on_intent(estimate("c", 1), 6.0)
    assert st.worker_ids() == ["b", "c"] and st.counters["workers_evicted"] == 1
    assert st.forget_idle(now_s=10.0, forget_after_s=4.5) == 1
    assert st.worker_ids() == ["c"]


def test_rejections_go_to_the_worker_or_the_site_and_are_counted_by_code() -> None:
    st = state()
    rej = Rejection(worker_id="w1", t_s=1.0, code="off_map", message="m", key="k")
    st.on_rejected(encode(rej), site_wide=False)
    st.on_rejected(encode(rej.model_copy(update={"code": "bad_key"})), site_wide=True)
    assert st.rejected_by_code == {"off_map": 1}
    assert st.site_rejected_by_code == {"bad_key": 1}
    assert st.log.read(0, "w2")[0] == [st.log.read(1)[0][0]]  # site-wide reaches everyone


def test_only_the_policy_caches_announcements_change_the_active_layout() -> None:
    st = state()
    status = PolicyStatus(layout_id="L", state="ready", key="k")
    st.on_status(encode(status))
    assert st.layout_status("L") == status
    st.on_active(b'{"schema_version": 1, "layout_id": "L", "instance": "cache-1"}')
    assert st.active == "L"
    st.on_active(b'{"schema_version": 1, "layout_id": "M", "instance": null}')  # a request
    assert st.active == "L" and st.counters["active_requests_seen"] == 1
    frames, _ = st.log.read(0)
    assert [f.split(b"\n")[0] for f in frames] == [b"event: layout", b"event: layout"]


def test_services_come_and_go_with_their_tokens_and_keep_their_last_stats() -> None:
    st = state()
    st.on_service_token("tracker", "t1", alive=True)
    st.on_stats(b'{"schema_version":1,"service":"tracker","instance":"t1","counters":{"workers":3}}',
                2.0)  # fmt: skip
    st.on_stats(b'{"schema_version":1,"service":"tracker","instance":"gone","counters":{}}', 2.0)
    assert [s.counters for s in st.tracker_stats()] == [{"workers": 3}]
    assert st.service_alive("tracker") and not st.service_alive("policy-cache")
    st.on_service_token("tracker", "t1", alive=False)
    assert st.live_services() == []
