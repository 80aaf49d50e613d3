"""Slow consumers: a zenoh subscriber (its own process) whose callback stops returning, and an
SSE client with a 4 KiB receive window that never reads. The other subscribers of the same
estimates, one zenoh session and one SSE client, get every estimate either way; their pose ->
estimate latency with and without the slow ones is measured and printed (not asserted)."""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.wire import PoseSample, encode
from tests.integration.support import (
    ROWS,
    Proc,
    TimedCollector,
    by_seq,
    paper_records,
    ready_status,
    replay_fields_equal,
    wait_until,
)
from tests.reliability.stack import K, SseReader, Stack, stack

STALLING_SUBSCRIBER = """
import json, sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("client"))
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
never = threading.Event()
def stall(sample):
    print("stalled", flush=True)
    never.wait()  # stops reading: zenoh's queue for this session fills up
sub = s.declare_subscriber(sys.argv[2], stall)
print("subscribed", flush=True)
never.wait()
"""
WORKERS = 10


def walk(st: Stack, prefix: str) -> dict[float, float]:
    """WORKERS workers walk the paper rows, 0.1 s apart; returns row ``t_s`` -> put time."""
    sent: dict[float, float] = {}
    for row in ROWS:
        p = row.pose
        body = encode(PoseSample(t_s=p.t_s, x_m=p.x_m, y_m=p.y_m, heading_rad=p.heading_rad))
        sent[p.t_s] = time.monotonic()
        for i in range(WORKERS):
            st.s.put(K.worker_pose(f"{prefix}{i}"), body)
        time.sleep(0.1)
    return sent


def latencies_ms(arrivals: list[tuple[float, Any]], sent: dict[float, float]) -> np.ndarray:
    return np.array([(t - sent[v["detected_t_s"]]) * 1000 for t, v in arrivals])


def phase(st: Stack, fast: TimedCollector, sse: SseReader, prefix: str) -> tuple[Any, Any]:
    """One walk; every worker's estimates complete and equal replay's at both subscribers;
    returns the zenoh and SSE latencies (ms)."""
    want = paper_records()
    sent = walk(st, prefix)
    workers = [f"{prefix}{i}" for i in range(WORKERS)]

    def complete() -> bool:
        return all(len(by_seq(fast.items(K.worker_intent(w)))) >= len(want) for w in workers)

    wait_until(f"phase {prefix}: every estimate on zenoh", complete)
    zenoh_lat = []
    for w in workers:
        replay_fields_equal(by_seq(fast.items(K.worker_intent(w))), want)
        zenoh_lat.append(latencies_ms(fast.timed(K.worker_intent(w)), sent))

    def on_sse() -> list[Any]:
        return [e for e in sse.events("intent") if e.data["worker_id"].startswith(prefix)]

    wait_until(
        f"phase {prefix}: every estimate on SSE", lambda: len(on_sse()) >= len(want) * WORKERS
    )
    for w in workers:
        assert [e.data["seq"] for e in on_sse() if e.data["worker_id"] == w] == list(
            range(1, len(want) + 1)
        )
    sse_lat = latencies_ms([(e.at, e.data) for e in on_sse()], sent)
    return np.concatenate(zenoh_lat), sse_lat


def summary(name: str, before: Any, after: Any) -> str:
    b50, b99 = np.percentile(before, [50, 99])
    a50, a99 = np.percentile(after, [50, 99])
    return (
        f"{name}: without the slow consumers p50 {b50:.1f} ms p99 {b99:.1f} ms; with them "
        f"p50 {a50:.1f} ms p99 {a99:.1f} ms (ratio p50 {a50 / b50:.2f}, p99 {a99 / b99:.2f})"
    )


def test_a_stalled_subscriber_or_sse_client_does_not_slow_the_others(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AISLESIGHT_GATEWAY_SSE_BUFFER", "256")  # the stalled client falls behind
    with stack(tmp_path) as st:
        st.start_cache()
        st.start_tracker("sc1")
        st.start_gateway()
        wait_until("the tables", lambda: ready_status(st.s, K, "paper-20x20"), timeout_s=60)
        wait_until("the gateway ready", st.ready, timeout_s=60)
        fast = TimedCollector(st.s, K.all_intents())
        sse = SseReader(st.base_url)
        stalled_sse = None
        try:
            wait_until("the SSE client", lambda: st.metric("aislesight_sse_clients") >= 1)
            before = phase(st, fast, sse, "free")

            slow = Proc(
                "stalling-subscriber",
                [sys.executable, "-c", STALLING_SUBSCRIBER, st.endpoint, K.all_intents()],
                st.log_dir,
            )
            st.procs["stalling-subscriber"] = slow
            wait_until("the stalling subscriber", lambda: "subscribed" in slow.log())
            stalled_sse = socket.socket()
            stalled_sse.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            stalled_sse.connect(("127.0.0.1", st.http_port))
            stalled_sse.sendall(b"GET /api/v1/events HTTP/1.1\r\nHost: slow\r\n\r\n")
            wait_until("the stalled SSE client", lambda: st.metric("aislesight_sse_clients") >= 2)
            after = phase(st, fast, sse, "slow")
            assert "stalled" in slow.log()  # it did get a sample, and stopped there
            assert slow.popen.poll() is None

            print(summary("zenoh subscriber", before[0], after[0]))
            print(summary("SSE client", before[1], after[1]))
            dropped = st.metric("aislesight_sse_clients_dropped_total")
            print(f"SSE clients dropped by the gateway: {dropped:.0f}")
        finally:
            if stalled_sse is not None:
                stalled_sse.close()
            sse.close()
