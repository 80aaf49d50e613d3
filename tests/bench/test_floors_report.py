"""The offline floors' table that ``bench/policy_build.py --report`` writes (``make bench``)."""

import json
from typing import Any

from tests.bench import load_bench

pb: Any = load_bench("policy_build")


def test_each_floor_reads_its_own_figure_and_says_whether_it_is_met() -> None:
    small, large = pb.WAREHOUSES[0], pb.WAREHOUSES[3]
    rows = [
        {"map": small, "goals": 10, "connectivity": 4, "cold_s": 1.5, "incremental_s": 0.9},
        {"map": small, "goals": 10, "connectivity": 8, "cold_s": 0.1, "incremental_s": 0.1},
        {"map": large, "goals": 50, "connectivity": 4, "cold_s": 197.6,
         "peak_mb": 1777.0, "bytes": 96_951_146},
    ]  # fmt: skip
    text = pb.floors_report(rows, {"cache-hit": 0.25}, "A note.")
    table = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in text.splitlines()[6:]}
    assert len(table) == len(pb.FLOORS)
    assert table["warehouse-10-20-10-2-1, 10 goals, cold"][2:] == ["1.50 s", "**yes** |"]
    assert table["same, one rack block moved (incremental)"][2:] == ["0.90 s", "no |"]  # 4-conn.
    assert table["same, cache hit through `aislesight policy build`"][2:] == ["0.25 s", "**yes** |"]
    put = table["same, put changed layout → the tracker's first estimate"]
    assert put[2:] == ["not measured in this run", "– |"]
    assert table["same, 50 goals, cold"][2:] == ["197.60 s", "no |"]
    assert table["same, 50 goals, peak memory"][2:] == ["1,777 MB", "**yes** |"]
    stored = table["stored tables, largest map, 50 goals"]
    assert stored[2:] == ["97.0 MB (96,951,146 bytes)", "**yes** |"]
    assert "A note." in text


def test_the_end_to_end_figure_is_the_median_of_the_incremental_runs() -> None:
    out = "\n".join(
        [
            "warehouse-10-20-10-2-1, 10 goals, 80000 states; 8 tiles changed",
            json.dumps({"cold_rebuilds": False, "put_to_estimate_s": 1.3}),
            json.dumps({"cold_rebuilds": True, "put_to_estimate_s": 3.0}),
            json.dumps({"cold_rebuilds": False, "put_to_estimate_s": 1.1}),
            json.dumps({"cold_rebuilds": False, "put_to_estimate_s": 1.2}),
            "put -> first estimate on the new layout, median of 3: ...",
        ]
    )
    assert pb.rebuild_medians(out) == {"put-to-estimate": 1.2}
    assert pb.rebuild_medians("no runs\n") == {}
