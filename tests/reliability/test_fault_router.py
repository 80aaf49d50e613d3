"""The zenoh router is killed (SIGKILL) mid-walk and started again 5 s later: the policy cache,
the tracker and the gateway reconnect by themselves, and the rule of ``docs/contract.md``
("Router restarts") holds: poses published while no router runs are lost, the track goes on
from the last pose that arrived, with no gap in ``seq``, at every subscriber."""

from __future__ import annotations

import time
from pathlib import Path

from tests.integration.support import (
    LAYOUT,
    ROWS,
    TRAJECTORY,
    TimedCollector,
    by_seq,
    publish_rows,
    ready_status,
    replay_fields_equal,
    replay_records,
    wait_until,
)
from tests.reliability.stack import K, SseReader, kill, recovery, stack

WORKER = "rr1"
LOST_ROWS = range(15, 20)
"""The rows published while the router is down."""
OFF_MAP = b'{"schema_version": 1, "t_s": 1, "x_m": -50, "y_m": 0}'


def rows_csv(path: Path, keep: list[int]) -> Path:
    """The paper walk with only the rows ``keep`` (indices into its data rows)."""
    header, *lines = TRAJECTORY.read_text().splitlines()
    path.write_text("\n".join([header, *(lines[i] for i in keep)]) + "\n")
    return path


def test_the_stack_reconnects_after_the_router_was_killed_for_5_s(tmp_path: Path) -> None:
    with stack(tmp_path) as st:
        st.start_cache()
        st.start_tracker("rt1")
        st.start_gateway()
        wait_until("the tables", lambda: ready_status(st.s, K, "paper-20x20"), timeout_s=60)
        wait_until("the gateway ready", st.ready, timeout_s=60)
        wait_until("the tracker", lambda: st.has_token(K.service("tracker", "rt1")))
        intents = TimedCollector(st.s, K.all_intents())
        rejected = TimedCollector(st.s, K.all_rejected())
        sse = SseReader(st.base_url, path=f"/api/v1/events?worker={WORKER}")
        try:
            wait_until("the SSE client connected", lambda: st.metric("aislesight_sse_clients") >= 1)
            publish_rows(st.s, [WORKER], range(0, 15))
            before = [
                r
                for r in replay_records(LAYOUT, TRAJECTORY)
                if r["detected_t_s"] <= ROWS[14].pose.t_s
            ]
            key = K.worker_intent(WORKER)
            wait_until("the first rows' estimates", lambda: len(intents.items(key)) >= len(before))

            kill(st.procs["router"])
            down_at = time.monotonic()
            wait_until("the gateway to report no router", lambda: st.readyz()[0] == 503)
            status, body = st.readyz()
            print(f"while the router is down: /readyz {status} {body}")
            publish_rows(st.s, [WORKER], LOST_ROWS)  # no router: lost
            time.sleep(max(0.0, 5.0 - (time.monotonic() - down_at)))
            st.start_router()
            up_at = time.monotonic()

            recovery(
                "the tracker's token back", up_at, lambda: st.has_token(K.service("tracker", "rt1"))
            )
            recovery(
                "the policy cache's token back",
                up_at,
                lambda: st.has_token(K.service("policy-cache", "cache")),
            )
            recovery("the gateway ready again", up_at, st.ready)
            n = len(rejected.items(K.worker_rejected("probe")))

            def probe() -> bool:
                """A pose off the map comes back as a rejection: the tracker's subscription
                and ours are routed again."""
                st.s.put(K.worker_pose("probe"), OFF_MAP)
                time.sleep(0.2)
                return len(rejected.items(K.worker_rejected("probe"))) > n

            recovery("poses routed to the tracker again", up_at, probe)
            publish_rows(st.s, [WORKER], range(20, len(ROWS)))

            kept = [i for i in range(len(ROWS)) if i not in LOST_ROWS]
            want = replay_records(LAYOUT, rows_csv(tmp_path / "kept.csv", kept))
            wait_until("every estimate", lambda: len(by_seq(intents.items(key))) >= len(want))
            replay_fields_equal(by_seq(intents.items(key)), want)  # seq 1..n: no gap
            assert len(intents.items(key)) == len(want)  # and no repeat

            def sse_seqs() -> list[int]:
                return [int(e.id.split(":")[1]) for e in sse.events("intent") if e.id]

            wait_until("the SSE client's estimates", lambda: len(sse_seqs()) >= len(want))
            assert sse_seqs() == list(range(1, len(want) + 1))
            assert not sse.events("reset") and not sse.events("dropped")
        finally:
            sse.close()
