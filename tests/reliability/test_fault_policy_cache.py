"""The policy cache under faults: killed (SIGKILL) mid-build, restarted over a truncated,
tampered or partial table file, and two instances on one cache directory or two. Tables are
served only when their checksum holds; a damaged file is rebuilt; the tracker keeps tracking
while one of two caches dies."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from shared.policy_store import load_tables, loads_tables
from shared.wire import PolicyStatus
from tests.integration.support import (
    LAYOUT_ID,
    ROOT,
    ROWS,
    Collector,
    by_seq,
    child_env,
    get_one,
    paper_records,
    publish_rows,
    ready_status,
    replay_fields_equal,
    wait_until,
)
from tests.reliability.stack import K, Stack, kill, recovery, stack


def served_tables_verify(st: Stack, layout_id: str, key: str) -> int:
    """Every policy cache's reply to ``get policy/{id}`` passes the checksum and names
    ``key``; returns how many replied."""
    every = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE}
    got = st.s.get(K.policy(layout_id), timeout=5, **every)  # type: ignore[arg-type]
    replies = [r.ok.payload.to_bytes() for r in got if r.ok]
    for data in replies:
        loads_tables(data, expect_key=key)  # raises on a bad checksum, format or key
    return len(replies)


def statuses(st: Stack) -> Collector:
    return Collector(st.s, K.all_policy_status())


def big_layout(tmp_path: Path) -> Path:
    """A generated 161 × 63 warehouse, 10 goals: its cold build takes seconds."""
    out = tmp_path / "big.json"
    cmd = [sys.executable, "-m", "services.cli", "layout", "generate", "--blocks", "10", "20",
           "--block-size", "10", "2", "--aisle", "1", "-o", str(out)]  # fmt: skip
    subprocess.run(cmd, cwd=ROOT, env=child_env(), check=True, capture_output=True)
    return out


def test_killed_mid_build_it_builds_again_after_a_restart(tmp_path: Path) -> None:
    layout = big_layout(tmp_path)
    layout_id = "warehouse-10-20-10-2-1"
    cache_dir = tmp_path / "cache"
    with stack(tmp_path) as st:
        seen = statuses(st)
        st.start_cache("pc", cache_dir, layout=layout)

        def building() -> bool:
            got = [PolicyStatus.model_validate(v) for v in seen.items(K.policy_status(layout_id))]
            return any(s.state == "building" and s.progress > 0 for s in got)

        wait_until("the build under way", building, timeout_s=120)
        kill(st.procs["pc"])
        assert not list(cache_dir.glob("*.aislpol")), "a table file from a build never finished"
        restarted = time.monotonic()
        st.start_cache("pc", cache_dir, layout=None)  # the saved layout and active id only
        recovery(
            "tables ready after the restart", restarted,
            lambda: ready_status(st.s, K, layout_id), timeout_s=180,
        )  # fmt: skip
        ready = ready_status(st.s, K, layout_id)
        assert ready is not None and ready.cached is False and ready.key is not None
        assert served_tables_verify(st, layout_id, ready.key) == 1
        load_tables(cache_dir / f"{ready.key}.aislpol", expect_key=ready.key)


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_one_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def _empty(path: Path) -> None:
    path.write_bytes(b"")


@pytest.mark.parametrize("damage", [_truncate, _flip_one_byte, _empty], ids=lambda f: f.__name__)
def test_a_damaged_table_file_is_never_served_and_is_rebuilt(
    tmp_path: Path, damage: Callable[[Path], None]
) -> None:
    cache_dir = tmp_path / "cache"
    with stack(tmp_path) as st:
        st.start_cache("pc", cache_dir)
        first = wait_until("the tables", lambda: ready_status(st.s, K, LAYOUT_ID), timeout_s=60)
        assert first.key is not None
        assert st.procs["pc"].stop() == 0
        table = cache_dir / f"{first.key}.aislpol"
        good = table.read_bytes()
        damage(table)
        # a partial file left by a writer killed mid-write, beside it
        (cache_dir / f".{table.name}.partial").write_bytes(good[:1000])
        restarted = time.monotonic()
        st.start_cache("pc", cache_dir)
        recovery(
            "tables ready after the damage", restarted, lambda: ready_status(st.s, K, LAYOUT_ID)
        )
        again = ready_status(st.s, K, LAYOUT_ID)
        assert again is not None and again.cached is False  # rebuilt, not read
        assert served_tables_verify(st, LAYOUT_ID, first.key) == 1
        assert table.read_bytes() == good  # the rebuilt file is the original, bit for bit
        assert "rebuilt" in st.procs["pc"].log()


def test_two_caches_on_one_directory_or_two_and_the_tracker_survives_one(tmp_path: Path) -> None:
    shared_dir, other_dir = tmp_path / "shared", tmp_path / "other"
    with stack(tmp_path) as st:
        st.start_cache("pc-a", shared_dir)  # both build the same file at the same time
        st.start_cache("pc-b", shared_dir)
        st.start_cache("pc-c", other_dir)
        for name in ("pc-a", "pc-b", "pc-c"):
            wait_until(f"{name} alive", lambda n=name: st.has_token(K.service("policy-cache", n)))
        ready = wait_until("the tables", lambda: ready_status(st.s, K, LAYOUT_ID), timeout_s=60)
        assert ready.key is not None
        key = ready.key
        wait_until("three caches serve", lambda: served_tables_verify(st, LAYOUT_ID, key) == 3)
        for folder in (shared_dir, other_dir):
            load_tables(folder / f"{key}.aislpol", expect_key=key)
        assert not list(shared_dir.glob(".*.aislpol.*")), "a temporary file was left behind"

        st.start_tracker("pt1")
        wait_until("the tracker", lambda: st.has_token(K.service("tracker", "pt1")))
        intents = Collector(st.s, K.all_intents())
        want = paper_records()
        publish_rows(st.s, ["pw"], range(0, 12))
        kill(st.procs["pc-a"])
        killed_at = time.monotonic()
        assert served_tables_verify(st, LAYOUT_ID, key) == 2  # the others go on serving
        publish_rows(st.s, ["pw"], range(12, 24))
        # a tracker that starts now fetches its tables from a surviving cache, and takes over
        st.start_tracker("pt2")
        wait_until("tracker 2", lambda: st.has_token(K.service("tracker", "pt2")))
        assert st.procs["pt1"].stop() == 0
        kill(st.procs["pc-c"])
        publish_rows(st.s, ["pw"], range(24, len(ROWS)))
        got = lambda: by_seq(intents.items(K.worker_intent("pw")))  # noqa: E731
        wait_until("the whole walk", lambda: len(got()) >= len(want))
        replay_fields_equal(got(), want)
        print(f"walk completed {time.monotonic() - killed_at:.2f} s after the first cache died")
        ok, _ = get_one(st.s, K.policy(LAYOUT_ID))
        assert ok  # pc-b still serves
