"""The tracker floors' table that ``bench/tracker_load.py --report`` writes
(``make bench-services``)."""

import argparse
from pathlib import Path
from typing import Any

from tests.bench import load_bench

tl: Any = load_bench("tracker_load")


def _args(**kw: object) -> argparse.Namespace:
    base = {"layout": None, "goals": 10, "model": "paper", "workers": 1000, "rate_hz": 2.0}
    return argparse.Namespace(**{**base, **kw})


def _table(path: Path) -> dict[str, list[str]]:
    rows = path.read_text().split("|---|---|---|---|---|\n", 1)[1].splitlines()
    return {r[2:].split(" | ")[0]: r.split(" | ")[1:] for r in rows}


def test_each_floor_is_judged_against_its_limit(tmp_path: Path) -> None:
    report = tmp_path / "floors.md"
    got = {"rate": 36_570.0, "p50": 1.9, "p99": 3.5, "echo_p99": 1.8}
    tl.update_report(report, tl.report_rows(_args(), got, "then"))
    table = _table(report)
    assert table["burst throughput, one tracker: paper map, 3 goals, paper model"][:3] == [
        "≥ 35,000 poses/s", "36,570 poses/s", "**yes**",
    ]  # fmt: skip
    p99 = table["pose → estimate p99 at 1,000 workers × 2 Hz: paper map, 3 goals, paper model"]
    assert p99[:3] == ["≤ 2 ms", "3.50 ms (p50 1.90 ms)", "no"]
    assert "echo p99 1.80 ms" in p99[3]
    # another rate: measured, but the floor is not judged there
    tl.update_report(report, tl.report_rows(_args(workers=500), got, "then"))
    other = _table(report)[
        "pose → estimate p99 at 500 workers × 2 Hz: paper map, 3 goals, paper model"
    ]
    assert other[2].startswith("– ")


def test_a_run_replaces_its_own_case_and_keeps_the_others(tmp_path: Path) -> None:
    report = tmp_path / "floors.md"
    slow = {"rate": 18_000.0, "p50": 30.0, "p99": 200.0, "echo_p99": 1.9}
    fast = {"rate": 40_000.0, "p50": 1.0, "p99": 1.5, "echo_p99": 1.0}
    warehouse = _args(layout="warehouse-10-20-10-2-1", model="planning")
    tl.update_report(report, tl.report_rows(_args(), slow, "first"))
    tl.update_report(report, tl.report_rows(warehouse, slow, "second"))
    tl.update_report(report, tl.report_rows(_args(), fast, "third"))
    table = _table(report)
    assert len(table) == 4
    paper = "burst throughput, one tracker: paper map, 3 goals, paper model"
    assert table[paper][1:4] == ["40,000 poses/s", "**yes**", "third |"]
    ours = "burst throughput, one tracker: warehouse-10-20-10-2-1, 10 goals, planning model"
    assert table[ours][1:4] == ["18,000 poses/s", "no", "second |"]
    assert next(iter(table)) == paper  # replaced in place, not moved
    assert report.read_text().startswith(tl.REPORT_HEADER)
