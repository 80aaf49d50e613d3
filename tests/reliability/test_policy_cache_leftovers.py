"""Temporary table files left by a writer killed mid-write are removed when a policy cache
starts, once they have not been modified for ``STALE_TEMPORARY_S`` (a write in progress by
another instance on the same directory keeps its file fresh and is left alone)."""

from __future__ import annotations

import os
import time
from pathlib import Path

from shared.policy_store import STALE_TEMPORARY_S, PolicyCache
from tests.integration.support import LAYOUT_ID, ready_status, wait_until
from tests.reliability.stack import K, stack


def leftovers(cache_dir: Path) -> tuple[Path, Path, Path]:
    """An old temporary file, a fresh one and a table file (all of made-up content)."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    old = cache_dir / ".abc.aislpol.k2j4h1"
    fresh = cache_dir / ".def.aislpol.p9q8r7"
    table = cache_dir / "abc.aislpol"
    for path in (old, fresh, table):
        path.write_bytes(b"partial")
    an_hour_ago = time.time() - 3600
    os.utime(old, (an_hour_ago, an_hour_ago))
    os.utime(table, (an_hour_ago, an_hour_ago))
    return old, fresh, table


def test_only_temporaries_untouched_for_long_are_removed(tmp_path: Path) -> None:
    old, fresh, table = leftovers(tmp_path)
    cache = PolicyCache(tmp_path)
    assert cache.remove_stale_temporaries() == [old]
    assert not old.exists() and fresh.exists() and table.exists()
    # the same fresh file, seen a minute and more later, is stale
    later = time.time() + STALE_TEMPORARY_S + 1
    assert cache.remove_stale_temporaries(now=later) == [fresh]
    assert table.read_bytes() == b"partial"


def test_a_starting_policy_cache_removes_the_stale_leftovers(tmp_path: Path) -> None:
    cache_dir = tmp_path / "cache"
    old, fresh, table = leftovers(cache_dir)
    with stack(tmp_path) as st:
        st.start_cache("pc", cache_dir)
        wait_until("the tables", lambda: ready_status(st.s, K, LAYOUT_ID), timeout_s=60)
        assert not old.exists()
        assert fresh.exists() and table.exists()
        assert f"removed {old}" in st.procs["pc"].log()
