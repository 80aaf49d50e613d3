"""The router restarts mid-walk: every service reconnects by itself and the estimates go on."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from shared.keys import KeySpace
from shared.wire import PoseSample, encode
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROWS,
    Collector,
    by_seq,
    client,
    free_port,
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
PROBE = "probe"
OFF_MAP = encode(PoseSample(t_s=1.0, x_m=-50.0, y_m=0.0))


def routed_again(session: zenoh.Session, rejected: Collector) -> Callable[[], bool]:
    """A readiness condition: a pose off the map on the probe worker's key comes back as a
    rejection, so the tracker's pose subscription and this session's subscriptions are routed
    through the router (each try puts one more pose and gives it a moment to come back)."""
    seen = len(rejected.items())

    def condition() -> bool:
        session.put(K.worker_pose(PROBE), OFF_MAP)
        time.sleep(0.1)  # pacing between tries, not a wait for readiness
        return len(rejected.items()) > seen

    return condition


def test_a_router_restart_loses_nothing_that_was_published_while_it_ran(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path)
    session = client(endpoint)
    cache = start_service(
        "services.policy_cache", endpoint, tmp_path, "--cache-dir", str(tmp_path / "cache"),
        "--layout", str(LAYOUT),
    )  # fmt: skip
    tracker = start_service("services.tracker", endpoint, tmp_path, "--instance", "rr")
    try:
        wait_until("the tables", lambda: ready_status(session, K, LAYOUT_ID), timeout_s=60)
        wait_until("the tracker", lambda: tokens(session, K.all_services("tracker")))
        intents = Collector(session, K.all_intents())
        rejected = Collector(session, K.worker_rejected(PROBE))
        key = K.worker_intent("r1")
        want = paper_records()
        publish_rows(session, ["r1"], range(0, 15))
        first = [r for r in want if r["detected_t_s"] <= ROWS[14].pose.t_s]
        wait_until("the first half", lambda: len(by_seq(intents.items(key))) >= len(first))
        assert router.stop() == 0
        router = start_router(endpoint, tmp_path)
        # clients reconnect by themselves; their subscriptions and tokens come back
        wait_until("the tracker back", lambda: tokens(session, K.all_services("tracker")))
        wait_until("poses routed to the tracker again", routed_again(session, rejected))
        publish_rows(session, ["r1"], range(15, len(ROWS)))
        wait_until("the second half", lambda: len(by_seq(intents.items(key))) >= len(want))
        replay_fields_equal(by_seq(intents.items(key)), want)
    finally:
        session.close()
        for p in (tracker, cache, router):
            if p.popen.poll() is None:
                assert p.stop() == 0, p.log()
