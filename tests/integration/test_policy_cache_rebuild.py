"""A layout put again with racks moved is rebuilt incrementally by the running policy cache
(real router, real process), and its tables are a cold build's, byte for byte."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from shared.fast.build import build_policy_fast
from shared.keys import KeySpace
from shared.layout_file import parse_layout_json
from shared.policy_store import PolicyCache
from shared.wire import PolicyStatus
from tests.integration.support import (
    Collector,
    Proc,
    client,
    free_port,
    get_one,
    policy_status,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()
INSTANCE = "rebuild"
ROWS = [
    "....................",
    ".#####..#####..####.",
    ".#####..#####..####.",
    "....................",
    ".#####..#####..####.",
    ".#####..#####..####.",
    "....................",
]
GOALS = [{"id": "a", "cell": [0, 0]}, {"id": "b", "cell": [19, 6]}, {"id": "c", "cell": [7, 3]}]


def document(name: str, rows: list[str], goals: list[dict[str, object]] = GOALS) -> str:
    return json.dumps({"name": name, "cell_size_m": 1.0, "grid": rows, "goals": goals})


def moved(rows: list[str], row_pair: tuple[int, int], old: str, new: str) -> list[str]:
    """``rows`` with the rack block ``old`` of two rows replaced by ``new`` (same length)."""
    out = list(rows)
    for r in row_pair:
        assert old in out[r]
        out[r] = out[r].replace(old, new, 1)
    return out


@dataclass
class Cache:
    endpoint: str
    cache_dir: Path
    router: Proc
    cache: Proc
    session: zenoh.Session
    stats: Collector


@pytest.fixture
def cache(tmp_path: Path) -> Iterator[Cache]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    router = start_router(endpoint, log_dir)
    procs = [router]
    session = None
    try:
        session = client(endpoint)
        proc = start_service(
            "services.policy_cache", endpoint, log_dir, "--cache-dir", str(tmp_path / "cache"),
            "--stats-period-s", "0.2", "--instance", INSTANCE,
        )  # fmt: skip
        procs.append(proc)
        stats = Collector(session, K.service_stats("policy-cache", INSTANCE))
        wait_until("the policy cache's token", lambda: tokens(session, K.all_services()))
        yield Cache(endpoint, tmp_path / "cache", router, proc, session, stats)
        assert proc.stop() == 0, proc.log()
        procs = [router]
    finally:
        if session is not None:
            session.close()
        for p in procs[::-1]:
            if p.popen.poll() is None:
                p.stop()


def put_and_wait(c: Cache, layout_id: str, text: str) -> PolicyStatus:
    """Put a document and wait for the ready status of its tables."""
    from shared.policy_store import policy_key

    loaded = parse_layout_json(text, layout_id)
    key = policy_key(loaded.layout, loaded.model)
    c.session.put(K.layout(layout_id), text.encode())

    def ready() -> PolicyStatus | None:
        status = policy_status(c.session, K, layout_id)
        return status if status and status.state == "ready" and status.key == key else None

    return wait_until(f"the tables of {layout_id}", ready, timeout_s=60)  # type: ignore[no-any-return]


def cold_bytes(tmp: Path, layout_id: str, text: str) -> bytes:
    """The policy file a cold build of ``text`` stores."""
    loaded = parse_layout_json(text, layout_id)
    result = PolicyCache(tmp).get_or_build(loaded.layout, loaded.model, build_policy_fast)
    assert not result.cached
    return result.path.read_bytes()


def counter(c: Cache, name: str, at_least: int) -> int:
    def seen() -> int | None:
        items = c.stats.items()
        value = int(items[-1]["counters"][name]) if items else -1
        return value if value >= at_least else None

    return wait_until(f"{name} >= {at_least}", seen)  # type: ignore[no-any-return]


def test_moved_racks_are_rebuilt_incrementally_and_equal_a_cold_build(
    cache: Cache, tmp_path: Path
) -> None:
    first = document("aisle", ROWS)
    shifted = moved(ROWS, (1, 2), ".#####..", "..#####.")  # a block one cell east
    again = moved(shifted, (4, 5), "..####.", ".####..")  # and another one west
    other = document("aisle", [r[:12] for r in ROWS], [{"id": "a", "cell": [0, 0]}])
    cases = [
        ("aisle", first, ""),  # cold: nothing cached yet
        ("aisle", document("aisle", shifted), "layout 'aisle' (4 tiles changed)"),  # same id
        ("aisle-b", document("aisle-b", again), "layout 'aisle' (4 tiles changed)"),  # new id
        ("small", other, ""),  # another map size: cold
    ]
    for i, (layout_id, text, source) in enumerate(cases):
        status = put_and_wait(cache, layout_id, text)
        assert status.cached is False
        if source:
            assert status.message == f"rebuilt incrementally from the tables of {source}"
        else:
            assert status.message == ""
        ok, served = get_one(cache.session, K.policy(layout_id))
        assert ok, served
        assert served == cold_bytes(tmp_path / f"cold-{i}", layout_id, text), layout_id
    assert counter(cache, "builds_done", 4) == 4
    assert counter(cache, "builds_incremental", 2) == 2
    assert "rebuilt incrementally" in cache.cache.log()


def test_a_seed_whose_file_is_damaged_gives_a_cold_build(cache: Cache, tmp_path: Path) -> None:
    first = put_and_wait(cache, "aisle", document("aisle", ROWS))
    assert first.key is not None
    path = cache.cache_dir / f"{first.key}.aislpol"
    path.write_bytes(path.read_bytes()[:-10])  # truncated: never used
    text = document("aisle", moved(ROWS, (1, 2), ".#####..", "..#####."))
    status = put_and_wait(cache, "aisle", text)
    assert status.message == "" and status.cached is False
    ok, served = get_one(cache.session, K.policy("aisle"))
    assert ok and served == cold_bytes(tmp_path / "cold", "aisle", text)
    assert "not rebuilding aisle from aisle" in cache.cache.log()
