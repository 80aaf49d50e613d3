"""``aislesight up``: router, policy cache, tracker and demo fleet; a signal stops them all."""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from shared.core.motion import pose_cell
from shared.keys import KeySpace
from shared.layout_file import load_layout
from shared.wire import PoseSample
from tests.integration.support import (
    ROOT,
    TIMEOUT_S,
    Collector,
    child_env,
    client,
    free_port,
    start_router,
    tokens,
    wait_until,
)

K = KeySpace()
LAYOUT = ROOT / "examples" / "paper" / "layout.json"


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting for a reaper that is not ours counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state != "Z"


@contextmanager
def running_up(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], dict[str, int]]]:
    """``aislesight up`` with two simulated workers, once both workers' intents arrive."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "services.cli", "up", "--zenoh-listen", endpoint, "--workers",
           "2", "--cache-dir", str(tmp_path / "cache")]  # fmt: skip
    up = subprocess.Popen(cmd, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    stdout = up.stdout
    assert stdout is not None
    threading.Thread(target=lambda: [lines.put(x) for x in stdout], daemon=True).start()
    seen: list[str] = []
    session = None
    pids: dict[str, int] = {}
    try:

        def banner_done() -> bool:
            while not lines.empty():
                seen.append(lines.get_nowait())
            return any(line.startswith("publish poses on") for line in seen)

        wait_until("up's banner", banner_done)
        pids = {ln.split()[1]: int(ln.split()[-1]) for ln in seen if ln.startswith("started ")}
        assert set(pids) == {"policy_cache", "tracker", "simulator"}
        assert any(K.all_intents() in ln for ln in seen)
        assert any(K.all_rejected() in ln for ln in seen)
        session = client(endpoint)
        intents = Collector(session, K.all_intents())
        rejected = Collector(session, K.all_rejected())
        wait_until(
            "intents of both simulated workers",
            lambda: {i["worker_id"] for i in intents.items()} >= {"sim-1", "sim-2"},
            timeout_s=40.0,
        )
        services = tokens(session, K.all_services())
        assert any("/policy-cache/" in t for t in services)
        assert any("/tracker/" in t for t in services)
        for item in intents.items()[:20]:
            assert abs(sum(item["probabilities"].values()) - 1.0) < 1e-9
        assert rejected.items() == []  # the simulated walks are valid input
        session.close()
        session = None
        yield up, pids
    finally:
        if session is not None:
            session.close()
        if up.poll() is None:
            up.kill()
            up.wait()
        for pid in pids.values():  # never leave a child behind, even when the test fails
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_up_runs_the_demo_and_a_signal_stops_everything(tmp_path: Path, signum: int) -> None:
    with running_up(tmp_path) as (up, pids):
        up.send_signal(signum)
        assert up.wait(timeout=TIMEOUT_S + 10) == 0
        assert not any(alive(pid) for pid in pids.values())  # reaped by up: no orphans


def test_children_stop_by_themselves_when_up_is_killed(tmp_path: Path) -> None:
    with running_up(tmp_path) as (up, pids):
        up.kill()
        up.wait()
        wait_until("every child to exit", lambda: not any(alive(p) for p in pids.values()))


def test_simulate_publishes_valid_walks(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path)
    try:
        session = client(endpoint)
        try:
            poses = Collector(session, K.all_poses())
            cmd = [sys.executable, "-m", "services.cli", "simulate", "--workers", "2",
                   "--rate-hz", "20", "--duration-s", "1.5", "--zenoh-connect", endpoint,
                   "--layout", str(LAYOUT)]  # fmt: skip
            done = subprocess.run(cmd, cwd=ROOT, env=child_env(), timeout=TIMEOUT_S, check=False)
            assert done.returncode == 0

            def both_walk() -> bool:
                keys = [k for k, _ in poses.pairs()]
                return all(keys.count(K.worker_pose(w)) >= 5 for w in ("sim-1", "sim-2"))

            wait_until("poses of both workers", both_walk)
        finally:
            session.close()
    finally:
        assert router.stop() == 0
    layout = load_layout(LAYOUT).layout
    by_worker: dict[str, list[PoseSample]] = {}
    for key, item in poses.pairs():
        worker = K.worker_of(key, "pose")
        assert worker is not None
        by_worker.setdefault(worker, []).append(PoseSample.model_validate(item))
    assert set(by_worker) == {"sim-1", "sim-2"}
    for samples in by_worker.values():
        times = [p.t_s for p in samples]
        assert times == sorted(times) and len(set(times)) == len(times)
        for p in samples:
            assert layout.is_free(*pose_cell(layout, p.x_m, p.y_m))
            assert p.heading_rad is not None and math.isfinite(p.heading_rad)
