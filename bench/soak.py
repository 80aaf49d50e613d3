"""Soak the whole stack under a steady fleet. One command (after ``make install``)::

    .venv/bin/python bench/soak.py --minutes M --workers N --rate-hz R [--sse-clients 20]
                                   [--plot docs/reliability/soak.png]

Starts, each its own process on a free loopback port: a router (``aislesight router``), the
policy cache on the paper layout, two trackers, the gateway, a publisher (N workers × R Hz,
spread evenly over every period, for M minutes) and one process holding ``--sse-clients`` SSE
clients of ``/api/v1/events``. This process subscribes to ``workers/*/intent`` itself.

Every worker walks the paper scenario's trajectory back and forth at one cell per second
(3 cm noise). A pose's ``t_s`` is the publisher's ``time.perf_counter()`` at the put (the
system-wide monotonic clock, the same in every process), so an estimate's ``detected_t_s`` is
the moment the pose that revealed it was published: pose -> estimate latency needs no
bookkeeping.

Samples CPU (% of one core) and RSS of every process every ``--sample-s`` from ``/proc`` and
plots them. Ends with one JSON line:

- ``offered``: poses published; ``handled``: poses the trackers handled (their
  ``poses_handled`` counters), ``lost_poses = offered - handled``; ``received_min``: the
  fewest poses one tracker received (every tracker receives every pose: below ``offered``,
  poses were lost on the way to it);
- ``published``: estimates the trackers published (``intents_published``), ``estimates``:
  distinct ``(worker, seq)`` seen here, ``lost_estimates = published - estimates``;
  ``lost = lost_poses + lost_estimates``;
- ``seq_gaps``: missing ``seq`` numbers at every subscriber (here, every SSE client, and the
  gateway's own ``estimate_seq_gaps``), ``sse_dropped``: SSE clients the gateway dropped;
- ``p50_ms``, ``p99_ms``, ``max_ms``: pose -> estimate latency at this subscriber, after the
  warm-up (the first quarter of the run, at most 60 s);
- ``rss_growth_mb``: per process, RSS at the end minus RSS at the end of the warm-up;
  ``rss_mb``, ``cpu_pct``: per process, the last RSS and the mean CPU after the warm-up;
- ``load_avg``: the machine's mean 1-minute load average after the warm-up (with ``cpus``:
  how much else ran beside the stack).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.sse_stream import SSE_ID, frames, open_events  # noqa: E402
from services.session import open_session  # noqa: E402
from shared.keys import KeySpace  # noqa: E402
from shared.trajectory_file import read_trajectory  # noqa: E402
from shared.wire import PoseSample, encode  # noqa: E402

KEYS = KeySpace()
LAYOUT = ROOT / "examples" / "paper" / "layout.json"
TRAJECTORY = ROOT / "examples" / "paper" / "trajectory.csv"
STATS_PERIOD_S = 0.5
TICK_S = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- the fleet ------------------------------------------------------------------------------
class Walk:
    """The paper walk, back and forth at one row per second, from a per-worker phase."""

    def __init__(self) -> None:
        rows = read_trajectory(TRAJECTORY)
        self.xy = np.array([(r.pose.x_m, r.pose.y_m) for r in rows])
        self.heading = np.array([r.pose.heading_rad or 0.0 for r in rows])
        self.period_s = float(len(rows) - 1)

    def at(self, t: float) -> tuple[float, float, float]:
        """``(x_m, y_m, heading_rad)`` at ``t`` seconds of walking (no noise)."""
        u = t % (2 * self.period_s)
        back = u > self.period_s
        s = 2 * self.period_s - u if back else u
        j = min(int(s), len(self.xy) - 2)
        f = s - j
        x, y = self.xy[j] * (1 - f) + self.xy[j + 1] * f
        h = self.heading[j + 1] if f >= 0.5 else self.heading[j]
        return float(x), float(y), float((h + math.pi) % (2 * math.pi) if back else h)


def publish(
    endpoint: str, workers: int, rate_hz: float, seconds: float, out: Path, block: bool
) -> None:
    """The publisher process: ``workers`` at ``rate_hz``, spread over each period; with
    ``block``, zenoh's congestion control ``block`` (a full queue slows the publisher down)
    instead of the default ``drop`` (a full queue drops the pose)."""
    session = open_session([endpoint], threading.Event())
    assert session is not None
    walk = Walk()
    rng = np.random.default_rng(7)
    phase = rng.uniform(0, 2 * walk.period_s, workers)
    noise = rng.normal(0, 0.03, (4096, 2))
    cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
    pubs = [
        session.declare_publisher(KEYS.worker_pose(f"s{i}"), congestion_control=cc)
        for i in range(workers)
    ]
    period = 1.0 / rate_hz
    ticks = round(seconds * rate_hz)
    offered, max_lag, k = 0, 0.0, 0
    try:
        time.sleep(0.5)
        start = time.perf_counter()
        for tick in range(ticks):
            for i, pub in enumerate(pubs):
                due = start + (tick + i / workers) * period
                now = time.perf_counter()
                if due > now:
                    time.sleep(due - now)
                    now = time.perf_counter()
                max_lag = max(max_lag, now - due)
                x, y, h = walk.at(now - start + phase[i])
                dx, dy = noise[k % len(noise)]
                k += 1
                body = encode(PoseSample(t_s=now, x_m=x + dx, y_m=y + dy, heading_rad=h))
                pub.put(body)
                offered += 1
        elapsed = time.perf_counter() - start
    finally:
        for pub in pubs:
            pub.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
    result = {"offered": offered, "elapsed_s": elapsed, "max_lag_ms": max_lag * 1000}
    out.write_text(json.dumps(result))


# --- SSE clients ----------------------------------------------------------------------------
async def sse_client(
    port: int, stop: asyncio.Event, ready: list[int], out: dict[str, int]
) -> dict[str, int]:
    """One client of ``/api/v1/events``: counts intents, seq gaps, ``dropped`` and ``reset``
    events into ``out`` as they come."""
    reader, writer = await open_events(port)
    ready.append(1)
    last: dict[bytes, int] = {}
    out.update(intents=0, gaps=0, dropped=0, resets=0)
    async for done in frames(reader, 0.5, lambda: not stop.is_set()):
        out["dropped"] += done.count(b"event: dropped")
        out["resets"] += done.count(b"event: reset")
        for worker, seq in SSE_ID.findall(done):
            s = int(seq)
            prev = last.get(worker, 0)
            if s > prev + 1:
                out["gaps"] += s - prev - 1
            last[worker] = max(prev, s)
            out["intents"] += 1
    writer.close()
    return out


def sse_process(port: int, clients: int, out: Path) -> None:
    """The SSE process: ``clients`` clients until stdin gives the number of estimates to
    expect and every client has seen that many (at most 30 s more); results to ``out``."""

    async def run() -> list[dict[str, Any]]:
        stop = asyncio.Event()
        ready: list[int] = []
        counts: list[dict[str, int]] = [{"intents": 0} for _ in range(clients)]
        tasks = [asyncio.create_task(sse_client(port, stop, ready, c)) for c in counts]
        while len(ready) < clients:
            await asyncio.sleep(0.05)
        print("sse ready", flush=True)
        expected = int((await asyncio.to_thread(sys.stdin.readline)).strip() or 0)
        deadline = time.perf_counter() + 30.0
        while min(c["intents"] for c in counts) < expected and time.perf_counter() < deadline:
            await asyncio.sleep(0.1)  # what the gateway still has in flight
        stop.set()
        return list(await asyncio.gather(*tasks))

    out.write_text(json.dumps(asyncio.run(run())))


# --- what comes back ------------------------------------------------------------------------
class Watch:
    """Estimates on ``workers/*/intent`` (seq per worker, latency) and the trackers' counters.

    The callback only appends; a thread parses every 0.2 s.
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.inbox: list[tuple[float, bytes]] = []
        self.last_seq: dict[str, int] = {}
        self.estimates = self.gaps = self.duplicates = 0
        self.latencies: list[tuple[float, float]] = []  # (arrival, latency s)
        self.counters: dict[str, dict[str, int]] = {}
        self.stop = threading.Event()
        self.subs = [
            session.declare_subscriber(KEYS.all_intents(), self._on_intent),
            session.declare_subscriber(KEYS.all_services("tracker") + "/stats", self._on_stats),
        ]
        self.thread = threading.Thread(target=self._parse_loop, daemon=True)
        self.thread.start()

    def _on_intent(self, sample: zenoh.Sample) -> None:
        item = (time.perf_counter(), sample.payload.to_bytes())
        with self.lock:
            self.inbox.append(item)

    def _on_stats(self, sample: zenoh.Sample) -> None:
        rec = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.counters[rec["instance"]] = rec["counters"]

    def _parse_loop(self) -> None:
        while not self.stop.wait(0.2):
            self.parse()

    def parse(self) -> None:
        with self.lock:
            batch, self.inbox = self.inbox, []
        for arrived, payload in batch:
            rec = json.loads(payload)
            worker, seq = rec["worker_id"], rec["seq"]
            prev = self.last_seq.get(worker, 0)
            if seq <= prev:
                self.duplicates += 1
                continue
            self.gaps += seq - prev - 1
            self.last_seq[worker] = seq
            self.estimates += 1
            self.latencies.append((arrived, arrived - rec["detected_t_s"]))

    def total(self, name: str, prefix: bool = False) -> int:
        """A counter summed over the trackers (every counter starting so with ``prefix``)."""
        with self.lock:
            return sum(
                v
                for c in self.counters.values()
                for k, v in c.items()
                if k == name or (prefix and k.startswith(name))
            )

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        for s in self.subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        self.parse()


# --- processes ------------------------------------------------------------------------------
class Sampler:
    """CPU (% of one core) and RSS (MiB) of named processes, from ``/proc``, every period."""

    def __init__(self, pids: dict[str, int], period_s: float) -> None:
        self.pids = dict(pids)
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, float, float]]] = {n: [] for n in pids}
        self.load: list[tuple[float, float]] = []  # (time, 1-minute load average)
        self._prev: dict[str, tuple[float, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    @staticmethod
    def read(pid: int) -> tuple[float, float] | None:
        """``(cpu seconds, rss MiB)`` of a process, or ``None`` once it is gone."""
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return None
        fields = stat[stat.rindex(")") + 2 :].split()
        cpu = (int(fields[11]) + int(fields[12])) / TICK_S
        rss = [int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS")]
        return (cpu, rss[0] / 1024) if rss else None  # a zombie has no VmRSS

    def _loop(self) -> None:
        while not self._stop.is_set():
            now = time.perf_counter()
            self.load.append((now, os.getloadavg()[0]))
            for name, pid in self.pids.items():
                got = self.read(pid)
                if got is None:
                    continue
                cpu, rss = got
                prev = self._prev.get(name)
                self._prev[name] = (now, cpu)
                if prev is not None and now > prev[0]:
                    pct = 100 * (cpu - prev[1]) / (now - prev[0])
                    self.samples[name].append((now, pct, rss))
            self._stop.wait(self.period_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class Stack:
    """Router, policy cache, two trackers and the gateway, each its own process."""

    def __init__(self, trackers: int, log_dir: Path) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.http_port = free_port()
        self.cache = Path(tempfile.mkdtemp(prefix="aislesight-soak-"))
        self.log_dir = log_dir
        py = [sys.executable, "-m"]
        connect = ["--zenoh-connect", self.endpoint]
        stats = ["--stats-period-s", str(STATS_PERIOD_S)]
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.start("router", [*py, "services.cli", "router", "--zenoh-listen", self.endpoint])
        cache = ["--cache-dir", str(self.cache), "--layout", str(LAYOUT)]
        self.start("policy-cache", [*py, "services.policy_cache", *cache, *connect, *stats])
        for i in range(trackers):
            flags = ["--instance", f"soak-t{i + 1}", *connect, *stats]
            self.start(f"tracker-{i + 1}", [*py, "services.tracker", *flags])
        http = ["--http-port", str(self.http_port), *connect, *stats]
        self.start("gateway", [*py, "services.gateway", *http])

    def start(self, name: str, cmd: list[str], **kw: Any) -> subprocess.Popen[bytes]:
        env = dict(os.environ, AISLESIGHT_LOG_LEVEL="WARNING")
        log = (self.log_dir / f"{name}.log").open("wb")
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=log, **kw)
        self.procs[name] = proc
        return proc

    def metrics(self) -> dict[str, float]:
        """The gateway's Prometheus samples without labels."""
        url = f"http://127.0.0.1:{self.http_port}/metrics"
        with urllib.request.urlopen(url, timeout=5) as response:
            text = response.read().decode()
        out = {}
        for line in text.splitlines():
            parts = line.split()
            if len(parts) == 2 and not line.startswith("#") and "{" not in parts[0]:
                out[parts[0]] = float(parts[1])
        return out

    def ready(self) -> bool:
        try:
            url = f"http://127.0.0.1:{self.http_port}/readyz"
            with urllib.request.urlopen(url, timeout=2) as response:
                return bool(response.status == 200)
        except (urllib.error.URLError, OSError):
            return False

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                log = (self.log_dir / f"{name}.log").read_text(errors="replace")[-3000:]
                raise SystemExit(f"{name} exited with {proc.returncode}:\n{log}")

    def stop(self) -> None:
        for proc in reversed(list(self.procs.values())):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        shutil.rmtree(self.cache, ignore_errors=True)


def wait_for(what: str, condition: Any, stack: Stack, timeout_s: float = 120.0) -> None:
    deadline = time.perf_counter() + timeout_s
    while not condition():
        stack.check_alive()
        if time.perf_counter() > deadline:
            raise SystemExit(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(0.1)


# --- the run --------------------------------------------------------------------------------
def run(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    stack = Stack(args.trackers, work)
    sampler: Sampler | None = None
    try:
        session = open_session([stack.endpoint], threading.Event())
        assert session is not None
        try:
            watch = Watch(session)
            wait_for("the gateway's /readyz", stack.ready, stack)
            wait_for(
                "every tracker's tables",
                lambda: (
                    len(watch.counters) == args.trackers
                    and all(c.get("models_loaded", 0) >= 1 for c in watch.counters.values())
                ),
                stack,
            )
            sse = stack.start(
                "sse-clients",
                [sys.executable, __file__, "--sse", str(work / "sse.json"), "--port",
                 str(stack.http_port), "--sse-clients", str(args.sse_clients)],
                stdin=subprocess.PIPE,
            )  # fmt: skip
            wait_for(
                "the SSE clients",
                lambda: stack.metrics().get("aislesight_sse_clients", 0) >= args.sse_clients,
                stack,
            )
            seconds = args.minutes * 60
            pub = stack.start(
                "publisher",
                [sys.executable, __file__, "--publish", str(work / "pub.json"), "--endpoint",
                 stack.endpoint, "--workers", str(args.workers), "--rate-hz", str(args.rate_hz),
                 "--seconds", str(seconds), *(["--block"] if args.block else [])],
            )  # fmt: skip
            pids = {n: p.pid for n, p in stack.procs.items()} | {"soak": os.getpid()}
            sampler = Sampler(pids, args.sample_s)
            started = time.perf_counter()
            while pub.poll() is None:
                for name, proc in stack.procs.items():
                    if name != "publisher" and proc.poll() is not None:
                        stack.check_alive()
                time.sleep(0.5)
            if pub.returncode != 0:
                stack.check_alive()
            published = json.loads((work / "pub.json").read_text())
            settle(watch, published["offered"])
            metrics = stack.metrics()
            assert sse.stdin is not None
            watch.parse()
            sse.stdin.write(f"{watch.estimates}\n".encode())
            sse.stdin.close()
            sse.wait(timeout=60)
            sampler.close()
            watch.close()
            return summary(args, watch, sampler, published, metrics, started, work)
        finally:
            session.close()  # type: ignore[no-untyped-call]
    finally:
        if sampler is not None:
            sampler.close()
        stack.stop()


def settle(watch: Watch, offered: int, timeout_s: float = 60.0) -> None:
    """Wait until the trackers handled every pose and their estimates arrived here (or the
    counts stop moving for 5 s)."""
    deadline = time.perf_counter() + timeout_s
    last, still_since = (-1, -1), time.perf_counter()
    while time.perf_counter() < deadline:
        time.sleep(2 * STATS_PERIOD_S)
        watch.parse()
        now = (watch.total("poses_handled"), watch.estimates)
        if now[0] >= offered and now[1] + watch.duplicates >= watch.total("intents_published"):
            return
        if now != last:
            last, still_since = now, time.perf_counter()
        elif time.perf_counter() - still_since > 5.0:
            return


def summary(
    args: argparse.Namespace,
    watch: Watch,
    sampler: Sampler,
    published: dict[str, Any],
    metrics: dict[str, float],
    started: float,
    work: Path,
) -> dict[str, Any]:
    warm_until = started + min(60.0, args.minutes * 60 / 4)
    lat = np.array([s for t, s in watch.latencies if t >= warm_until]) * 1000
    sse = json.loads((work / "sse.json").read_text())
    handled = watch.total("poses_handled")
    rejected = watch.total("rejected_", prefix=True)
    lost_poses = max(0, published["offered"] - handled)
    lost_estimates = max(0, watch.total("intents_published") - watch.estimates)
    gateway_gaps = int(metrics.get("aislesight_estimate_seq_gaps_total", 0))
    rss_growth, rss, cpu = {}, {}, {}
    for name, samples in sampler.samples.items():
        steady = [s for s in samples if s[0] >= warm_until] or samples[-1:]
        if not steady:
            continue
        rss_growth[name] = round(steady[-1][2] - steady[0][2], 1)
        rss[name] = round(steady[-1][2], 1)
        cpu[name] = round(float(np.mean([s[1] for s in steady])), 1)
    if args.plot:
        plot(sampler, started, warm_until, args, Path(args.plot))

    def pct(q: float) -> float | None:
        return round(float(np.percentile(lat, q)), 2) if lat.size else None

    return {
        "minutes": args.minutes,
        "workers": args.workers,
        "rate_hz": args.rate_hz,
        "congestion_control": "block" if args.block else "drop",
        "offered": published["offered"],
        "offered_per_s": round(published["offered"] / published["elapsed_s"], 1),
        "publisher_max_lag_ms": round(published["max_lag_ms"], 1),
        "handled": handled,
        "received_min": min(
            (c.get("poses_received", 0) for c in watch.counters.values()), default=0
        ),
        "rejected": rejected,
        "published": watch.total("intents_published"),
        "estimates": watch.estimates,
        "duplicates": watch.duplicates,
        "lost_poses": lost_poses,
        "lost_estimates": lost_estimates,
        "lost": lost_poses + lost_estimates,
        "seq_gaps": watch.gaps + sum(c["gaps"] for c in sse) + gateway_gaps,
        "seq_gaps_here": watch.gaps,
        "seq_gaps_sse": sum(c["gaps"] for c in sse),
        "seq_gaps_gateway": gateway_gaps,
        "sse_clients": len(sse),
        "sse_intents_min": min((c["intents"] for c in sse), default=0),
        "sse_dropped": sum(c["dropped"] for c in sse),
        "tracker_internal_errors": watch.total("internal_errors"),
        "latency_samples": int(lat.size),
        "p50_ms": pct(50),
        "p99_ms": pct(99),
        "max_ms": round(float(lat.max()), 2) if lat.size else None,
        "rss_growth_mb": rss_growth,
        "rss_mb": rss,
        "cpu_pct": cpu,
        "load_avg": round(
            float(np.mean([v for t, v in sampler.load if t >= warm_until] or [0])), 1
        ),
        "cpus": os.cpu_count(),
        "plot": str(args.plot) if args.plot else None,
    }


def plot(sampler: Sampler, started: float, warm_until: float, args: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cpu, ax_rss) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, samples in sampler.samples.items():
        if not samples:
            continue
        t = [(s[0] - started) / 60 for s in samples]
        ax_cpu.plot(t, [s[1] for s in samples], label=name, linewidth=1)
        ax_rss.plot(t, [s[2] for s in samples], label=name, linewidth=1)
    for ax in (ax_cpu, ax_rss):
        ax.axvline((warm_until - started) / 60, color="grey", linestyle=":", linewidth=1)
        ax.grid(alpha=0.3)
    ax_cpu.set_ylabel("CPU, % of one core")
    ax_rss.set_ylabel("RSS, MiB")
    ax_rss.set_xlabel("minutes since the fleet started (dotted: end of warm-up)")
    ax_cpu.set_title(
        f"soak: {args.workers} workers × {args.rate_hz:g} Hz, {args.minutes:g} min, "
        f"{args.sse_clients} SSE clients"
    )
    ax_cpu.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=1000)
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--trackers", type=int, default=2)
    parser.add_argument("--sse-clients", type=int, default=20)
    parser.add_argument("--sample-s", type=float, default=1.0, help="CPU/RSS sampling period")
    parser.add_argument("--plot", default=str(ROOT / "docs" / "reliability" / "soak.png"))
    parser.add_argument(
        "--block", action="store_true", help="publish poses with congestion control block"
    )
    parser.add_argument("--logs", type=Path, help="keep the processes' logs in this folder")
    parser.add_argument("--publish", type=Path, help=argparse.SUPPRESS)  # internal roles
    parser.add_argument("--sse", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish is not None:
        publish(args.endpoint, args.workers, args.rate_hz, args.seconds, args.publish, args.block)
        return 0
    if args.sse is not None:
        sse_process(args.port, args.sse_clients, args.sse)
        return 0
    with tempfile.TemporaryDirectory(prefix="aislesight-soak-") as tmp:
        work = args.logs or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        result = run(args, work)
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
