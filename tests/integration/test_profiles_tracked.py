"""Every model profile is tracked exactly as ``aislesight replay`` computes it: the paper
walk on the paper map with each profile, through a real router, policy cache, tracker and
gateway (the planning mode's resumable state is the same wire ``track``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.gateway.support import stack
from tests.integration.support import (
    LAYOUT,
    ROWS,
    TRAJECTORY,
    publish_rows,
    replay_fields_equal,
    replay_records,
    wait_until,
)


@pytest.mark.parametrize("profile", ["planning", "open-floor"])
def test_a_profile_is_tracked_as_replay_computes_it(tmp_path: Path, profile: str) -> None:
    doc = json.loads(LAYOUT.read_text())
    doc["name"] = f"paper-{profile}"
    doc["model"] = {"profile": profile}
    layout = tmp_path / "layout.json"
    layout.write_text(json.dumps(doc))
    expected = replay_records(layout, TRAJECTORY)
    with stack(tmp_path / "stack", "--history", "200", layout=layout) as s:
        publish_rows(s.session, ["p1"], range(len(ROWS)), pause_s=0.005)

        def done() -> bool:
            r = s.http.get("/api/v1/workers/p1")
            return r.status_code == 200 and r.json()["seq"] == len(expected)

        wait_until("the walk's last estimate", done)
        got = s.http.get("/api/v1/workers/p1/history", params={"limit": 200}).json()
        replay_fields_equal(got["estimates"], expected)
