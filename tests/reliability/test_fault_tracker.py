"""A tracker frozen with SIGSTOP for 5 s mid-walk, then SIGCONT. The survivor takes the frozen
tracker's workers over once its 2 s lease runs out; the returning tracker notices its stall,
lets its tracks go and takes its workers back from the survivor's newer states. At the
subscriber every worker's ``seq`` runs 1..n without a gap, a repeated ``seq`` has the same
content, and the walk equals ``replay``'s.

kill -9 of a tracker mid-stream is
``tests/integration/test_scale_out.py::test_two_trackers_share_workers_hand_over_and_survive_kill_9``
(and ``bench/tracker_failover.py`` measures it over hundreds of workers).
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

from services.tracker.membership import owner
from tests.integration.support import (
    ROWS,
    TimedCollector,
    by_seq,
    paper_records,
    publish_rows,
    ready_status,
    replay_fields_equal,
    wait_until,
)
from tests.reliability.stack import K, Stack, recovery, stack

A, B = "st-a", "st-b"


def tracked(st: Stack) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for r in st.s.liveliness().get(K.all_tracked(), timeout=2.0):
        if r.ok is not None:
            parsed = K.tracked_of(str(r.ok.key_expr))
            assert parsed is not None
            out.setdefault(parsed[0], []).append(parsed[1])
    return out


def test_a_tracker_stopped_for_5_s_loses_no_estimate(tmp_path: Path) -> None:
    want = paper_records()
    candidates = [f"sw{i}" for i in range(40)]
    on_a = [w for w in candidates if owner(w, {A, B}) == A][:3]
    on_b = [w for w in candidates if owner(w, {A, B}) == B][:3]
    workers = on_a + on_b
    owners = {w: [A] for w in on_a} | {w: [B] for w in on_b}
    with stack(tmp_path) as st:
        st.start_cache()
        wait_until("the tables", lambda: ready_status(st.s, K, "paper-20x20"), timeout_s=60)
        st.start_tracker(A)
        st.start_tracker(B)
        for t in (A, B):
            wait_until(f"tracker {t}", lambda t=t: st.has_token(K.service("tracker", t)))
        intents = TimedCollector(st.s, K.all_intents())
        publish_rows(st.s, workers, range(0, 8), pause_s=0.25)
        wait_until("both trackers track their workers", lambda: tracked(st) == owners)

        walker = threading.Thread(
            target=publish_rows, args=(st.s, workers, range(8, len(ROWS))), kwargs={"pause_s": 0.25}
        )
        walker.start()
        frozen = st.procs[A].popen
        frozen.send_signal(signal.SIGSTOP)
        stopped_at = time.monotonic()
        try:
            recovery(
                "the survivor tracks the frozen tracker's workers", stopped_at,
                lambda: tracked(st) == {w: [B] for w in workers},
            )  # fmt: skip
            time.sleep(max(0.0, 5.0 - (time.monotonic() - stopped_at)))
        finally:
            frozen.send_signal(signal.SIGCONT)
        resumed_at = time.monotonic()
        recovery(
            "the returning tracker has its workers back", resumed_at, lambda: tracked(st) == owners
        )
        walker.join()

        def complete() -> bool:
            return all(len(by_seq(intents.items(K.worker_intent(w)))) >= len(want) for w in workers)

        wait_until("every worker's whole walk", complete)
        repeats = 0
        for w in workers:
            items = intents.items(K.worker_intent(w))
            replay_fields_equal(by_seq(items), want)  # seq 1..n, repeats identical
            repeats += len(items) - len(want)
        for w in on_a:  # the frozen tracker's workers: first estimate from the survivor
            after = [t for t, _ in intents.timed(K.worker_intent(w)) if t > stopped_at]
            print(f"{w}: next estimate {after[0] - stopped_at:.2f} s after SIGSTOP")
        print(f"repeated seqs (identical content): {repeats}")
