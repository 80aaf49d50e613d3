"""Tracker fail-over benchmark: how long a killed tracker's workers go without estimates.
One command (after ``make install``)::

    .venv/bin/python bench/tracker_failover.py [--workers 200] [--rate-hz 10] [--rounds 3]

Starts a router, the policy cache and two trackers (as ``bench/tracker_load.py`` does), lets W
workers walk at R Hz, then kills one tracker with SIGKILL (no goodbye; with ``--hang``, SIGSTOP:
a hung process whose connection stays open, found out by the session lease) and starts a
fresh one, ``--rounds`` times. For every worker the killed tracker held it measures the gap
between the kill and the next estimate (the survivor's), and checks that ``seq`` went on
without a reset.
The baseline in the same run is the gap between two consecutive estimates of the same workers
before the kill (their normal spacing), so the ratio is what a fail-over adds.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tracker_load import KEYS, Stack, paper_rows, walk

from services.session import open_session


class Estimates:
    """Arrival time and seq of every estimate, per worker."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.raw: list[tuple[float, bytes]] = []
        self.sub = session.declare_subscriber(KEYS.all_intents(), self.on_sample)

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.raw.append((time.monotonic(), sample.payload.to_bytes()))

    def per_worker(self) -> dict[str, list[tuple[float, int]]]:
        out: dict[str, list[tuple[float, int]]] = {}
        for t, payload in list(self.raw):
            rec = json.loads(payload)
            out.setdefault(rec["worker_id"], []).append((t, rec["seq"]))
        return out


def tracked_by(session: zenoh.Session) -> dict[str, str]:
    """worker -> tracker instance, from the tracked tokens."""
    out = {}
    for reply in session.liveliness().get(KEYS.all_tracked(), timeout=2.0):
        if reply.ok is not None:
            parsed = KEYS.tracked_of(str(reply.ok.key_expr))
            if parsed is not None:
                out[parsed[0]] = parsed[1]
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=200)
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--hang", action="store_true", help="SIGSTOP the tracker (hung: no connection reset)"
    )
    args = parser.parse_args()
    stack = Stack(2, None)
    stop = threading.Event()
    try:
        session = open_session([stack.endpoint], threading.Event())
        assert session is not None
        try:
            run(session, stack, args, stop)
        finally:
            stop.set()
            session.close()  # type: ignore[no-untyped-call]
    finally:
        stack.stop()


def run(
    session: zenoh.Session, stack: Stack, args: argparse.Namespace, stop: threading.Event
) -> None:
    rows = paper_rows()
    n = int((len(rows) - 1) * args.rate_hz)
    walks = {f"f{i}": walk(rows, args.rate_hz, n, i) for i in range(args.workers)}
    pubs = {w: session.declare_publisher(KEYS.worker_pose(w)) for w in walks}
    est = Estimates(session)

    def publish() -> None:  # the fleet: loops over the walk, t_s keeps increasing
        period, lap, tick = 1.0 / args.rate_hz, 0, 0
        start = time.perf_counter()
        while not stop.is_set():
            for w, pub in pubs.items():
                body = json.loads(walks[w][tick])
                body["t_s"] = round(body["t_s"] + lap * n / args.rate_hz, 6)
                pub.put(json.dumps(body).encode())
            tick += 1
            if tick == n:
                tick, lap = 0, lap + 1
            lag = start + (lap * n + tick) * period - time.perf_counter()
            if lag > 0:
                time.sleep(lag)

    fleet = threading.Thread(target=publish, daemon=True)
    fleet.start()
    time.sleep(8.0)
    gaps: list[float] = []
    spacing: list[float] = []
    resets = 0
    trackers = stack.procs[2:]
    for rnd in range(args.rounds):
        owners = tracked_by(session)
        victim = trackers[rnd % 2]
        name = f"bench-t{rnd % 2}"
        moved = [w for w, inst in owners.items() if inst == name]
        victim.send_signal(signal.SIGSTOP if args.hang else signal.SIGKILL)
        killed = time.monotonic()
        if not args.hang:
            victim.wait()
        time.sleep(4.0)
        if args.hang:
            victim.send_signal(signal.SIGKILL)
            victim.wait()
        series = est.per_worker()
        for w in moved:
            before = [(t, s) for t, s in series.get(w, []) if t <= killed]
            after = [(t, s) for t, s in series.get(w, []) if t > killed]
            if not before or not after:
                continue
            gaps.append(after[0][0] - killed)
            resets += after[0][1] <= 1
            spacing += [b[0] - a[0] for a, b in zip(before[-4:], before[-3:], strict=False)]
        print(f"round {rnd + 1}: killed {name} holding {len(moved)} of {len(owners)} workers")
        trackers[rnd % 2] = stack.restart_tracker(rnd % 2)
        time.sleep(4.0)
    g, sp = np.array(gaps) * 1000, np.array(spacing) * 1000
    how = "SIGSTOP (hung)" if args.hang else "SIGKILL"
    print(f"workers {args.workers} at {args.rate_hz} Hz, two trackers, {args.rounds} x {how}")
    print(
        f"kill -> next estimate: p50 {np.percentile(g, 50):.0f} ms, max {g.max():.0f} ms "
        f"({g.size} workers; target < 3,000 ms: {3000 / g.max():.1f}x margin)"
    )
    print(
        f"normal spacing of their estimates: p50 {np.percentile(sp, 50):.0f} ms; "
        f"fail-over gap / spacing (p50): {np.percentile(g, 50) / np.percentile(sp, 50):.1f}x"
    )
    print(f"seq resets after a fail-over: {resets}")


if __name__ == "__main__":
    main()
