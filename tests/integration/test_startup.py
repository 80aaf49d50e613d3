"""Services started before their router wait for it, and stop at once when told to."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.keys import KeySpace
from tests.integration.support import (
    client,
    free_port,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()


@pytest.mark.parametrize("module", ["services.tracker", "services.policy_cache"])
def test_waits_for_the_router_then_serves(tmp_path: Path, module: str) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    extra = ("--cache-dir", str(tmp_path / "cache")) if module.endswith("cache") else ()
    proc = start_service(module, endpoint, tmp_path, "--instance", "early", *extra)
    router = None
    try:
        wait_until("the wait for a router", lambda: "waiting for a router" in proc.log())
        assert proc.popen.poll() is None
        router = start_router(endpoint, tmp_path)
        session = client(endpoint)
        try:
            service = "tracker" if module.endswith("tracker") else "policy-cache"
            wait_until("its token", lambda: tokens(session, K.service(service, "early")))
        finally:
            session.close()
    finally:
        assert proc.stop() == 0, proc.log()
        if router is not None:
            assert router.stop() == 0


def test_a_signal_during_the_wait_stops_it(tmp_path: Path) -> None:
    proc = start_service("services.tracker", f"tcp/127.0.0.1:{free_port()}", tmp_path)
    wait_until("the wait for a router", lambda: "waiting for a router" in proc.log())
    assert proc.stop(timeout_s=10.0) == 0, proc.log()
