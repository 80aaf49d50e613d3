"""``aislesight up``: router, policy cache, tracker(s), gateway and demo fleet; a dead child is
restarted, one that cannot start stops the stack, a signal stops them all."""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
import zenoh

from shared.core.motion import pose_cell
from shared.keys import KeySpace
from shared.layout_file import load_layout
from shared.wire import PoseSample
from tests.integration.support import (
    ROOT,
    TIMEOUT_S,
    Collector,
    TimedCollector,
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


class Up:
    """A running ``aislesight up`` and the lines of its stdout."""

    def __init__(self, tmp_path: Path, *extra: str, gateway: bool = True) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.http_port = free_port()
        cmd = [sys.executable, "-m", "services.cli", "up", "--zenoh-listen", self.endpoint,
               "--cache-dir", str(tmp_path / "cache"), *extra]  # fmt: skip
        cmd += ["--http-port", str(self.http_port)] if gateway else ["--no-gateway"]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, text=True
        )
        self._lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.pids: set[int] = set()  # every child pid ever printed
        stdout = self.proc.stdout
        assert stdout is not None
        threading.Thread(target=lambda: [self._lines.put(x) for x in stdout], daemon=True).start()

    def lines(self) -> list[str]:
        """Every stdout line so far."""
        while not self._lines.empty():
            line = self._lines.get_nowait().rstrip("\n")
            self.seen.append(line)
            if line.startswith(("started ", "restarted ")):
                self.pids.add(int(line.split()[3]))
        return self.seen

    def wait_line(
        self, what: str, match: Callable[[str], bool], timeout_s: float = TIMEOUT_S
    ) -> str:
        """The first line (already seen or coming) that ``match`` accepts."""
        return str(wait_until(what, lambda: next(filter(match, self.lines()), None), timeout_s))

    def started(self) -> dict[str, int]:
        """Child name -> pid of the banner's ``started NAME pid N`` lines."""
        found = [ln.split() for ln in self.lines() if ln.startswith("started ")]
        return {words[1]: int(words[3]) for words in found}

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.lines()
        for pid in self.pids:  # never leave a child behind, even when the test fails
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@contextmanager
def running_up(tmp_path: Path, *extra: str, workers: int = 2) -> Iterator[Up]:
    """``aislesight up`` with simulated workers, once every worker's intents arrive."""
    up = Up(tmp_path, "--workers", str(workers), *extra)
    session = None
    try:
        up.wait_line("up's banner", lambda ln: ln.startswith("publish poses on"))
        assert {"policy_cache", "simulator"} <= set(up.started())
        assert "gateway" in up.started()
        assert any(K.all_intents() in ln for ln in up.lines())
        assert any(K.all_rejected() in ln for ln in up.lines())
        session = client(up.endpoint)
        intents = Collector(session, K.all_intents())
        rejected = Collector(session, K.all_rejected())
        wanted = {f"sim-{i + 1}" for i in range(workers)}
        wait_until(
            "intents of every simulated worker",
            lambda: {i["worker_id"] for i in intents.items()} >= wanted,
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
        yield up
    finally:
        if session is not None:
            session.close()
        up.close()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_up_runs_the_demo_and_a_signal_stops_everything(tmp_path: Path, signum: int) -> None:
    with running_up(tmp_path) as up:
        assert set(up.started()) >= {"policy_cache", "tracker", "simulator"}
        up.proc.send_signal(signum)
        assert up.proc.wait(timeout=TIMEOUT_S + 10) == 0
        assert not any(alive(pid) for pid in up.started().values())  # reaped: no orphans


def test_children_stop_by_themselves_when_up_is_killed(tmp_path: Path) -> None:
    with running_up(tmp_path) as up:
        up.proc.kill()
        up.proc.wait()
        pids = up.started().values()
        wait_until("every child to exit", lambda: not any(alive(p) for p in pids))


def last_seen(intents: TimedCollector, workers: set[str], since: float) -> bool:
    """True when every worker of ``workers`` has an estimate that arrived after ``since``."""
    return all(any(t > since for t, _ in intents.timed(K.worker_intent(w))) for w in workers)


def tracker_instances(session: zenoh.Session) -> set[str]:
    """Instance ids of the live trackers."""
    found = tokens(session, K.all_services("tracker"))
    return {key.rsplit("/", 1)[1] for key in found}


def tracked_by(session: zenoh.Session) -> dict[str, set[str]]:
    """Worker -> instances holding its ``tracked`` token."""
    out: dict[str, set[str]] = {}
    for key in tokens(session, K.all_tracked()):
        parsed = K.tracked_of(key)
        assert parsed is not None
        out.setdefault(parsed[0], set()).add(parsed[1])
    return out


def test_a_killed_tracker_is_restarted_and_serves_again(tmp_path: Path) -> None:
    workers = {"sim-1", "sim-2", "sim-3"}
    extra = ("--trackers", "2", "--status-period-s", "1")
    with running_up(tmp_path, *extra, workers=len(workers)) as up:
        session = client(up.endpoint)
        stopped: int | None = None
        try:
            intents = TimedCollector(session, K.all_intents())
            pids = up.started()
            wait_until("two trackers", lambda: len(tracker_instances(session)) == 2)
            old = tracker_instances(session)
            os.kill(pids["tracker-1"], signal.SIGKILL)
            line = up.wait_line("the restart", lambda ln: ln.startswith("restarted tracker-1"))
            words = line.split()
            new_pid = int(words[3])
            assert line == f"restarted tracker-1 pid {new_pid} (exit -9, restart 1)"
            assert new_pid != pids["tracker-1"] and alive(new_pid)
            restarted_at = time.monotonic()
            new = wait_until(
                "the restarted tracker's token",
                lambda: (tracker_instances(session) - old) or None,
            )
            assert len(new) == 1 and len(tracker_instances(session)) == 2
            (new_instance,) = new
            wait_until(
                "estimates of every worker after the restart",
                lambda: last_seen(intents, workers, restarted_at),
            )
            assert up.proc.poll() is None
            # the restarted tracker serves: with the other one stopped, it takes every worker
            stopped = pids["tracker-2"]
            os.kill(stopped, signal.SIGSTOP)
            wait_until(
                "the restarted tracker to track every worker",
                lambda: all(tracked_by(session).get(w) == {new_instance} for w in workers),
            )
            taken_at = time.monotonic()
            wait_until(
                "estimates of every worker from the restarted tracker",
                lambda: last_seen(intents, workers, taken_at),
            )
            os.kill(stopped, signal.SIGCONT)
            stopped = None
            resumed_at = time.monotonic()
            wait_until(
                "estimates of every worker once both serve",
                lambda: last_seen(intents, workers, resumed_at + 3.0),
                timeout_s=TIMEOUT_S + 3.0,
            )
            assert up.proc.poll() is None
            up.wait_line(
                "a status line with every worker, a rate and the ready layout",
                lambda ln: (
                    ln.startswith("[")
                    and " 3 workers tracked · " in ln
                    and " - estimates/s" not in ln
                    and ln.endswith("layout paper-20x20 ready · restarts tracker-1 1")
                ),
                timeout_s=TIMEOUT_S,
            )
        finally:
            if stopped is not None:
                os.kill(stopped, signal.SIGCONT)
            session.close()
        up.proc.send_signal(signal.SIGTERM)
        assert up.proc.wait(timeout=TIMEOUT_S + 10) == 0
        up.lines()
        assert not any(alive(pid) for pid in up.pids)


def test_a_child_that_cannot_start_stops_up(tmp_path: Path) -> None:
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "services.cli", "up", "--zenoh-listen", endpoint,
           "--no-demo", "--no-gateway", "--cache-dir", str(not_a_folder)]  # fmt: skip
    up = subprocess.Popen(
        cmd, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        out, err = up.communicate(timeout=90)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 1, err
    restarts = [ln for ln in out.splitlines() if ln.startswith("restarted policy_cache")]
    assert [ln.split("(")[1] for ln in restarts] == [f"exit 1, restart {k})" for k in range(1, 5)]
    assert "policy_cache exited 5 times in a row within 10 s of starting" in err
    assert out.splitlines()[-1] == "stopped"
    pids = [
        int(ln.split()[3]) for ln in out.splitlines() if ln.startswith(("started", "restarted"))
    ]
    assert not any(alive(pid) for pid in pids)


def test_up_starts_the_gateway(tmp_path: Path) -> None:
    up = Up(tmp_path, "--no-demo")
    try:
        up.wait_line("up's banner", lambda ln: ln.startswith("publish poses on"))
        base = f"http://127.0.0.1:{up.http_port}"
        assert f"dashboard: {base}/" in up.lines()
        assert f"api: {base}/api/v1" in up.lines()
        assert "gateway" in up.started()

        def healthy() -> bool:
            try:
                return httpx.get(f"{base}/healthz", timeout=2.0).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until("the gateway's /healthz", healthy, timeout_s=30.0)
        up.proc.send_signal(signal.SIGTERM)
        assert up.proc.wait(timeout=TIMEOUT_S + 10) == 0
    finally:
        up.close()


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
