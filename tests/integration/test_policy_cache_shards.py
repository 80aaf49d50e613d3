"""A policy cache that builds in goal shards (``--build-processes 2``, real router and process)
serves the one-process build's file byte for byte."""

from __future__ import annotations

from pathlib import Path

from shared.keys import KeySpace
from tests.integration.support import (
    client,
    free_port,
    get_one,
    start_router,
    start_service,
    tokens,
    wait_until,
)
from tests.integration.test_policy_cache_rebuild import ROWS, Cache, cold_bytes, document
from tests.integration.test_policy_cache_rebuild import put_and_wait as put_and_wait_ready

K = KeySpace()
GOALS = [
    {"id": "a", "cell": [0, 0]},
    {"id": "b", "cell": [19, 6]},
    {"id": "c", "cell": [7, 3]},
    {"id": "d", "cell": [14, 0]},
]


def test_a_sharded_build_serves_the_one_process_file(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    router = start_router(endpoint, log_dir)
    session = proc = None
    try:
        session = client(endpoint)
        proc = start_service(
            "services.policy_cache", endpoint, log_dir, "--cache-dir", str(tmp_path / "cache"),
            "--instance", "shards", "--build-processes", "2",
        )  # fmt: skip
        wait_until("the policy cache's token", lambda: tokens(session, K.all_services()))
        c = Cache(endpoint, tmp_path / "cache", router, proc, session, None)  # type: ignore[arg-type]
        text = document("aisle", ROWS, GOALS)  # type: ignore[arg-type]
        status = put_and_wait_ready(c, "aisle", text)
        assert status.cached is False and status.message == ""
        ok, served = get_one(session, K.policy("aisle"))
        assert ok, served
        assert served == cold_bytes(tmp_path / "cold", "aisle", text)
        assert proc.stop() == 0, proc.log()
        proc = None
    finally:
        if session is not None:
            session.close()
        if proc is not None and proc.popen.poll() is None:
            proc.stop()
        router.stop()
