"""The policy cache's directory fills up, then turns read-only: a layout put meanwhile gets a
clear refusal (a ``storage_failed`` rejection naming the cause, and a ``failed`` status), the
tables it already has are still served and the tracker keeps tracking; once space is back the
same layout registers and builds.

The directory is a small tmpfs mounted by the test (and remounted read-only); where no tmpfs
can be mounted (not root) that test skips and says so. A second test needs no privilege: the
policy cache runs under a file-size limit (``RLIMIT_FSIZE`` through ``prlimit``), so the
tables of a larger layout cannot be written: the build fails with the cause and the tables
already held are still served.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.policy_store import loads_tables
from shared.wire import PolicyStatus
from tests.integration.support import (
    LAYOUT_ID,
    ROWS,
    Collector,
    by_seq,
    get_one,
    paper_records,
    publish_rows,
    ready_status,
    replay_fields_equal,
    wait_until,
)
from tests.reliability.stack import K, Stack, stack

SMALL = {
    "name": "aisle-3", "cell_size_m": 1.0, "origin_m": [0.0, 0.0],
    "grid": ["....", ".##.", "...."],
    "goals": [{"id": "north", "cell": [1, 2]}, {"id": "south", "cell": [2, 0]}],
}  # fmt: skip


def _mount(*args: str) -> bool:
    if shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@pytest.fixture
def small_fs(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs, unmounted at the end."""
    target = tmp_path / "cache"
    target.mkdir()
    if not _mount("-t", "tmpfs", "-o", "size=1m", "tmpfs", str(target)):
        pytest.skip("cannot mount a tmpfs here (mount needs root)")
    try:
        yield target
    finally:
        subprocess.run(["umount", "-l", str(target)], check=False)


def fill(folder: Path) -> Path:
    """Write a file until the filesystem is full; returns it."""
    filler = folder / "filler"
    with filler.open("wb", buffering=0) as handle:
        try:
            while True:
                handle.write(b"\0" * 4096)
        except OSError:
            pass
    return filler


def refusal(st: Stack, rejected: Collector, statuses: Collector, layout_id: str) -> str:
    """Put a layout; wait for its rejection and ``failed`` status; return the message."""
    before = len(rejected.items())
    st.s.put(K.layout(layout_id), json.dumps(SMALL | {"name": layout_id}).encode())
    key = K.layout(layout_id)
    wait_until(
        f"{layout_id}'s rejection",
        lambda: [r for r in rejected.items()[before:] if r["key"] == key],
    )
    got = [r for r in rejected.items()[before:] if r["key"] == key][-1]
    assert got["code"] == "storage_failed", got
    failed = wait_until(
        f"{layout_id}'s failed status",
        lambda: [s for s in statuses.items(K.policy_status(layout_id)) if s["state"] == "failed"],
    )
    assert failed[-1]["message"] == got["message"]
    print(f"{layout_id}: {got['code']}: {got['message']}")
    return str(got["message"])


def still_serving(st: Stack) -> None:
    ok, data = get_one(st.s, K.policy(LAYOUT_ID))
    assert ok
    loads_tables(data)


def test_a_full_then_read_only_cache_directory(tmp_path: Path, small_fs: Path) -> None:
    want = paper_records()
    with stack(tmp_path) as st:
        st.start_cache("pc", small_fs)
        wait_until("the tables", lambda: ready_status(st.s, K, LAYOUT_ID), timeout_s=60)
        st.start_tracker("dt1")
        wait_until("the tracker", lambda: st.has_token(K.service("tracker", "dt1")))
        rejected = Collector(st.s, K.rejected())
        statuses = Collector(st.s, K.all_policy_status())
        intents = Collector(st.s, K.worker_intent("dw"))
        publish_rows(st.s, ["dw"], range(0, 12))

        filler = fill(small_fs)
        assert "No space left on device" in refusal(st, rejected, statuses, "full-1")
        still_serving(st)
        # room for a document but not for its tables: the build fails and says why
        with filler.open("r+b") as handle:
            handle.truncate(filler.stat().st_size - 8192)
        open_floor = SMALL | {"name": "open-1", "grid": ["." * 20] * 20}
        st.s.put(K.layout("open-1"), json.dumps(open_floor).encode())
        failed = wait_until(
            "open-1's failed build",
            lambda: [
                s for s in statuses.items(K.policy_status("open-1")) if s["state"] == "failed"
            ],
        )
        print(f"open-1: failed build: {failed[-1]['message']}")
        assert "No space left on device" in failed[-1]["message"]
        assert not list(small_fs.glob(".*.aislpol.*")), "a temporary table file was left"
        fill(small_fs)
        still_serving(st)
        publish_rows(st.s, ["dw"], range(12, 24))

        assert _mount("-o", "remount,ro", str(small_fs))
        assert "Read-only file system" in refusal(st, rejected, statuses, "ro-1")
        still_serving(st)
        publish_rows(st.s, ["dw"], range(24, len(ROWS)))
        wait_until("the whole walk", lambda: len(by_seq(intents.items())) >= len(want))
        replay_fields_equal(by_seq(intents.items()), want)

        assert _mount("-o", "remount,rw", str(small_fs))
        filler.unlink()
        st.s.put(K.layout("full-1"), json.dumps(SMALL | {"name": "full-1"}).encode())
        wait_until("full-1 built once space is back", lambda: ready_status(st.s, K, "full-1"))
        status = ready_status(st.s, K, "full-1")
        assert isinstance(status, PolicyStatus) and status.state == "ready"


@pytest.mark.skipif(shutil.which("prlimit") is None, reason="prlimit (util-linux) is not installed")
def test_a_file_size_limit_fails_the_build_clearly(tmp_path: Path) -> None:
    with stack(tmp_path) as st:
        # the paper tables (about 70 kB) fit under 128 kB; those of a 40 x 40 open floor do not
        st.start_cache("pc", tmp_path / "cache", wrapper=["prlimit", "--fsize=131072"])
        wait_until("the tables", lambda: ready_status(st.s, K, LAYOUT_ID), timeout_s=60)
        statuses = Collector(st.s, K.all_policy_status())
        big = SMALL | {"name": "big-1", "grid": ["." * 40] * 40}
        st.s.put(K.layout("big-1"), json.dumps(big).encode())
        failed = wait_until(
            "big-1's failed build",
            lambda: [s for s in statuses.items(K.policy_status("big-1")) if s["state"] == "failed"],
            timeout_s=60,
        )
        print(f"big-1: failed build: {failed[-1]['message']}")
        assert "File too large" in failed[-1]["message"]
        assert str(tmp_path / "cache") in failed[-1]["message"]  # the file is named
        assert not list((tmp_path / "cache").glob(".*.aislpol.*")), "a temporary file was left"
        still_serving(st)
        assert st.procs["pc"].popen.poll() is None
