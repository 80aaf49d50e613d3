"""Which (eps_r, gamma) reproduce the paper's narrative on examples/paper? One command:

    .venv/bin/python bench/paper_sensitivity.py

Prints, for each pair, how many of the six narrative claims of ``examples/paper/narrative.py``
hold (6/6 = the scenario as the paper tells it) and the build time of the paper map's tables.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from examples.paper.narrative import CLAIMS  # noqa: E402
from shared.core.intent import IntentModel, advance, new_track  # noqa: E402
from shared.core.policy import build_policy  # noqa: E402
from shared.estimate_record import estimate_record  # noqa: E402
from shared.layout_file import load_layout  # noqa: E402
from shared.policy_store import as_stored, policy_key  # noqa: E402
from shared.trajectory_file import read_trajectory  # noqa: E402

EPS_R = (0.1, 0.5, 1.0, 2.0, 2.5, 3.0, 3.5, 4.0)
GAMMA = (0.95, 0.99, 0.995, 0.999, 0.9995)


def claims_held(eps_r: float, gamma: float) -> tuple[int, float]:
    loaded = load_layout(ROOT / "examples/paper/layout.json")
    params = replace(loaded.model, eps_r=eps_r, gamma=gamma)
    start = time.perf_counter()
    tables = build_policy(loaded.layout, params)
    seconds = time.perf_counter() - start
    tables = as_stored(tables, policy_key(loaded.layout, params), params)  # as served
    model = IntentModel(loaded.layout, tables, loaded.hmm, loaded.tracking)
    track, records = new_track(model), []
    for row in read_trajectory(ROOT / "examples/paper/trajectory.csv"):
        track, estimates, _ = advance(model, track, row.pose)
        records += [estimate_record(model, e) for e in estimates]
    return sum(not claim(records) for claim in CLAIMS), seconds


def main() -> None:
    print("claims held (of 6) on the paper scenario; rows eps_r, columns gamma")
    print("eps_r  " + "".join(f"{g:>9}" for g in GAMMA))
    times = []
    for eps_r in EPS_R:
        cells = []
        for gamma in GAMMA:
            held, seconds = claims_held(eps_r, gamma)
            times.append(seconds)
            cells.append(f"{held}/6")
        print(f"{eps_r:<6} " + "".join(f"{c:>9}" for c in cells))
    print(
        f"paper map build: median {sorted(times)[len(times) // 2] * 1000:.1f} ms "
        f"over {len(times)} builds"
    )


if __name__ == "__main__":
    main()
