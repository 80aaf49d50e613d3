"""A rack moved on the running system: put the changed layout -> the tracker's first estimate on it.

One command (after ``make install``)::

    .venv/bin/python bench/layout_rebuild.py [--map warehouse-10-20-10-2-1] [--goals 10]
                                             [--repeats 3]

Starts a router, the policy cache on the warehouse map (``bench/policy_build.py``'s goals) and
a tracker, each its own process on a free loopback port. A worker walks back and forth between
two aisle cells beside a rack block (a pose every 20 ms, half a second apart in its own clock).
Then the same layout id is put again with that block moved one cell east (``moved_block``), and
the worker steps into a cell the move freed: the first estimate whose cell or next cell is that
cell is the first computed on the new tables. Printed per run: put -> that estimate (seconds),
the policy cache's build seconds and status message, and whether the worker's track was
carried across the change (its step count goes on, ``tracks_carried``). Both ways run in the
same invocation, in fresh stacks: the policy cache as it is (incremental rebuild from the
cached tables) and with ``--cold-rebuilds`` (every new layout built cold, as before); the
ratio is printed. The machine may be shared: compare only figures from the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from policy_build import moved_block, warehouse  # noqa: E402
from tracker_load import free_port  # noqa: E402

from services.session import open_session  # noqa: E402
from shared.core.layout import Layout  # noqa: E402
from shared.keys import KeySpace  # noqa: E402
from shared.layout_file import doc_from_layout  # noqa: E402
from shared.wire import PolicyStatus, PoseSample, decode, encode  # noqa: E402

KEYS = KeySpace()
LAYOUT_ID = "bench-rebuild"
WORKER = "w0"
POSE_PERIOD_S = 0.02
WALK_STEP_S = 0.5
TIMEOUT_S = 180.0


def document(layout: Layout) -> str:
    """The layout file of ``layout`` under the bench's id (the paper's model)."""
    renamed = Layout(LAYOUT_ID, layout.free, layout.goals, layout.cell_size_m, layout.origin_m)
    return doc_from_layout(renamed).model_dump_json(exclude_none=True)


def walk_cells(
    old: Layout, new: Layout
) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    """``(a2, a, b)``: ``b`` a cell the change freed, ``a`` its neighbour free in both layouts,
    ``a2`` a neighbour of ``a`` free in both (the walk before the change is ``a2 <-> a``)."""
    both = old.free & new.free
    for y, x in zip(*np.nonzero(new.free & ~old.free), strict=True):
        for dx, dy in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            ax, ay = int(x) + dx, int(y) + dy
            if not (old.in_bounds(ax, ay) and both[ay, ax]):
                continue
            for ex, ey in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                bx, by = ax + ex, ay + ey
                if (bx, by) != (int(x), int(y)) and old.in_bounds(bx, by) and both[by, bx]:
                    return (bx, by), (ax, ay), (int(x), int(y))
    raise SystemExit("the moved block frees no cell beside an aisle")


class Walker:
    """Publishes the worker's poses from its own thread: between ``cells`` in turn."""

    def __init__(self, session: zenoh.Session, layout: Layout) -> None:
        self.session, self.layout = session, layout
        self.cells: tuple[tuple[int, int], tuple[int, int]] = ((0, 0), (0, 0))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        cs, (ox, oy) = self.layout.cell_size_m, self.layout.origin_m
        return ox + (cell[0] + 0.5) * cs, oy + (cell[1] + 0.5) * cs

    def _run(self) -> None:
        t_s, i = 0.0, 0
        key = KEYS.worker_pose(WORKER)
        while not self.stop.is_set():
            x, y = self.centre(self.cells[i % 2])
            self.session.put(key, encode(PoseSample(t_s=t_s, x_m=x, y_m=y)))
            t_s += WALK_STEP_S
            i += 1
            time.sleep(POSE_PERIOD_S)


class Intents:
    """The worker's estimates, with their arrival times (monotonic seconds)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[float, dict[str, Any]]] = []
        self.sub = session.declare_subscriber(KEYS.all_intents(), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        body = json.loads(sample.payload.to_bytes())
        if body.get("worker_id") == WORKER:
            with self.lock:
                self.items.append((time.monotonic(), body))

    def snapshot(self) -> list[tuple[float, dict[str, Any]]]:
        with self.lock:
            return list(self.items)


def wait_for(what: str, condition: Any, timeout_s: float = TIMEOUT_S) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.005)


def ready(session: zenoh.Session, key: str | None = None) -> PolicyStatus | None:
    for reply in session.get(KEYS.policy_status(LAYOUT_ID), timeout=2.0):
        if reply.ok is not None:
            status = decode(PolicyStatus, reply.ok.payload.to_bytes())
            if status.state == "ready" and (key is None or status.key == key):
                return status
    return None


class TrackerStats:
    """The tracker's latest published counters."""

    def __init__(self, session: zenoh.Session) -> None:
        self.latest: dict[str, int] = {}
        self.sub = session.declare_subscriber(KEYS.service_stats("tracker", "bench-t0"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.latest = dict(json.loads(sample.payload.to_bytes())["counters"])


def one_run(old: Layout, new: Layout, cold: bool) -> dict[str, Any]:
    """One stack; the change put once; what it took."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    tmp = Path(tempfile.mkdtemp(prefix="aislesight-rebuild-"))
    (tmp / "layout.json").write_text(document(old))
    env = dict(os.environ, AISLESIGHT_LOG_LEVEL="WARNING")
    common = ["--zenoh-connect", endpoint, "--stats-period-s", "0.25"]
    cache_flags = ["--cache-dir", str(tmp / "cache"), "--layout", str(tmp / "layout.json")]
    py = sys.executable
    quiet: dict[str, Any] = {"env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen([py, "-m", "services.cli", "router", "--zenoh-listen", endpoint], **quiet)
    ]
    time.sleep(0.5)
    cold_flag = ["--cold-rebuilds"] if cold else []
    procs.append(
        subprocess.Popen(
            [py, "-m", "services.policy_cache", *cache_flags, *common, *cold_flag], **quiet
        )
    )
    procs.append(
        subprocess.Popen([py, "-m", "services.tracker", "--instance", "bench-t0", *common], **quiet)
    )
    session = open_session((endpoint,), threading.Event())
    assert session is not None
    try:
        wait_for("the first tables", lambda: ready(session))
        a2, a, b = walk_cells(old, new)
        intents = Intents(session)
        stats = TrackerStats(session)
        walker = Walker(session, old)
        walker.cells = (a2, a)
        walker.thread.start()
        wait_for("estimates on the first layout", lambda: len(intents.snapshot()) >= 5)
        walker.cells = (a, b)
        time.sleep(0.2)  # the b poses are refused (a rack) until the new tables are there
        before = intents.snapshot()
        text = document(new)
        from shared.layout_file import parse_layout_json
        from shared.policy_store import policy_key

        loaded = parse_layout_json(text)
        key = policy_key(loaded.layout, loaded.model)
        t0 = time.monotonic()
        session.put(KEYS.layout(LAYOUT_ID), text.encode())

        def on_new() -> tuple[float, dict[str, Any]] | None:
            for t, body in intents.snapshot()[len(before) :]:
                if list(b) in (body["cell"], body["next_cell"]):
                    return t, body
            return None

        t1, first = wait_for("the first estimate on the new layout", on_new)
        walker.stop.set()
        status = wait_for("the new tables' status", lambda: ready(session, key))
        carried = wait_for("tracks_carried", lambda: stats.latest.get("tracks_carried"), 5.0)
        return {
            "cold_rebuilds": cold,
            "put_to_estimate_s": t1 - t0,
            "build_s": status.build_s,
            "message": status.message,
            "step_before": before[-1][1]["step"],
            "step_on_new": first["step"],
            "tracks_carried": carried,
        }
    finally:
        session.close()  # type: ignore[no-untyped-call]
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--map", default="warehouse-10-20-10-2-1")
    p.add_argument("--goals", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    old = warehouse(args.map, args.goals)
    if old is None:
        raise SystemExit(f"map {args.map} not found")
    new = moved_block(old)
    print(f"{args.map}, {args.goals} goals, {old.n_states} states; "
          f"{int((old.free != new.free).sum())} tiles changed")  # fmt: skip
    runs: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.repeats):
        for cold in (False, True):
            out = one_run(old, new, cold)
            runs[cold].append(float(out["put_to_estimate_s"]))
            print(json.dumps(out), flush=True)
    inc, cold_s = float(np.median(runs[False])), float(np.median(runs[True]))
    print(f"put -> first estimate on the new layout, median of {args.repeats}: "
          f"incremental {inc:.3f} s, cold {cold_s:.3f} s: {cold_s / inc:.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
