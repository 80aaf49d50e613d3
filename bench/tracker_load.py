"""Tracker load benchmark through a real router. One command (after ``make install``)::

    .venv/bin/python bench/tracker_load.py [--workers 1000] [--rate-hz 2] [--seconds 10]
                                           [--burst-workers 200] [--trackers 1]
                                           [--layout MAP] [--goals 10] [--model paper]
                                           [--baseline DIR] [--windows SECONDS]
                                           [--publishers declared|session]

Starts a router (``aislesight router``), the policy cache on the paper layout (or on
``--layout``: a layout JSON file, or a Moving AI map by name from
``$AISLESIGHT_DATA_DIR/maps/movingai/`` with ``--goals`` pick locations and the ``--model``
profile) and one or more trackers, each its own process on a free loopback port, then runs two
phases:

1. **Latency.** W workers publish poses at the given rate each, spread evenly over every period
   as a real fleet's samples are. Every worker walks the paper scenario's trajectory at one cell
   per second (positions interpolated between the recorded poses, 3 cm noise). Prints the
   pose -> estimate latency (p50, p99) of the estimates that a pose revealed. The baseline,
   in the same run over the same router: the same pose stream, published the same way, through
   an **echo** process (a zenoh subscriber read the way the tracker reads its poses, each pose
   put back at once on another key) to the same subscriber. That is what any Python service
   on this path costs; the ratio is the tracker's own share.
2. **Throughput.** B further workers' poses at 10 Hz of walking time, all published as fast as
   the publisher can (congestion control ``block``, so nothing is dropped on the way). Prints
   the poses per second the tracker processes (from its own counters, published every 0.25 s),
   with the publisher's rate beside it (the tracker cannot go faster than it is fed).

With ``--baseline DIR`` (another checkout of the project) the whole run is made twice on the
same machine, first with the policy cache and trackers of ``DIR`` (the router and publishers
are this tree's both times: its policy files are read by its trackers), then with this tree's,
and the ratios are printed.

``--report FILE`` writes this run's two tracker floors (burst throughput, and the p99 at 1,000
workers x 2 Hz) for its case (the layout, goals and model) into a Markdown table in ``FILE``,
keeping the rows of the other cases there (``make bench-services`` runs the three cases of
``docs/performance/floors-tracker.md``).

``--publishers declared`` (the default) gives each worker a declared publisher in the
publishing session, as a fleet gateway that keeps one per worker would; ``--publishers session``
puts through the session with a key expression per worker instead (both phases, the echo's too).

On the paper layout every worker walks the paper scenario (the same few states); on another
layout each worker walks its own seeded random route over the whole floor (one cell per second,
mostly straight on, turning at racks and at random), so that the tables are read all over.
"""

from __future__ import annotations

import argparse
import csv
import gc
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.session import open_session  # noqa: E402
from shared.keys import KeySpace  # noqa: E402
from shared.wire import PoseSample, encode  # noqa: E402

KEYS = KeySpace()
LAYOUT = ROOT / "examples" / "paper" / "layout.json"
STATS_PERIOD_S = 0.25
MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))
BURST_FLOOR = 35_000.0
"""Poses per second one tracker process must handle in a burst (issue floor)."""
P99_FLOOR_MS = 2.0
"""Pose -> estimate p99 at 1,000 workers x 2 Hz (issue floor), milliseconds."""
REPORT_HEADER = """# Tracker floors, as last measured

Written by `bench/tracker_load.py --report` (`make bench-services`); do not edit by hand. Each
row is the latest run of its case; the run's date, machine load and the echo baseline (the same
poses through a process that only puts them back) are in the last column.

| case | floor | this run | met | measured |
|---|---|---|---|---|
"""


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


def floor_rows(layout_path: Path, n: int, seed: int) -> list[tuple[float, float, float]]:
    """A seeded route of ``n`` cell centres over the layout's free cells, one per second:
    from a random free cell, straight on with probability 0.8 where the next cell is free,
    else a random free neighbour (heading: the direction of the move)."""
    from shared.layout_file import load_layout

    layout = load_layout(layout_path).layout
    rng = np.random.default_rng(seed)
    cells = layout.cells
    x, y = (int(v) for v in cells[rng.integers(len(cells))])
    d = int(rng.integers(4))
    cs, (ox, oy) = layout.cell_size_m, layout.origin_m
    rows = []
    for _ in range(n):
        free = [k for k, (dx, dy) in enumerate(MOVES) if layout.is_free(x + dx, y + dy)]
        if free and (d not in free or rng.random() > 0.8):
            d = int(free[rng.integers(len(free))])
        dx, dy = MOVES[d]
        rows.append((ox + (x + 0.5) * cs, oy + (y + 0.5) * cs, float(np.arctan2(dy, dx))))
        if d in free:
            x, y = x + dx, y + dy
    return rows


def worker_rows(args: argparse.Namespace, seed: int) -> list[tuple[float, float, float]]:
    """The route a worker walks: the paper scenario, or a route over ``--layout``'s floor."""
    if args.layout_file is None:
        return paper_rows()
    return floor_rows(Path(args.layout_file), len(paper_rows()), seed)


def walk(rows: list[tuple[float, float, float]], rate_hz: float, n: int, seed: int) -> list[bytes]:
    """``n`` encoded poses of one worker walking the rows at one row per second."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = i / rate_hz
        j = min(int(t), len(rows) - 2)
        f = min(t - j, 1.0)
        x = rows[j][0] * (1 - f) + rows[j + 1][0] * f + rng.normal(0, 0.03)
        y = rows[j][1] * (1 - f) + rows[j + 1][1] * f + rng.normal(0, 0.03)
        heading = rows[j][2] if f < 0.5 else rows[j + 1][2]
        out.append(encode(PoseSample(t_s=round(t, 6), x_m=x, y_m=y, heading_rad=heading)))
    return out


class Stack:
    """Router, policy cache and trackers as child processes."""

    def __init__(
        self, trackers: int, profile: str | None, layout: Path = LAYOUT, tree: Path = ROOT
    ) -> None:
        self.tree = tree  # the checkout the trackers run from (another one: a baseline)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.cache = tempfile.mkdtemp(prefix="aislesight-bench-")
        py = [sys.executable]
        common = ["--zenoh-connect", self.endpoint]
        cache_args = ["--cache-dir", self.cache, "--layout", str(layout)]
        self.procs: list[subprocess.Popen[bytes]] = [
            self._start([*py, "-m", "services.cli", "router", "--zenoh-listen", self.endpoint]),
            self._start([*py, "-m", "services.policy_cache", *cache_args, *common], tree),
        ]
        self.procs += [
            self._start(self.tracker_cmd(i, profile if i == 0 else None), tree)
            for i in range(trackers)
        ]

    def tracker_pids(self) -> list[int]:
        """The trackers' process ids."""
        return [p.pid for p in self.procs[2:]]

    def tracker_cmd(self, i: int, profile: str | None = None) -> list[str]:
        """Tracker ``bench-t{i}``, under cProfile when ``profile`` names the stats file."""
        runner = ["-m", "cProfile", "-o", profile] if profile else []
        flags = ["-m", "services.tracker", "--instance", f"bench-t{i}"]
        flags += ["--stats-period-s", str(STATS_PERIOD_S), "--zenoh-connect", self.endpoint]
        return [sys.executable, *runner, *flags]

    def restart_tracker(self, i: int) -> subprocess.Popen[bytes]:
        """Start tracker ``bench-t{i}`` again (after it was killed)."""
        proc = self._start(self.tracker_cmd(i), self.tree)
        self.procs[2 + i] = proc
        return proc

    @staticmethod
    def _start(cmd: list[str], tree: Path = ROOT) -> subprocess.Popen[bytes]:
        env = dict(os.environ, AISLESIGHT_LOG_LEVEL="WARNING")
        return subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL)

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(self.cache, ignore_errors=True)


class Watch:
    """What comes back: estimates (latency) and the trackers' counters."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.arrivals: list[tuple[float, bytes]] = []
        self.estimates = 0
        self.counters: dict[str, list[tuple[float, dict[str, int]]]] = {}
        self.subs = [
            session.declare_subscriber(KEYS.all_intents(), self.on_intent),
            session.declare_subscriber(KEYS.all_services("tracker") + "/stats", self.on_stats),
        ]

    def on_intent(self, sample: zenoh.Sample) -> None:
        # as little as possible here: the samples are parsed after the run
        self.arrivals.append((time.perf_counter(), sample.payload.to_bytes()))
        self.estimates += 1

    def latencies_s(self, sent: dict[tuple[str, float], float]) -> list[tuple[float, float]]:
        """``(sent at, pose -> estimate latency)`` of every estimate a pose in ``sent``
        revealed (perf-counter seconds)."""
        out = []
        for arrived, payload in list(self.arrivals):
            rec = json.loads(payload)
            t0 = sent.get((rec["worker_id"], rec["detected_t_s"]))
            if t0 is not None and rec["t_s"] != rec["detected_t_s"]:
                out.append((t0, arrived - t0))
        return out

    def on_stats(self, sample: zenoh.Sample) -> None:
        rec = json.loads(bytes(sample.payload))
        with self.lock:
            self.counters.setdefault(rec["instance"], []).append(
                (time.perf_counter(), rec["counters"])
            )

    def received(self) -> int:
        """Poses the trackers have handled so far (each pose by the tracker of its worker;
        latest counters)."""
        with self.lock:
            return sum(h[-1][1].get("poses_handled", 0) for h in self.counters.values() if h)

    def stalls(self) -> int:
        """Stalls the trackers have counted so far (latest counters): times their serving loop
        did not run for over a second, which a healthy run never has."""
        with self.lock:
            return sum(h[-1][1].get("stalls", 0) for h in self.counters.values() if h)

    def history(self) -> list[tuple[float, int]]:
        """``(time, poses handled by all trackers)`` at every stats message."""
        with self.lock:
            events = sorted(
                (t, inst, c.get("poses_handled", 0))
                for inst, h in self.counters.items()
                for t, c in h
            )
        last: dict[str, int] = {}
        out = []
        for t, inst, n in events:
            last[inst] = n
            out.append((t, sum(last.values())))
        return out

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


FloatArray = npt.NDArray[np.float64]
ECHO_IN = "bench/echo/in"
ECHO_OUT = "bench/echo/out"
"""Key prefixes of the echo baseline: poses in, the same bytes out (``/<worker>`` each)."""


def run_echo(endpoint: str) -> None:
    """The echo process: every pose on ``ECHO_IN/*`` read as the tracker reads its poses (a
    ``FifoChannel`` drained through :class:`~services.tracker.channels.Feed`, the loop
    waiting on it when idle), put back at once on ``ECHO_OUT/<worker>``; until stdin closes."""
    from services.tracker.channels import Feed

    session = open_session([endpoint], threading.Event())
    assert session is not None
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    try:
        sub = session.declare_subscriber(ECHO_IN + "/*", zenoh.handlers.FifoChannel(10_000))
        feed = Feed(sub.handler, 10_000)
        feed.start()
        print("ready", flush=True)
        put, out = session.put, {}
        while not stop.is_set():
            sample = feed.try_recv()
            if sample is None:
                feed.wait(0.004)
                continue
            key = str(sample.key_expr)
            ke = out.get(key)
            if ke is None:
                ke = out[key] = zenoh.KeyExpr(ECHO_OUT + "/" + key.rsplit("/", 1)[1])
            put(ke, sample.payload.to_bytes())
        sub.undeclare()  # type: ignore[no-untyped-call]
        feed.close()
    finally:
        session.close()  # type: ignore[no-untyped-call]


class EchoWatch:
    """Arrivals of the echo baseline's output (parsed after the run)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.arrivals: list[tuple[float, str, bytes]] = []
        self.sub = session.declare_subscriber(ECHO_OUT + "/*", self.on_sample)

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.arrivals.append((time.perf_counter(), str(sample.key_expr), sample.payload.to_bytes()))

    def latencies_s(self, sent: dict[tuple[str, float], float]) -> list[tuple[float, float]]:
        out = []
        for arrived, key, payload in list(self.arrivals):
            t0 = sent.get((key.rsplit("/", 1)[1], json.loads(payload)["t_s"]))
            if t0 is not None:
                out.append((t0, arrived - t0))
        return out

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]


def echo_phase(
    session: zenoh.Session, endpoint: str, args: argparse.Namespace
) -> tuple[FloatArray, float]:
    """The latency phase's pose stream through the echo process: the latencies (ms) and the
    echo's CPU per pose (microseconds)."""
    proc = subprocess.Popen(
        [sys.executable, __file__, "--echo", "--endpoint", endpoint],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    watch = EchoWatch(session)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)
        cpu0 = cpu_seconds([proc.pid])
        lat = latency_phase(watch, endpoint, args, ECHO_IN)
        lat["cpu_us"] = (cpu_seconds([proc.pid]) - cpu0) / max(len(watch.arrivals), 1) * 1e6
    finally:
        watch.close()
        assert proc.stdin is not None
        proc.stdin.close()
        proc.wait(timeout=30)
    ms: FloatArray = lat["lat"]
    return ms, float(lat["cpu_us"])


def warm_up(session: zenoh.Session, watch: Watch, args: argparse.Namespace) -> None:
    """One worker until a tracker answers (tables built and loaded)."""
    rows = worker_rows(args, 99_999)
    deadline = time.perf_counter() + 120
    i = 0
    while watch.estimates == 0 and time.perf_counter() < deadline:
        x, y, h = rows[i % len(rows)]
        pose = PoseSample(t_s=float(i), x_m=x, y_m=y, heading_rad=h)
        session.put(KEYS.worker_pose("warmup"), encode(pose))
        i += 1
        time.sleep(0.2)
    if watch.estimates == 0:
        raise SystemExit("no estimate within 120 s: is the stack running?")


def latency_phase(
    watch: Watch | EchoWatch, endpoint: str, args: argparse.Namespace, prefix: str = ""
) -> dict[str, Any]:
    """Publish from a separate process (so that this one only receives), then match. The
    poses go to the workers' pose keys, or to ``prefix/<worker>`` when given."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sent.json"
        cmd = [sys.executable, __file__, "--publish", str(out), "--endpoint", endpoint]
        cmd += ["--publishers", args.publishers, "--key-prefix", prefix]
        cmd += ["--workers", str(args.workers), "--rate-hz", str(args.rate_hz)]
        cmd += ["--seconds", str(args.seconds), *layout_flag(args)]
        subprocess.run(cmd, cwd=ROOT, check=True)
        rec = json.loads(out.read_text())
    time.sleep(2.0)
    sent = {(w, t): t0 for w, t, t0 in rec["sent"]}
    pairs = np.array(watch.latencies_s(sent)).reshape(-1, 2)
    start = min(t0 for _, _, t0 in rec["sent"]) if rec["sent"] else 0.0
    return {
        "sent": len(sent),
        "elapsed": rec["elapsed"],
        "lat": pairs[:, 1] * 1000,
        "at": pairs[:, 0] - start,
    }


def print_windows(lat: dict[str, Any], window_s: float) -> None:
    """The latency phase split into windows of ``window_s`` seconds (by when the pose was
    sent): estimates, p50, p99 and the largest latency of each; then how much of the phase's
    p99 the worst windows make (the tail is a few bad windows, or everywhere)."""
    at, ms = lat["at"], lat["lat"]
    if not ms.size:
        return
    edges = np.arange(0.0, float(at.max()) + window_s, window_s)
    rows = []
    for lo in edges:
        sel = ms[(at >= lo) & (at < lo + window_s)]
        if sel.size:
            rows.append((lo, sel.size, *np.percentile(sel, [50, 99]), sel.max()))
    print(f"  windows of {window_s:g} s (from, estimates, p50, p99, max ms):")
    for lo, n, p50, p99, mx in rows:
        print(f"    {lo:6.2f} s {n:6d} {p50:8.2f} {p99:8.2f} {mx:8.2f}")
    p99_all = np.percentile(ms, 99)
    bad = sum(1 for r in rows if r[3] > p99_all)
    print(f"  windows whose own p99 is above the phase's ({p99_all:.2f} ms): {bad} of {len(rows)}")


class SessionPut:
    """A worker's puts through the session (no declared publisher): ``put`` and ``undeclare``
    as a ``zenoh.Publisher`` has them."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._put, self._key = session.put, zenoh.KeyExpr(key)

    def put(self, payload: bytes) -> None:
        self._put(self._key, payload)

    def undeclare(self) -> None:
        pass


def publisher(session: zenoh.Session, key: str, mode: str) -> Any:
    """One worker's publisher: declared (``declared``) or :class:`SessionPut` (``session``)."""
    return session.declare_publisher(key) if mode == "declared" else SessionPut(session, key)


def publish_paced(endpoint: str, args: argparse.Namespace, out: Path) -> None:
    """The publisher process of the latency phase: W workers at the rate, spread evenly over
    each period; writes ``(worker, t_s, perf_counter at put)`` of every pose to ``out``
    (``perf_counter`` is the system-wide monotonic clock, comparable across processes)."""
    session = open_session([endpoint], threading.Event())
    assert session is not None
    try:
        ticks = int(args.seconds * args.rate_hz)
        walks = {
            f"w{i}": walk(worker_rows(args, i), args.rate_hz, ticks, i) for i in range(args.workers)
        }
        prefix = args.key_prefix
        keys = {w: f"{prefix}/{w}" if prefix else KEYS.worker_pose(w) for w in walks}
        pubs = {w: publisher(session, keys[w], args.publishers) for w in walks}
        period = 1.0 / args.rate_hz
        sent: list[tuple[str, float, float]] = []
        time.sleep(0.5)
        start = time.perf_counter()
        for tick in range(ticks):
            t_s = round(tick * period, 6)
            for i, (wid, pub) in enumerate(pubs.items()):
                lag = start + (tick + i / len(pubs)) * period - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
                sent.append((wid, t_s, time.perf_counter()))
                pub.put(walks[wid][tick])
        elapsed = time.perf_counter() - start
        for pub in pubs.values():
            pub.undeclare()  # type: ignore[no-untyped-call]
    finally:
        session.close()  # type: ignore[no-untyped-call]
    out.write_text(json.dumps({"sent": sent, "elapsed": elapsed}))


def throughput_phase(watch: Watch, endpoint: str, args: argparse.Namespace) -> dict[str, Any]:
    """A burst from a separate process; the tracker's rate from its own counters."""
    per_worker = int((len(paper_rows()) - 1) * 10)
    n = per_worker * args.burst_workers
    before = watch.received()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "burst.json"
        cmd = [sys.executable, __file__, "--publish-burst", str(out), "--endpoint", endpoint]
        cmd += ["--burst-workers", str(args.burst_workers), *layout_flag(args)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.PIPE)
        target = before + n
        deadline = time.perf_counter() + 180
        while watch.received() < target and time.perf_counter() < deadline:
            time.sleep(0.05)
        assert proc.stdin is not None
        proc.stdin.close()  # the publisher keeps its session open until everything arrived
        proc.wait(timeout=60)
        rec = json.loads(out.read_text())
    time.sleep(2 * STATS_PERIOD_S)
    hist = [(t, c) for t, c in watch.history() if c > before]
    # the tracker's own rate: from its first counters of the burst to the first that show
    # the whole burst (or the last ones, if it never got there)
    done = [i for i, (_, c) in enumerate(hist) if c >= target]
    busy = hist[: done[0] + 1] if done else hist
    (t0, c0), (t1, c1) = busy[0], busy[-1]
    rate = (c1 - c0) / (t1 - t0) if t1 > t0 else float("nan")
    return {
        "sent": n,
        "sent_rate": rec["rate"],
        "received": watch.received() - before,
        "rate": rate,
    }


def publish_burst(endpoint: str, args: argparse.Namespace, out: Path) -> None:
    """The publisher process of the throughput phase: every pose, as fast as possible, with
    congestion control ``block`` (nothing dropped on the way)."""
    session = open_session([endpoint], threading.Event())
    assert session is not None
    try:
        per_worker = int((len(paper_rows()) - 1) * 10)
        walks = [
            walk(worker_rows(args, 1000 + i), 10.0, per_worker, 1000 + i)
            for i in range(args.burst_workers)
        ]
        block = zenoh.CongestionControl.BLOCK
        pubs = [
            session.declare_publisher(KEYS.worker_pose(f"b{i}"), congestion_control=block)
            for i in range(args.burst_workers)
        ]
        time.sleep(0.5)
        start = time.perf_counter()
        for tick in range(per_worker):
            for pub, poses in zip(pubs, walks, strict=True):
                pub.put(poses[tick])
        rate = per_worker * len(pubs) / (time.perf_counter() - start)
        sys.stdin.read()  # until the bench has seen everything arrive (or given up)
        for pub in pubs:
            pub.undeclare()  # type: ignore[no-untyped-call]
    finally:
        session.close()  # type: ignore[no-untyped-call]
    out.write_text(json.dumps({"rate": rate}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=1000)
    parser.add_argument("--rate-hz", type=float, default=2.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--burst-workers", type=int, default=200)
    parser.add_argument("--trackers", type=int, default=1)
    parser.add_argument("--profile", help="run the first tracker under cProfile, stats to FILE")
    parser.add_argument(
        "--layout", help="a layout JSON file, or a Moving AI map's name (default: the paper's)"
    )
    parser.add_argument("--goals", type=int, default=10, help="pick locations on a Moving AI map")
    parser.add_argument(
        "--model", default="paper", help="the model profile on a Moving AI map (paper, planning)"
    )
    parser.add_argument(
        "--baseline",
        help="another checkout (e.g. `git worktree add DIR main`): its policy cache and trackers "
        "are measured first, then this tree's, and the ratios printed",
    )
    parser.add_argument(
        "--windows",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="also print the latency phase split into windows of SECONDS (where the tail is)",
    )
    parser.add_argument(
        "--publishers",
        choices=("declared", "session"),
        default="declared",
        help="the pose publishers: one declared publisher per worker, or puts through the "
        "session (default declared)",
    )
    parser.add_argument(
        "--report",
        type=Path,
        metavar="FILE",
        help="write this run's tracker floors for its case into the Markdown table FILE",
    )
    parser.add_argument("--layout-file", help=argparse.SUPPRESS)  # internal: the layout used
    parser.add_argument("--key-prefix", default="", help=argparse.SUPPRESS)  # internal
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)  # internal
    parser.add_argument("--publish", type=Path, help=argparse.SUPPRESS)  # internal: publisher
    parser.add_argument("--publish-burst", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish is not None:
        publish_paced(args.endpoint, args, args.publish)
        return
    if args.echo:
        run_echo(args.endpoint)
        return
    if args.publish_burst is not None:
        publish_burst(args.endpoint, args, args.publish_burst)
        return
    with tempfile.TemporaryDirectory() as tmp:
        layout = bench_layout(args, Path(tmp))
        args.layout_file = None if layout == LAYOUT else str(layout)
        if args.baseline is None:
            ours = run_stack(args, layout)
            report_floors(args, ours)
            return
        base = run_stack(args, layout, Path(args.baseline).resolve(), "baseline")
        ours = run_stack(args, layout, ROOT, "this tree")
        report_floors(args, ours)
        print(f"this tree / baseline ({args.baseline}), measured in this run:")
        print(f"  burst throughput: {ours['rate'] / base['rate']:.2f}x")
        for q in ("p50", "p99"):
            print(f"  pose -> estimate {q}: {ours[q] / base[q]:.2f}x (lower is better)")
        for q in ("cpu_latency_us", "cpu_burst_us"):
            ratio = ours[q] / base[q]
            print(f"  trackers' CPU per pose, {q[4:-3]} phase: {ratio:.2f}x (lower is better)")


def report_floors(args: argparse.Namespace, got: dict[str, float]) -> None:
    """``--report``: this tree's figures of this run into the report file."""
    if args.report is None:
        return
    load = os.getloadavg()
    when = (
        f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}"
    )
    update_report(args.report, report_rows(args, got, when))
    print(f"tracker floors of this run written to {args.report}")


def case_name(args: argparse.Namespace) -> str:
    """The report's name of this run's case: the layout, its goals and model."""
    if args.layout is None:
        return "paper map, 3 goals, paper model"
    if args.layout.endswith(".json"):
        return Path(args.layout).name
    return f"{args.layout}, {args.goals} goals, {args.model} model"


def report_rows(args: argparse.Namespace, got: dict[str, float], when: str) -> dict[str, str]:
    """This run's report rows, by case: the burst against :data:`BURST_FLOOR`, and the p99
    against :data:`P99_FLOOR_MS` (judged only at the floor's 1,000 workers x 2 Hz)."""
    case = case_name(args)
    with_echo = f"{when}; echo p99 {got['echo_p99']:.2f} ms"
    burst = f"burst throughput, one tracker: {case}"
    rate, p99 = got["rate"], got["p99"]
    met = "**yes**" if rate >= BURST_FLOOR else "no"
    floor = f"≥ {BURST_FLOOR:,.0f} poses/s"
    rows = {burst: f"| {burst} | {floor} | {rate:,.0f} poses/s | {met} | {when} |"}
    at = f"{args.workers:,} workers × {args.rate_hz:g} Hz"
    key = f"pose → estimate p99 at {at}: {case}"
    if (args.workers, args.rate_hz) == (1000, 2.0):
        met = "**yes**" if p99 <= P99_FLOOR_MS else "no"
    else:
        met = "– (the floor is at 1,000 workers × 2 Hz)"
    got_p99 = f"{p99:.2f} ms (p50 {got['p50']:.2f} ms)"
    rows[key] = f"| {key} | ≤ {P99_FLOOR_MS:g} ms | {got_p99} | {met} | {with_echo} |"
    return rows


def update_report(path: Path, rows: dict[str, str]) -> None:
    """Write ``rows`` (first cell -> whole table row) into the report at ``path``: a row of
    the same case replaced in place, a new case appended, every other row kept."""
    kept: dict[str, str] = {}
    if path.is_file():
        table = path.read_text().split("|---|---|---|---|---|\n", 1)
        for line in table[1].splitlines() if len(table) == 2 else []:
            if line.startswith("| "):
                kept[line[2:].split(" | ", 1)[0]] = line
    kept.update(rows)
    path.write_text(REPORT_HEADER + "".join(row + "\n" for row in kept.values()))


def layout_flag(args: argparse.Namespace) -> list[str]:
    """The publisher processes' flag naming the layout the workers walk on."""
    return [] if args.layout_file is None else ["--layout-file", args.layout_file]


def bench_layout(args: argparse.Namespace, tmp: Path) -> Path:
    """The layout file to serve: the paper's, a given file, or a Moving AI map (written to
    ``tmp`` with ``--goals`` pick locations and the ``--model`` profile)."""
    if args.layout is None:
        return LAYOUT
    given = Path(args.layout)
    if given.suffix == ".json":
        return given
    sys.path.insert(0, str(ROOT / "bench"))
    from policy_build import warehouse

    from shared.layout_file import ModelSection, save_layout

    layout = warehouse(given.stem, args.goals)
    if layout is None:
        raise SystemExit(f"no map {given.stem!r} under $AISLESIGHT_DATA_DIR/maps/movingai/")
    path = tmp / f"{given.stem}.json"
    save_layout(layout, path, ModelSection(profile=args.model))
    return path


def run_stack(
    args: argparse.Namespace, layout: Path, tree: Path = ROOT, label: str = ""
) -> dict[str, float]:
    """One stack (its trackers run from ``tree``), both phases; the figures printed and
    returned."""
    if label:
        print(f"--- trackers from {label} ({tree})")
    stack = Stack(args.trackers, args.profile, layout, tree)
    try:
        session = open_session([stack.endpoint], threading.Event())
        assert session is not None
        try:
            return report(session, stack.endpoint, args, stack.tracker_pids())
        finally:
            session.close()  # type: ignore[no-untyped-call]
    finally:
        stack.stop()


def cpu_seconds(pids: list[int]) -> float:
    """User plus system CPU seconds the processes have used so far (``/proc``; NaN without)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return float("nan")
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def report(
    session: zenoh.Session, endpoint: str, args: argparse.Namespace, pids: list[int]
) -> dict[str, float]:
    watch = Watch(session)
    warm_up(session, watch, args)
    # this process only records arrivals: keep the cyclic collector's passes over what it has
    # recorded so far out of the latencies it measures
    gc.freeze()
    gc.disable()
    try:
        cpu0, handled0 = cpu_seconds(pids), watch.received()
        lat = latency_phase(watch, endpoint, args)
        cpu1, handled1 = cpu_seconds(pids), watch.received()
        thr = throughput_phase(watch, endpoint, args)
        cpu2, handled2 = cpu_seconds(pids), watch.received()
    finally:
        gc.enable()
    # the trackers' own CPU per pose handled (steady where wall-clock figures are not)
    lat["cpu_us"] = (cpu1 - cpu0) / max(handled1 - handled0, 1) * 1e6
    thr["cpu_us"] = (cpu2 - cpu1) / max(handled2 - handled1, 1) * 1e6
    watch.close()
    echo_ms, echo_cpu_us = echo_phase(session, endpoint, args)
    where = "paper layout" if args.layout is None else args.layout
    if args.layout is not None and not args.layout.endswith(".json"):
        where += f", {args.goals} goals, model {args.model}"
    print(
        f"trackers: {args.trackers}; {where}; publishers {args.publishers}; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"latency phase: {args.workers} workers at {args.rate_hz} Hz for {args.seconds:.0f} s, "
        f"{lat['sent']} poses in {lat['elapsed']:.2f} s "
        f"({lat['sent'] / lat['elapsed']:.0f} poses/s offered)"
    )
    p50 = p99 = float("nan")
    if lat["lat"].size:
        p50, p99 = np.percentile(lat["lat"], 50), np.percentile(lat["lat"], 99)
        print(
            f"  pose -> estimate latency: p50 {p50:.2f} ms, p99 {p99:.2f} ms "
            f"({lat['lat'].size} samples)"
        )
    print(f"  trackers' CPU per pose handled: {lat['cpu_us']:.1f} us")
    if args.windows > 0:
        print_windows(lat, args.windows)
    if echo_ms.size:
        e50, e99 = np.percentile(echo_ms, 50), np.percentile(echo_ms, 99)
        print(
            f"  the same poses through the echo process: p50 {e50:.3f} ms, p99 {e99:.3f} ms "
            f"({echo_ms.size} samples); its CPU per pose {echo_cpu_us:.1f} us"
        )
        print(f"  tracker / echo: p50 {p50 / e50:.1f}x, p99 {p99 / e99:.1f}x")
    print(
        f"throughput phase: {args.burst_workers} workers' poses at 10 Hz of walking, "
        f"{thr['sent']} poses published at {thr['sent_rate']:.0f} poses/s"
    )
    print(
        f"  processed by the tracker(s): {thr['received']} ({thr['sent'] - thr['received']} "
        f"missing), {thr['rate']:.0f} poses/s; floor 35,000: {thr['rate'] / BURST_FLOOR:.2f}x"
    )
    print(f"  trackers' CPU per pose handled: {thr['cpu_us']:.1f} us")
    print(f"stalls the trackers counted over both phases: {watch.stalls()}")
    if args.workers == 1000 and args.rate_hz == 2.0:
        print(f"  p99 at 1,000 workers x 2 Hz against the 2 ms floor: {p99 / P99_FLOOR_MS:.2f}x")
    return {
        "rate": thr["rate"],
        "p50": p50,
        "p99": p99,
        "echo_p99": float(np.percentile(echo_ms, 99)) if echo_ms.size else float("nan"),
        "cpu_latency_us": lat["cpu_us"],
        "cpu_burst_us": thr["cpu_us"],
    }


if __name__ == "__main__":
    main()
