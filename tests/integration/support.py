"""Helpers of the integration tests: free ports, processes, client sessions, bounded waits."""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from shared.keys import KeySpace
from shared.trajectory_file import read_trajectory
from shared.wire import PolicyStatus, PoseSample, decode, encode

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 20.0
LAYOUT = ROOT / "examples" / "paper" / "layout.json"
TRAJECTORY = ROOT / "examples" / "paper" / "trajectory.csv"
LAYOUT_ID = "paper-20x20"
"""The paper scenario: its layout file, its walk and the layout's id."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(what: str, condition: Callable[[], Any], timeout_s: float = TIMEOUT_S) -> Any:
    """Poll ``condition`` until it returns something truthy (returned); fail after the timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


class Proc:
    """A child process whose output goes to a log file (shown when a test fails)."""

    def __init__(self, name: str, args: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}-{time.monotonic_ns()}.log"
        self._log = self.log_path.open("wb")
        self.popen = subprocess.Popen(
            args, cwd=ROOT, stdout=self._log, stderr=subprocess.STDOUT, env=child_env()
        )

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout_s: float = TIMEOUT_S) -> int:
        """SIGTERM, then wait (bounded); kill and fail if it does not stop."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            code = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise AssertionError(f"{self.name} did not stop on SIGTERM:\n{self.log()}") from None
        finally:
            self._log.close()
        return code


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("AISLESIGHT_LOG_LEVEL", "INFO")
    return env


def start_router(endpoint: str, log_dir: Path) -> Proc:
    script = str(ROOT / "tests" / "integration" / "router_process.py")
    return Proc("router", [sys.executable, script, endpoint], log_dir)


def start_service(module: str, endpoint: str, log_dir: Path, *extra: str) -> Proc:
    args = [sys.executable, "-m", module, "--zenoh-connect", endpoint, *extra]
    return Proc(module.split(".")[-1], args, log_dir)


def client(endpoint: str) -> zenoh.Session:
    """A client session on ``endpoint`` (waits at most 20 s for the router)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", str(int(TIMEOUT_S * 1000)))
    return zenoh.open(conf)


class Collector:
    """Every sample on a key expression, as ``(key, parsed JSON)``, in arrival order."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[str, Any]] = []
        self.sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:  # appends only: never blocks
        item = (str(sample.key_expr), json.loads(sample.payload.to_bytes()))
        with self._lock:
            self._items.append(item)

    def pairs(self) -> list[tuple[str, Any]]:
        with self._lock:
            return list(self._items)

    def items(self, key: str | None = None) -> list[Any]:
        with self._lock:
            return [v for k, v in self._items if key is None or k == key]


def get_one(session: zenoh.Session, key: str, timeout_s: float = 5.0) -> tuple[bool, bytes]:
    """``(ok, payload)`` of the first reply to ``get key``; ``(False, b"")`` without a reply."""
    for reply in session.get(key, timeout=timeout_s):
        if reply.ok is not None:
            return True, reply.ok.payload.to_bytes()
        if reply.err is not None:
            return False, reply.err.payload.to_bytes()
    return False, b""


def tokens(session: zenoh.Session, key_expr: str) -> list[str]:
    """Keys of the liveliness tokens present under ``key_expr``."""
    return [str(r.ok.key_expr) for r in session.liveliness().get(key_expr, timeout=2.0) if r.ok]


class TimedCollector(Collector):
    """A :class:`Collector` that also records when each sample arrived (monotonic seconds)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.times: list[float] = []
        super().__init__(session, key_expr)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), json.loads(sample.payload.to_bytes()))
        with self._lock:
            self._items.append(item)
            self.times.append(time.monotonic())

    def timed(self, key: str) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, v) for t, (k, v) in zip(self.times, self._items, strict=True) if k == key]


def policy_status(session: zenoh.Session, keys: KeySpace, layout_id: str) -> PolicyStatus | None:
    """The policy cache's build status of a layout, or ``None`` without an answer."""
    ok, payload = get_one(session, keys.policy_status(layout_id), timeout_s=2.0)
    return decode(PolicyStatus, payload) if ok else None


def ready_status(session: zenoh.Session, keys: KeySpace, layout_id: str) -> PolicyStatus | None:
    """The status of a layout whose tables are ready, else ``None``."""
    status = policy_status(session, keys, layout_id)
    return status if status is not None and status.state == "ready" else None


def replay_records(layout: Path, trajectory: Path) -> list[dict[str, Any]]:
    """``aislesight replay``'s JSON records of a trajectory."""
    from services.cli import replay

    out = io.StringIO()
    args = argparse.Namespace(
        layout=layout, trajectory=trajectory, format="jsonl", plot=None, plot_worker=None,
        skip_invalid=False,
    )  # fmt: skip
    assert replay.run(args, out) == 0
    return [json.loads(line) for line in out.getvalue().splitlines()]


ROWS = read_trajectory(TRAJECTORY)
"""The paper walk's rows."""
DEFAULT_KEYS = KeySpace()


def paper_records(trajectory: Path = TRAJECTORY) -> list[dict[str, Any]]:
    return replay_records(LAYOUT, trajectory)


def publish_rows(
    session: zenoh.Session, workers: list[str], rows: range, pause_s: float = 0.03
) -> None:
    for i in rows:
        p = ROWS[i].pose
        body = encode(PoseSample(t_s=p.t_s, x_m=p.x_m, y_m=p.y_m, heading_rad=p.heading_rad))
        for w in workers:
            session.put(DEFAULT_KEYS.worker_pose(w), body)
        time.sleep(pause_s)


def by_seq(items: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Estimates deduplicated by ``seq`` (a repeat must be identical), in ``seq`` order."""
    seen: dict[int, dict[str, Any]] = {}
    for item in items:
        first = seen.setdefault(item["seq"], item)
        if first != item:
            differs = {
                k: (first.get(k), item.get(k))
                for k in first.keys() | item.keys()
                if first.get(k) != item.get(k)
            }
            raise AssertionError(
                f"{item.get('worker_id')}: seq {item['seq']} published twice with different "
                f"content: {differs}"
            )
    return [seen[s] for s in sorted(seen)]


def replay_fields_equal(got: list[dict[str, Any]], want: list[dict[str, Any]]) -> None:
    assert [g["seq"] for g in got] == list(range(1, len(want) + 1))
    for g, e in zip(got, want, strict=True):
        assert {k: g[k] for k in e} == e, f"step {e['step']} differs"
