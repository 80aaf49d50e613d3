"""The policy cache's counters are written by its serving and its build thread: every write
happens under the counters' lock, so none is lost and every snapshot is one moment."""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path
from typing import Any

from services.policy_cache.app import COUNTERS, PolicyCacheService
from services.policy_cache.registry import parse_registration
from services.policy_cache.settings import Settings
from shared.keys import KeySpace
from shared.wire import PolicyStatus, ServiceStats, decode

DOC = '{"name": "a", "grid": ["....", ".#..", "...."], "goals": [{"id": "g", "cell": [3, 2]}]}'


class RecordingSession:
    """Stands in for a zenoh session: keeps what is put."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes, **_: Any) -> None:
        self.puts.append((key, payload))


class GuardedCounter(Counter[str]):
    """A counter that notes every write made without ``lock`` held (and by which thread)."""

    def __init__(self, values: dict[str, int], lock: Any) -> None:
        super().__init__(values)
        self.lock = lock
        self.unguarded: list[tuple[str, str]] = []

    def __setitem__(self, key: str, value: int) -> None:
        if not self.lock.locked():
            self.unguarded.append((key, threading.current_thread().name))
        super().__setitem__(key, value)


def test_both_threads_write_counters_only_under_the_lock(tmp_path: Path) -> None:
    session = RecordingSession()
    settings = Settings(connect=(), keys=KeySpace(), cache_dir=tmp_path, instance="c1")
    service = PolicyCacheService(session, settings)  # type: ignore[arg-type]
    guarded = GuardedCounter(dict(service.counters), service._counters_lock)
    service.counters = guarded
    stop = threading.Event()
    builder = threading.Thread(target=service.build_loop, args=(stop,), name="build")
    builder.start()
    try:
        service.register(parse_registration("a", DOC))  # serving thread: layouts_registered

        def ready() -> bool:
            return any(
                key.endswith("policy/a/status") and decode(PolicyStatus, p).state == "ready"
                for key, p in list(session.puts)
            )

        for _ in range(2000):
            if ready():
                break
            stop.wait(0.01)
        assert ready()
    finally:
        stop.set()
        builder.join(timeout=30)
    service.publish_stats()
    last = decode(ServiceStats, session.puts[-1][1]).counters
    assert set(last) == set(COUNTERS)
    assert (last["layouts_registered"], last["builds_done"], last["builds_failed"]) == (1, 1, 0)
    assert guarded.unguarded == []
