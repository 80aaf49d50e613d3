"""Gateway load benchmark through a real router. One command (after ``make install``)::

    .venv/bin/python bench/gateway_load.py [--workers 1000] [--rate-hz 2] [--seconds 10]
                                           [--sse-clients 100] [--ingest-rate 10000]

Starts a router (``aislesight router``) and the gateway (``python -m services.gateway``), each
its own process on free loopback ports, and a publisher process that puts ``IntentEstimate``
messages for W workers at R Hz each, spread evenly over every period (as the trackers' output
arrives; the estimates are real ones of the paper walk, with each worker's id and ``seq``).
Then three phases, each while the estimates flow in:

1. **Queries.** ``GET /api/v1/workers/{id}`` over random worker ids with ``wrk`` (Debian's
   package; a Python client when it is absent) for the given seconds: requests/s and p50/p99.
   The baseline, measured the same way in the same run, is ``GET /healthz`` (the framework's
   own floor): the ratio is what a worker lookup costs on top of it.
2. **Ingest.** The publisher offers ``--ingest-rate`` estimates/s while the query load goes on;
   the gateway's own counter (``/metrics``) says how many it ingested per second, and whether
   any was lost.
3. **SSE.** ``--sse-clients`` clients read ``/api/v1/events`` at once (one asyncio process)
   while W workers x R Hz flow in; each checks every worker's ``seq`` for gaps: a client that
   keeps up loses nothing.

Ends with one JSON line of every figure.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.sse_stream import SSE_ID, frames, open_events  # noqa: E402
from shared.keys import KeySpace  # noqa: E402

KEYS = KeySpace()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("AISLESIGHT_LOG_LEVEL", "WARNING")
    return env


def spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    handle = log.open("wb")
    return subprocess.Popen(args, cwd=ROOT, env=child_env(), stdout=handle, stderr=handle)


def template_estimate() -> bytes:
    """A real estimate of the paper walk (its middle step), with placeholders for id and seq."""
    import io

    from services.cli import replay

    out = io.StringIO()
    args = argparse.Namespace(
        layout=ROOT / "examples/paper/layout.json",
        trajectory=ROOT / "examples/paper/trajectory.csv",
        format="jsonl", plot=None, plot_worker=None, skip_invalid=False,
    )  # fmt: skip
    replay.run(args, out)
    record = json.loads(out.getvalue().splitlines()[17])
    n = len(record["probabilities"]) - 2
    record.update(
        schema_version=1, worker_id="@W@", layout_id="paper-20x20", seq=999999991,
        track={"delta": list(record["probabilities"].values()), "recent": [[0.5] * n],
               "step": record["step"], "motion": {"cell": record["next_cell"], "heading": 0},
               "resumable": True},
    )  # fmt: skip
    return json.dumps(record, separators=(",", ":")).encode()


# --- the publisher (its own process) -------------------------------------------------------
def publish(endpoint: str, workers: int, rate_hz: float, seconds: float, prefix: str) -> None:
    """Put ``workers`` x ``rate_hz`` estimates/s for ``seconds``; print how many per worker."""
    import zenoh

    from services.session import client_config

    session = zenoh.open(client_config([endpoint]))
    template = template_estimate()
    head, rest = template.split(b"@W@")
    mid, tail = rest.split(b"999999991")
    ids = [f"{prefix}{i}" for i in range(workers)]
    keys = [KEYS.worker_intent(w) for w in ids]
    pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
            for k in keys]  # fmt: skip
    seqs = [0] * workers
    total = workers * rate_hz * seconds
    start = time.perf_counter()
    sent = 0
    i = 0
    while sent < total:
        due = int((time.perf_counter() - start) * workers * rate_hz)
        if sent >= due:
            time.sleep(0.0005)
            continue
        for _ in range(min(due - sent, 2000)):
            seqs[i] += 1
            pubs[i].put(head + ids[i].encode() + mid + str(seqs[i]).encode() + tail)
            sent += 1
            i = (i + 1) % workers
    elapsed = time.perf_counter() - start
    print(json.dumps({"sent": sent, "seconds": elapsed, "rate": sent / elapsed,
                      "last_seq": dict(zip(ids, seqs, strict=True))}), flush=True)  # fmt: skip
    time.sleep(0.5)
    session.close()


def start_publisher(endpoint: str, workers: int, rate: float, seconds: float, prefix: str) -> Any:
    args = [sys.executable, __file__, "--publish", endpoint, str(workers), str(rate),
            str(seconds), prefix]  # fmt: skip
    return subprocess.Popen(args, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE)


def publisher_result(proc: Any) -> dict[str, Any]:
    out, _ = proc.communicate(timeout=120)
    return json.loads(out.decode().strip().splitlines()[-1])


# --- HTTP load ------------------------------------------------------------------------------
WRK_SCRIPT = """
math.randomseed(7)
local n = {n}
request = function()
  return wrk.format("GET", "/api/v1/workers/{prefix}" .. math.random(0, n - 1))
end
"""


def wrk_run(base: str, path: str | None, seconds: float, workers: int, prefix: str,
            connections: int) -> dict[str, float]:  # fmt: skip
    """Requests/s and latency percentiles (ms) with wrk (``path`` None: random worker ids)."""
    args = ["wrk", "-t", "1", "-c", str(connections), "-d", f"{seconds:.0f}s", "--latency"]
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as script:
        script.write(WRK_SCRIPT.replace("{n}", str(workers)).replace("{prefix}", prefix))
    if path is None:
        args += ["-s", script.name]
    out = subprocess.run([*args, base + (path or "/")], capture_output=True, text=True).stdout
    os.unlink(script.name)
    rate = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))  # type: ignore[union-attr]
    pct = {}
    for p in ("50", "99"):
        m = re.search(rf"\s{p}%\s+([\d.]+)(us|ms|s)", out)
        value = float(m.group(1)) * {"us": 0.001, "ms": 1.0, "s": 1000.0}[m.group(2)]  # type: ignore[union-attr]
        pct[f"p{p}_ms"] = value
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    return {"rps": rate, **pct, "errors": float(non2xx.group(1)) if non2xx else 0.0}


async def py_load(host: str, port: int, path: str | None, seconds: float, workers: int,
                  prefix: str, connections: int) -> dict[str, float]:  # fmt: skip
    """The same measurement without wrk: keep-alive HTTP/1.1 over raw asyncio streams."""
    latencies: list[float] = []
    errors = 0
    deadline = time.perf_counter() + seconds
    rng = random.Random(7)

    async def one() -> None:
        nonlocal errors
        reader, writer = await asyncio.open_connection(host, port)
        while time.perf_counter() < deadline:
            target = path or f"/api/v1/workers/{prefix}{rng.randrange(workers)}"
            t0 = time.perf_counter()
            writer.write(f"GET {target} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
            head = await reader.readuntil(b"\r\n\r\n")
            length = int(re.search(rb"content-length: (\d+)", head.lower()).group(1))  # type: ignore[union-attr]
            await reader.readexactly(length)
            latencies.append(time.perf_counter() - t0)
            errors += not head.startswith(b"HTTP/1.1 200")
        writer.close()

    await asyncio.gather(*(one() for _ in range(connections)))
    latencies.sort()
    n = len(latencies)
    return {"rps": n / seconds, "p50_ms": latencies[n // 2] * 1000,
            "p99_ms": latencies[int(n * 0.99)] * 1000, "errors": float(errors)}  # fmt: skip


def http_load(base: str, port: int, path: str | None, seconds: float, workers: int,
              prefix: str, connections: int = 16) -> dict[str, float]:  # fmt: skip
    if shutil.which("wrk"):
        return wrk_run(base, path, seconds, workers, prefix, connections)
    return asyncio.run(py_load("127.0.0.1", port, path, seconds, workers, prefix, connections))


def metric(base: str, name: str) -> float:
    import urllib.request

    text = urllib.request.urlopen(base + "/metrics", timeout=10).read().decode()
    for line in text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[-1])
    raise KeyError(name)


# --- SSE clients ----------------------------------------------------------------------------


async def sse_clients(port: int, n: int, seconds: float) -> list[dict[str, Any]]:
    """``n`` clients reading the stream for ``seconds``: per client, intents and seq gaps."""

    async def one(k: int) -> dict[str, Any]:
        reader, writer = await open_events(port)
        last: dict[bytes, int] = {}
        intents = gaps = 0
        dropped = False
        deadline = time.perf_counter() + seconds
        async for done in frames(reader, 1.0, lambda: time.perf_counter() < deadline):
            dropped = dropped or b"event: dropped" in done
            for worker, seq in SSE_ID.findall(done):
                s = int(seq)
                prev = last.get(worker)
                if prev is not None and s != prev + 1:
                    gaps += 1
                last[worker] = s
                intents += 1
        writer.close()
        return {"client": k, "intents": intents, "gaps": gaps, "dropped": dropped,
                "last": {w.decode(): s for w, s in last.items()}}  # fmt: skip

    return await asyncio.gather(*(one(k) for k in range(n)))


def sse_phase(port: int, clients: int, seconds: float, result_file: Path) -> None:
    results = asyncio.run(sse_clients(port, clients, seconds))
    result_file.write_text(json.dumps(results))


# --- main -----------------------------------------------------------------------------------
def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--publish":
        endpoint, workers, rate, seconds, prefix = sys.argv[2:7]
        publish(endpoint, int(workers), float(rate), float(seconds), prefix)
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "--sse":
        sse_phase(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), Path(sys.argv[5]))
        return 0
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--workers", type=int, default=1000)
    p.add_argument("--rate-hz", type=float, default=2.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--sse-clients", type=int, default=100)
    p.add_argument("--ingest-rate", type=float, default=10_000.0)
    p.add_argument("--connections", default="4,16", help="HTTP connections of each query run")
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="gateway-bench-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    py = sys.executable
    procs = [spawn([py, "-m", "services.cli", "router", "--zenoh-listen", endpoint],
                   tmp / "router.log")]  # fmt: skip
    time.sleep(1.0)
    gateway = [py, "-m", "services.gateway", "--zenoh-connect", endpoint, "--http-port",
               str(port), "--history", "16"]  # fmt: skip
    procs.append(spawn(gateway, tmp / "gateway.log"))
    figures: dict[str, Any] = {"load_tool": "wrk" if shutil.which("wrk") else "python"}
    try:
        for _ in range(200):
            try:
                metric(base, "aislesight_gateway_zenoh_connected")
                break
            except OSError:
                time.sleep(0.1)
        w, r, secs = a.workers, a.rate_hz, a.seconds
        warm = start_publisher(endpoint, w, r, 3.0, "w")  # every worker known before queries
        publisher_result(warm)

        print(f"1. queries while {w} workers x {r:g} Hz flow in ({secs:g} s each)")
        conns = [int(c) for c in a.connections.split(",")]
        pub = start_publisher(endpoint, w, r, 2 * secs * len(conns) + 4, "w")
        time.sleep(1.0)
        http_load(base, port, None, 2.0, w, "w")  # warm-up, not reported
        for c in conns:
            base_q = http_load(base, port, "/healthz", secs, w, "w", connections=c)
            lookups = http_load(base, port, None, secs, w, "w", connections=c)
            print(f"   {c:3d} connections  GET /healthz (baseline)   {base_q['rps']:6.0f} req/s  "
                  f"p50 {base_q['p50_ms']:.2f} ms  p99 {base_q['p99_ms']:.2f} ms")  # fmt: skip
            print(f"   {c:3d} connections  GET /api/v1/workers/{{id}}  {lookups['rps']:6.0f} req/s"
                  f"  p50 {lookups['p50_ms']:.2f} ms  p99 {lookups['p99_ms']:.2f} ms  "
                  f"({lookups['rps'] / base_q['rps']:.2f}x the baseline, "
                  f"{lookups['errors']:.0f} errors)")  # fmt: skip
            figures[f"healthz_c{c}"], figures[f"worker_lookup_c{c}"] = base_q, lookups
        publisher_result(pub)

        rate = a.ingest_rate
        print(f"2. ingest: {rate:g} estimates/s offered while GET /api/v1/workers/{{id}} runs")
        before = metric(base, "aislesight_estimates_received_total")
        n_ingest = 5000
        pub = start_publisher(endpoint, n_ingest, rate / n_ingest, secs, "i")
        during = http_load(base, port, None, secs, w, "w", connections=4)
        sent = publisher_result(pub)
        time.sleep(1.0)
        got = metric(base, "aislesight_estimates_received_total") - before
        ingest = {"offered_per_s": sent["rate"], "sent": sent["sent"], "ingested": got,
                  "ingested_per_s": got / sent["seconds"], "lost": sent["sent"] - got,
                  "queries_during": during}  # fmt: skip
        print(f"   offered {sent['rate']:.0f}/s, ingested {ingest['ingested_per_s']:.0f}/s, "
              f"lost {ingest['lost']:.0f}; queries meanwhile {during['rps']:.0f} req/s, p99 "
              f"{during['p99_ms']:.2f} ms")  # fmt: skip
        figures["ingest"] = ingest

        print(f"3. {a.sse_clients} SSE clients while {w} workers x {r:g} Hz flow in")
        out = tmp / "sse.json"
        readers = [py, __file__, "--sse", str(port), str(a.sse_clients), str(secs + 3), str(out)]
        clients = subprocess.Popen(readers, cwd=ROOT, env=child_env())
        time.sleep(1.5)
        pub = start_publisher(endpoint, w, r, secs, "s")
        sent = publisher_result(pub)
        clients.wait(timeout=120)
        results = json.loads(out.read_text())
        want = sum(sent["last_seq"].values())
        complete = [c for c in results if c["intents"] >= want and c["gaps"] == 0]
        sse = {"clients": len(results), "published": want,
               "received_min": min(c["intents"] for c in results),
               "received_max": max(c["intents"] for c in results),
               "gaps": sum(c["gaps"] for c in results),
               "dropped": sum(c["dropped"] for c in results),
               "clients_complete": len(complete)}  # fmt: skip
        print(
            f"   {sse['clients_complete']}/{sse['clients']} clients got all {want} estimates "
            f"(min {sse['received_min']}, gaps {sse['gaps']}, dropped {sse['dropped']})"
        )
        figures["sse"] = sse
    finally:
        for proc in procs[::-1]:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
