"""An SSE client that stops reading altogether (a 4 KiB receive window, never read) is dropped
once a write to it takes longer than ``sse_write_timeout_s``: its connection is closed by the
gateway (counted), while another client of the same stream gets every event. Only a router and
the gateway run: the estimates are published straight onto the workers' intent keys."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
import zenoh

from tests.gateway.test_state import BASE
from tests.integration.support import wait_until
from tests.reliability.stack import K, SseReader, stack

WORKERS = 100
SEQS = 40
BLOCK = zenoh.CongestionControl.BLOCK  # none of the burst dropped on the way to the gateway
PAD = "x" * 2000  # an unknown field: published as is, so every event is about 2.5 kB


def estimate(worker: str, seq: int) -> bytes:
    return json.dumps({**BASE, "worker_id": worker, "seq": seq, "step": seq, "pad": PAD}).encode()


def closed_by_peer(sock: socket.socket, timeout_s: float) -> bool:
    """Read what the socket holds until the peer's end of stream or reset (True) or until
    ``timeout_s`` passes with the connection still open (False)."""
    sock.settimeout(0.5)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if sock.recv(65536) == b"":
                return True
        except TimeoutError:
            continue
        except ConnectionResetError:
            return True
    return False


def test_a_client_that_stops_reading_is_dropped_and_disconnected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AISLESIGHT_GATEWAY_SSE_WRITE_TIMEOUT_S", "1")
    with stack(tmp_path) as st:
        st.start_gateway()
        wait_until("the gateway", lambda: st.readyz()[0] != 0, timeout_s=60)
        reader = SseReader(st.base_url)
        stalled = socket.socket()
        try:
            stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            stalled.connect(("127.0.0.1", st.http_port))
            stalled.sendall(b"GET /api/v1/events HTTP/1.1\r\nHost: stalled\r\n\r\n")
            wait_until("both SSE clients", lambda: st.metric("aislesight_sse_clients") >= 2)
            for seq in range(1, SEQS + 1):  # about 10 MB of events, far more than the buffers
                for i in range(WORKERS):
                    st.s.put(
                        K.worker_intent(f"w{i}"), estimate(f"w{i}", seq), congestion_control=BLOCK
                    )
                time.sleep(0.02)

            def all_read() -> bool:
                return len(reader.events("intent")) >= WORKERS * SEQS

            wait_until("every event at the reading client", all_read, timeout_s=120)
            wait_until(
                "the stalled client timed out",
                lambda: st.metric("aislesight_sse_write_timeouts_total") >= 1,
                timeout_s=60,
            )
            assert st.metric("aislesight_sse_write_timeouts_total") == 1
            assert st.metric("aislesight_sse_clients_dropped_total") == 1
            assert st.metric("aislesight_sse_clients") == 1  # the reading one stays
            assert closed_by_peer(stalled, timeout_s=30), "the stalled connection is still open"
            for i in range(WORKERS):
                seqs = [e.data["seq"] for e in reader.events("intent") if e.id.startswith(f"w{i}:")]
                assert seqs == list(range(1, SEQS + 1))
            assert not reader.ended.is_set()
        finally:
            stalled.close()
            reader.close()
