"""The gateway is killed (SIGKILL) mid-walk and started again: ``/readyz`` comes back, an SSE
client that resumes from an estimate the new gateway no longer holds gets ``reset`` (then the
snapshot holds the newest estimate, and the live events go on from it without a gap); one that
resumes from the newest estimate gets every later one, without a reset. The dashboard's
reconnection: ``test_the_page_recovers_when_the_gateway_restarts`` in
``tests/gateway/test_dashboard.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx

from tests.integration.support import (
    TimedCollector,
    by_seq,
    publish_rows,
    ready_status,
    wait_until,
)
from tests.reliability.stack import K, SseReader, kill, recovery, stack

WORKER = "gw1"


def seqs(reader: SseReader) -> list[int]:
    return [int(e.id.rsplit(":", 1)[1]) for e in reader.events("intent") if e.id]


def test_readyz_and_sse_clients_recover_after_the_gateway_is_killed(tmp_path: Path) -> None:
    with stack(tmp_path) as st:
        st.start_cache()
        st.start_tracker("gt1")
        st.start_gateway()
        wait_until("the tables", lambda: ready_status(st.s, K, "paper-20x20"), timeout_s=60)
        wait_until("the gateway ready", st.ready, timeout_s=60)
        intents = TimedCollector(st.s, K.all_intents())
        key = K.worker_intent(WORKER)
        first = SseReader(st.base_url, path=f"/api/v1/events?worker={WORKER}")
        readers = [first]
        try:
            wait_until("the SSE client", lambda: st.metric("aislesight_sse_clients") >= 1)
            publish_rows(st.s, [WORKER], range(0, 10))
            wait_until("estimates on SSE", lambda: len(seqs(first)) >= 3)
            time.sleep(0.3)  # the walk's last estimates so far reach the client
            kill(st.procs["gateway"])
            killed_at = time.monotonic()
            assert first.ended.wait(10), "the SSE stream did not end when the gateway died"
            seen = seqs(first)
            assert seen == list(range(1, len(seen) + 1))
            publish_rows(st.s, [WORKER], range(10, 20))  # published while the gateway is down
            wait_until("the walk so far", lambda: len(by_seq(intents.items(key))) > len(seen))
            time.sleep(0.5)
            newest = by_seq(intents.items(key))[-1]["seq"]
            assert newest > seen[-1]

            st.start_gateway()
            restarted_at = time.monotonic()
            recovery("/readyz 200 after the restart", restarted_at, st.ready)
            print(f"gateway down for {restarted_at - killed_at:.2f} s")
            snapshot = httpx.get(f"{st.base_url}/api/v1/workers/{WORKER}", timeout=5).json()
            assert snapshot["seq"] == newest  # asked the tracker at start-up

            stale = SseReader(
                st.base_url, f"{WORKER}:{seen[-1]}", f"/api/v1/events?worker={WORKER}"
            )
            fresh = SseReader(st.base_url, f"{WORKER}:{newest}", f"/api/v1/events?worker={WORKER}")
            readers += [stale, fresh]
            wait_until("both SSE clients", lambda: st.metric("aislesight_sse_clients") >= 2)
            wait_until("the stale client's reset", lambda: stale.events("reset"))
            assert not fresh.events("reset")
            publish_rows(st.s, [WORKER], range(20, 30))
            wait_until("the rest of the walk", lambda: len(by_seq(intents.items(key))) > newest + 2)
            time.sleep(0.3)
            final = by_seq(intents.items(key))[-1]["seq"]
            wait_until("the SSE clients' estimates", lambda: seqs(fresh)[-1:] == [final])
            assert seqs(fresh) == list(range(newest + 1, final + 1))  # resumed: no gap, no repeat
            assert seqs(stale) == list(range(newest + 1, final + 1))  # after the reset: live
            assert stale.events()[0].event == "reset"
        finally:
            for r in readers:
                r.close()
