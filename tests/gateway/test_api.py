"""The gateway's REST API and event stream against a real router, policy cache and tracker
(real processes on loopback): what it serves equals ``aislesight replay`` for the same walk."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from shared.keys import KeySpace
from tests.gateway.support import READ_KEY, Stack, stack
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROWS,
    paper_records,
    publish_rows,
    replay_fields_equal,
    wait_until,
)

K = KeySpace()


@pytest.fixture(scope="module")
def gw(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with stack(tmp_path_factory.mktemp("gateway"), "--history", "200") as s:
        yield s


@pytest.fixture(scope="module")
def walked(gw: Stack) -> list[dict[str, Any]]:
    """The paper walk published for workers ``api-1``..``api-3``; returns replay's records."""
    expected = paper_records()
    publish_rows(gw.session, ["api-1", "api-2", "api-3"], range(len(ROWS)), pause_s=0.005)
    for w in ("api-1", "api-2", "api-3"):
        wait_until(f"{w}'s last estimate", lambda w=w: seq_of(gw, w) == len(expected))
    return expected


def seq_of(gw: Stack, worker: str) -> int | None:
    r = gw.http.get(f"/api/v1/workers/{worker}")
    return r.json()["seq"] if r.status_code == 200 else None


def test_probes(gw: Stack) -> None:
    assert gw.http.get("/healthz").json() == {"status": "ok"}
    ready = gw.http.get("/readyz")
    assert ready.status_code == 200, ready.text
    assert ready.json()["checks"] == {"zenoh": True, "policy_cache": True, "tables": True}
    assert ready.json()["active_layout"] == LAYOUT_ID


def test_history_and_latest_equal_replay(gw: Stack, walked: list[dict[str, Any]]) -> None:
    history = gw.http.get("/api/v1/workers/api-1/history", params={"limit": 200}).json()
    assert history["worker_id"] == "api-1"
    replay_fields_equal(history["estimates"], walked)
    latest = gw.http.get("/api/v1/workers/api-1").json()
    assert latest == history["estimates"][-1]
    assert latest["worker_id"] == "api-1" and latest["layout_id"] == LAYOUT_ID
    short = gw.http.get("/api/v1/workers/api-1/history", params={"limit": 3}).json()
    assert [e["seq"] for e in short["estimates"]] == [34, 35, 36]


def test_worker_list_pages_and_filters(gw: Stack, walked: list[dict[str, Any]]) -> None:
    first = gw.http.get("/api/v1/workers", params={"limit": 2}).json()
    assert [w["worker_id"] for w in first["workers"]] == ["api-1", "api-2"]
    assert first["next"]
    second = gw.http.get("/api/v1/workers", params={"limit": 2, "cursor": first["next"]}).json()
    assert [w["worker_id"] for w in second["workers"]] == ["api-3"] and second["next"] is None
    row = first["workers"][0]
    last = walked[-1]
    assert (row["seq"], row["most_likely"], row["cell"]) == (len(walked), last["most_likely"],
                                                             last["cell"])  # fmt: skip
    assert row["probabilities"] == last["probabilities"] and row["stale"] is False
    by_goal = gw.http.get("/api/v1/workers", params={"goal": last["most_likely"]}).json()
    assert {w["worker_id"] for w in by_goal["workers"]} == {"api-1", "api-2", "api-3"}
    other = "G1" if last["most_likely"] != "G1" else "G2"
    assert gw.http.get("/api/v1/workers", params={"goal": other}).json()["workers"] == []
    state = "irrational" if last["most_likely"] == "irrational" else "unknown"
    n = len(gw.http.get("/api/v1/workers", params={"state": state}).json()["workers"])
    assert n == (3 if last["most_likely"] == state else 0)
    assert gw.http.get("/api/v1/workers", params={"stale": "true"}).json()["workers"] == []


@pytest.mark.parametrize(
    ("path", "status", "code"),
    [
        ("/api/v1/workers/nobody", 404, "unknown_worker"),
        ("/api/v1/workers/nobody/history", 404, "unknown_worker"),
        ("/api/v1/workers/bad%20id", 422, "invalid_request"),
        ("/api/v1/workers?cursor=%21%21", 422, "invalid_request"),
        ("/api/v1/workers?limit=0", 422, "invalid_request"),
        ("/api/v1/layouts/nowhere", 404, "unknown_layout"),
        ("/api/v1/layouts/nowhere/status", 404, "unknown_layout"),
        ("/api/v1/no-such-route", 404, "not_found"),
    ],
)
def test_errors_are_json_with_a_code(gw: Stack, path: str, status: int, code: str) -> None:
    r = gw.http.get(path)
    assert r.status_code == status, r.text
    body = r.json()
    assert body["code"] == code and body["message"] and set(body) == {"code", "message"}


def test_layouts(gw: Stack) -> None:
    listing = gw.http.get("/api/v1/layouts").json()
    assert listing["active"] == LAYOUT_ID
    entry = next(e for e in listing["layouts"] if e["layout_id"] == LAYOUT_ID)
    assert entry["active"] is True and entry["status"]["state"] == "ready"
    assert gw.http.get("/api/v1/layouts/active").json()["layout_id"] == LAYOUT_ID
    doc = gw.http.get(f"/api/v1/layouts/{LAYOUT_ID}").json()
    assert doc == json.loads(LAYOUT.read_text())
    status = gw.http.get(f"/api/v1/layouts/{LAYOUT_ID}/status").json()
    assert status["state"] == "ready" and status["progress"] == 1.0


def test_services_lists_the_live_instances_with_their_stats(gw: Stack) -> None:
    def listed() -> dict[str, Any] | None:
        found = {s["service"]: s for s in gw.http.get("/api/v1/services").json()["services"]}
        ok = {"tracker", "policy-cache", "gateway"} <= set(found)
        return found if ok and all(found[s]["stats"] for s in found) else None

    found = wait_until("every service with stats", listed)
    assert "poses_received" in found["tracker"]["stats"]["counters"]


def test_metrics_follow_prometheus_conventions(gw: Stack, walked: list[dict[str, Any]]) -> None:
    text = gw.http.get("/metrics").text
    assert "# TYPE aislesight_poses_rejected_total counter" in text
    assert "# TYPE aislesight_requests_rejected_total counter" in text
    for name in (
        "aislesight_estimates_received_total", "aislesight_tracked_workers",
        "aislesight_tracker_pose_to_estimate_seconds_bucket",
        "aislesight_estimate_age_seconds_bucket", "aislesight_sse_clients",
        "aislesight_policy_build_duration_seconds", "aislesight_http_requests_total",
        "aislesight_http_request_duration_seconds_bucket",
    ):  # fmt: skip
        assert f"\n{name}" in text, name
    received = [ln for ln in text.splitlines() if ln.startswith("aislesight_estimates_received_")]
    assert float(received[0].split()[-1]) >= 3 * len(walked)
    assert "api-1" not in text  # no worker id as a label
    assert 'route="/api/v1/workers/{worker_id}"' in text


def test_writes_need_a_write_key(gw: Stack) -> None:
    doc = json.loads(LAYOUT.read_text())
    r = gw.http.post("/api/v1/layouts", json=doc)
    assert r.status_code == 401 and r.json()["code"] == "missing_api_key"
    assert r.headers["www-authenticate"] == "Bearer"
    r = gw.http.post("/api/v1/layouts", json=doc, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and r.json()["code"] == "invalid_api_key"
    r = gw.http.post("/api/v1/layouts", json=doc, headers={"Authorization": f"Bearer {READ_KEY}"})
    assert r.status_code == 403 and r.json()["code"] == "forbidden"
    r = gw.http.put("/api/v1/layouts/active", json={"layout_id": LAYOUT_ID})
    assert r.status_code == 401


def test_a_bad_layout_is_refused_naming_the_field(gw: Stack) -> None:
    doc = json.loads(LAYOUT.read_text())
    h = gw.write_headers()
    r = gw.http.post("/api/v1/layouts", json={**doc, "cell_size_m": -1}, headers=h)
    assert r.status_code == 422 and "cell_size_m" in r.json()["message"]
    r = gw.http.post("/api/v1/layouts", json={**doc, "goals": [{"id": "x", "cell": [0, 0]}]},
                     headers=h)  # fmt: skip
    assert r.status_code == 422 and r.json()["code"] == "invalid_layout"
    r = gw.http.post("/api/v1/layouts", json=doc, params={"layout_id": "active"}, headers=h)
    assert r.status_code == 422
    r = gw.http.post("/api/v1/layouts", content=b"x" * (5 * 1024 * 1024), headers=h)
    assert r.status_code == 413 and r.json()["code"] == "body_too_large"
    r = gw.http.put("/api/v1/layouts/active", json={"layout_id": "nowhere"}, headers=h)
    assert r.status_code == 404 and r.json()["code"] == "unknown_layout"


def test_register_activate_and_come_back(gw: Stack, walked: list[dict[str, Any]]) -> None:
    doc = json.loads(LAYOUT.read_text())
    h = gw.write_headers()
    r = gw.http.post("/api/v1/layouts", json=doc, params={"layout_id": "paper-copy"}, headers=h)
    assert r.status_code == 202, r.text
    assert r.json()["layout_id"] == "paper-copy" and r.json()["status"] is not None
    wait_until(
        "paper-copy ready",
        lambda: gw.http.get("/api/v1/layouts/paper-copy/status").json().get("state") == "ready",
    )
    try:
        r = gw.http.put("/api/v1/layouts/active", json={"layout_id": "paper-copy"}, headers=h)
        assert r.status_code == 200, r.text
        assert gw.http.get("/api/v1/layouts/active").json()["layout_id"] == "paper-copy"
    finally:
        r = gw.http.put("/api/v1/layouts/active", json={"layout_id": LAYOUT_ID}, headers=h)
        assert r.status_code == 200, r.text
    wait_until("ready again", lambda: gw.http.get("/readyz").status_code == 200)


# --- events ------------------------------------------------------------------------------
class SseReader:
    """Reads an event stream on a thread; keeps ``(event, id, data)`` of every event."""

    def __init__(self, url: str, headers: dict[str, str] | None = None) -> None:
        self.events: list[tuple[str, str | None, Any]] = []
        self.comments = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._client = httpx.Client(timeout=httpx.Timeout(30.0, read=30.0))
        self._thread = threading.Thread(target=self._run, args=(url, headers or {}), daemon=True)
        self._thread.start()

    def _run(self, url: str, headers: dict[str, str]) -> None:
        try:
            self._read(url, headers)
        except (httpx.HTTPError, ValueError):
            if not self._stop.is_set():
                raise

    def _read(self, url: str, headers: dict[str, str]) -> None:
        with self._client.stream("GET", url, headers=headers) as r:
            event, eid, data = "message", None, []
            for line in r.iter_lines():
                if self._stop.is_set():
                    return
                if line == "":
                    if data:
                        with self._lock:
                            self.events.append((event, eid, json.loads("\n".join(data))))
                    event, eid, data = "message", None, []
                elif line.startswith(":"):
                    self.comments += 1
                else:
                    field, _, value = line.partition(": ")
                    if field == "event":
                        event = value
                    elif field == "id":
                        eid = value
                    elif field == "data":
                        data.append(value)

    def of(self, kind: str) -> list[tuple[str | None, Any]]:
        with self._lock:
            return [(i, d) for e, i, d in self.events if e == kind]

    def close(self) -> None:
        self._stop.set()
        self._client.close()


def test_events_stream_intents_with_ids_and_a_worker_filter(gw: Stack) -> None:
    everyone = SseReader(f"{gw.base_url}/api/v1/events")
    only = SseReader(f"{gw.base_url}/api/v1/events?worker=sse-2")
    try:
        wait_until("both streams open", lambda: everyone.comments and only.comments)
        n = len(paper_records())
        publish_rows(gw.session, ["sse-1", "sse-2"], range(len(ROWS)), pause_s=0.005)
        wait_until("every intent", lambda: len(everyone.of("intent")) >= 2 * n)
        wait_until("sse-2's intents", lambda: len(only.of("intent")) >= n)
        got = [(i, d["worker_id"], d["seq"]) for i, d in only.of("intent")]
        assert got == [(f"sse-2:{s}", "sse-2", s) for s in range(1, n + 1)]
        mine = [d for _, d in everyone.of("intent") if d["worker_id"] == "sse-1"]
        replay_fields_equal(mine, paper_records())
    finally:
        everyone.close()
        only.close()


def test_a_client_resumes_with_last_event_id(gw: Stack) -> None:
    first = SseReader(f"{gw.base_url}/api/v1/events?worker=resume-1")
    n = len(paper_records())
    try:
        wait_until("the stream", lambda: first.comments)
        publish_rows(gw.session, ["resume-1"], range(12), pause_s=0.005)
        wait_until("a few intents", lambda: len(first.of("intent")) >= 5)
    finally:
        first.close()
    last_id = first.of("intent")[4][0]
    assert last_id == "resume-1:5"
    publish_rows(gw.session, ["resume-1"], range(12, len(ROWS)), pause_s=0.005)
    wait_until("the walk's end", lambda: seq_of(gw, "resume-1") == n)
    again = SseReader(f"{gw.base_url}/api/v1/events?worker=resume-1", {"Last-Event-ID": last_id})
    try:
        wait_until("the missed intents", lambda: len(again.of("intent")) >= n - 5)
        assert [d["seq"] for _, d in again.of("intent")] == list(range(6, n + 1))
    finally:
        again.close()
    for bad in ("garbage", "nobody:5", "resume-1:999999"):
        lost = SseReader(f"{gw.base_url}/api/v1/events", {"Last-Event-ID": bad})
        try:
            wait_until("a reset event", lambda lost=lost: lost.of("reset"))
        finally:
            lost.close()


def test_rejections_reach_the_stream_and_the_metrics(gw: Stack) -> None:
    reader = SseReader(f"{gw.base_url}/api/v1/events?worker=rej-1")
    try:
        wait_until("the stream", lambda: reader.comments)
        gw.session.put(K.worker_pose("rej-1"), b"{not json")
        wait_until("the rejection", lambda: reader.of("rejected"))
        _, rejection = reader.of("rejected")[0]
        assert rejection["code"] == "malformed_json" and rejection["worker_id"] == "rej-1"
    finally:
        reader.close()
    text = gw.http.get("/metrics").text
    assert 'aislesight_poses_rejected_total{reason="malformed_json"}' in text


def test_the_layout_event_when_a_status_arrives(gw: Stack, tmp_path: Path) -> None:
    reader = SseReader(f"{gw.base_url}/api/v1/events?worker=none")
    try:
        wait_until("the stream", lambda: reader.comments)
        doc = json.loads(LAYOUT.read_text())
        r = gw.http.post("/api/v1/layouts", json=doc, params={"layout_id": "paper-event"},
                         headers=gw.write_headers())  # fmt: skip
        assert r.status_code == 202
        wait_until("a layout event", lambda: [d for _, d in reader.of("layout")
                                              if d["layout_id"] == "paper-event"])  # fmt: skip
        event = next(d for _, d in reader.of("layout") if d["layout_id"] == "paper-event")
        assert event["active"] == LAYOUT_ID and event["status"]["layout_id"] == "paper-event"
    finally:
        reader.close()
    time.sleep(0)  # nothing else to wait for


def test_a_wildcard_status_query_answers_every_layout(gw: Stack) -> None:
    replies = [r.ok for r in gw.session.get(K.all_policy_status(), timeout=2.0) if r.ok]
    keys = {str(r.key_expr) for r in replies}
    assert K.policy_status(LAYOUT_ID) in keys
    assert keys == {K.policy_status(e["layout_id"])
                    for e in gw.http.get("/api/v1/layouts").json()["layouts"]}  # fmt: skip


def test_a_gateway_started_late_knows_the_active_layout_and_its_tables(gw: Stack) -> None:
    from tests.gateway.support import gateway_ready, start_gateway
    from tests.integration.support import free_port

    port = free_port()
    late = start_gateway(gw.endpoint, port, gw.log_dir)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as http:
            wait_until("the late gateway to be ready", lambda: gateway_ready(http))
            listing = http.get("/api/v1/layouts").json()
            assert listing["active"] == LAYOUT_ID
            assert listing == gw.http.get("/api/v1/layouts").json()  # every layout, not just one
            assert len(listing["layouts"]) >= 3  # registered by the tests above
    finally:
        assert late.stop() == 0, late.log()


def test_a_gateway_started_late_knows_the_tracked_workers(
    gw: Stack, walked: list[dict[str, Any]]
) -> None:
    from tests.gateway.support import gateway_ready, start_gateway
    from tests.integration.support import free_port

    port = free_port()
    late = start_gateway(gw.endpoint, port, gw.log_dir)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as http:
            wait_until("the late gateway to be ready", lambda: gateway_ready(http))
            late_view = http.get("/api/v1/workers/api-2")
            assert late_view.status_code == 200
            assert late_view.json() == gw.http.get("/api/v1/workers/api-2").json()
    finally:
        assert late.stop() == 0, late.log()


def test_sigterm_ends_open_event_streams_and_exits_cleanly(
    gw: Stack, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An open event stream does not hold the shutdown: with a graceful-shutdown timeout of
    120 s, SIGTERM still ends the gateway well inside the 60 s that ``stop`` waits."""
    from tests.gateway.support import gateway_ready, start_gateway
    from tests.integration.support import free_port

    monkeypatch.setenv("AISLESIGHT_GATEWAY_GRACEFUL_SHUTDOWN_S", "120")
    port = free_port()
    proc = start_gateway(gw.endpoint, port, gw.log_dir)
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as http:
        wait_until("the gateway", lambda: gateway_ready(http))
    reader = SseReader(f"http://127.0.0.1:{port}/api/v1/events")
    try:
        wait_until("the stream", lambda: reader.comments)
        assert proc.stop(timeout_s=60) == 0, proc.log()  # no wait for the graceful timeout
        assert "Traceback" not in proc.log()
    finally:
        reader.close()
