"""Tracker load benchmark through a real router. One command (after ``make install``)::

    .venv/bin/python bench/tracker_load.py [--workers 1000] [--rate-hz 2] [--seconds 10]

Starts ``aislesight up --no-demo`` (embedded router, policy cache, one tracker) on a free
loopback port, then publishes W workers' poses at the given rate per worker: each worker walks
the paper scenario's trajectory (one cell per second, so about one HMM step per second and
worker). Prints the poses/s the tracker absorbed, the pose -> estimate latency (p50, p99) of the
estimates that a pose revealed, and, measured in the same run over the same router, the raw
zenoh put -> subscriber latency, so the ratio shows the service's own overhead.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.session import open_session  # noqa: E402
from shared.keys import KeySpace  # noqa: E402
from shared.wire import PoseSample, encode  # noqa: E402

KEYS = KeySpace()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def paper_rows() -> list[tuple[float, float, float]]:
    with (ROOT / "examples/paper/trajectory.csv").open() as handle:
        return [
            (float(r["x_m"]), float(r["y_m"]), float(r["heading_rad"]))
            for r in csv.DictReader(handle)
        ]


def raw_latency(session: zenoh.Session, n: int = 2000) -> list[float]:
    """put -> subscriber delivery latency on a scratch key, seconds."""
    got: list[float] = []
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(time.perf_counter() - float(bytes(sample.payload).decode()))
        if len(got) >= n:
            done.set()

    sub = session.declare_subscriber("bench/raw/echo", on_sample)
    time.sleep(0.5)
    for _ in range(n):
        session.put("bench/raw/echo", repr(time.perf_counter()).encode())
        time.sleep(0.0005)
    done.wait(10)
    sub.undeclare()
    return got


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=1000)
    parser.add_argument("--rate-hz", type=float, default=2.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cache = tempfile.mkdtemp(prefix="aislesight-bench-")
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--no-demo",
            "--zenoh-listen",
            endpoint,
            "--cache-dir",
            cache,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        session = open_session([endpoint], threading.Event())
        assert session is not None
        try:
            run(session, args)
        finally:
            session.close()
    finally:
        os.killpg(up.pid, signal.SIGINT)
        up.wait(timeout=30)


def run(session: zenoh.Session, args: argparse.Namespace) -> None:
    rows = paper_rows()
    sent: dict[tuple[str, float], float] = {}
    latencies: list[float] = []
    received = [0]
    lock = threading.Lock()

    def on_intent(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        rec = json.loads(bytes(sample.payload))
        with lock:
            received[0] += 1
            t0 = sent.get((rec["worker_id"], rec["detected_t_s"]))
        if t0 is not None and rec["t_s"] != rec["detected_t_s"]:
            latencies.append(now - t0)

    sub = session.declare_subscriber(KEYS.all_intents(), on_intent)
    # warm-up: one worker until the tracker answers (tables built, model loaded)
    deadline = time.perf_counter() + 60
    t = 0.0
    while received[0] == 0 and time.perf_counter() < deadline:
        x, y, h = rows[int(t) % 5]
        session.put(
            KEYS.worker_pose("warmup"), encode(PoseSample(t_s=t, x_m=x, y_m=y, heading_rad=h))
        )
        t += 1.0
        time.sleep(0.2)
    pubs = {
        f"w{i}": session.declare_publisher(KEYS.worker_pose(f"w{i}")) for i in range(args.workers)
    }
    period = 1.0 / args.rate_hz
    ticks = int(args.seconds * args.rate_hz)
    start = time.perf_counter()
    n_sent = 0
    for tick in range(ticks):
        t_s = tick * period
        row = rows[min(int(t_s), len(rows) - 1)]
        for i, (wid, pub) in enumerate(pubs.items()):
            # workers are spread evenly over the tick, as a real fleet's samples are
            lag = start + (tick + i / len(pubs)) * period - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
            msg = encode(PoseSample(t_s=t_s, x_m=row[0], y_m=row[1], heading_rad=row[2]))
            with lock:
                sent[(wid, t_s)] = time.perf_counter()
            pub.put(msg)
            n_sent += 1
        lag = start + (tick + 1) * period - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
    elapsed = time.perf_counter() - start
    time.sleep(2.0)
    sub.undeclare()
    raw = raw_latency(session)
    lat = np.array(latencies) * 1000
    raw_ms = np.array(raw) * 1000
    print(
        f"workers {args.workers} at {args.rate_hz} Hz for {args.seconds:.0f} s: "
        f"{n_sent} poses sent in {elapsed:.2f} s ({n_sent / elapsed:.0f} poses/s offered)"
    )
    print(f"estimates received {received[0]}")
    if lat.size:
        print(
            f"pose -> estimate latency: p50 {np.percentile(lat, 50):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms ({lat.size} samples)"
        )
    if raw_ms.size:
        print(
            f"raw zenoh put -> subscriber: p50 {np.percentile(raw_ms, 50):.3f} ms, "
            f"p99 {np.percentile(raw_ms, 99):.3f} ms"
        )
        if lat.size:
            print(
                f"overhead ratio (p50): {np.percentile(lat, 50) / np.percentile(raw_ms, 50):.1f}x"
            )


if __name__ == "__main__":
    main()
