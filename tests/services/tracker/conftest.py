"""Fixtures of the tracker's unit tests that need a bus."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
import zenoh

from tests.integration.support import free_port


@pytest.fixture
def endpoint() -> Iterator[str]:
    """A zenoh router in this process on a free loopback port; its endpoint."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(conf)
    try:
        yield ep
    finally:
        router.close()  # type: ignore[no-untyped-call]
