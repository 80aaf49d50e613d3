"""A short run of ``bench/soak.py``: the whole stack (router, policy cache, two trackers, the
gateway with 20 SSE clients) under 50 workers × 5 Hz for 20 s loses nothing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.integration.support import ROOT, child_env


def test_a_short_soak_loses_no_pose_and_no_estimate(tmp_path: Path) -> None:
    plot = tmp_path / "soak.png"
    cmd = [sys.executable, str(ROOT / "bench" / "soak.py"), "--minutes", str(20 / 60),
           "--workers", "50", "--rate-hz", "5", "--plot", str(plot),
           "--logs", str(tmp_path)]  # fmt: skip
    done = subprocess.run(
        cmd, cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    print(json.dumps(result))
    assert result["offered"] == 50 * 5 * 20
    assert result["handled"] == result["offered"]
    assert result["lost"] == 0 and result["seq_gaps"] == 0
    assert result["duplicates"] == 0 and result["rejected"] == 0
    assert result["estimates"] == result["published"] > 0
    assert result["sse_clients"] == 20 and result["sse_dropped"] == 0
    assert result["sse_intents_min"] == result["estimates"]  # every client saw every estimate
    assert set(result["rss_growth_mb"]) >= {"router", "policy-cache", "tracker-1", "tracker-2",
                                            "gateway"}  # fmt: skip
    assert plot.stat().st_size > 0
