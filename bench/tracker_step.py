"""CPU cost of the tracker's pose path in one process, without zenoh. One command::

    .venv/bin/python bench/tracker_step.py [--tree DIR] [--passes 3]
                                           [--layout MAP] [--goals 10] [--model paper]

The tracker's handlers (``services.tracker.service.Tracker.on_pose``: decode, route, the core's
``advance``, encode every estimate) are fed the payloads of ``bench/tracker_load.py``'s burst
on the paper layout (100 workers walking the paper scenario at 10 Hz, 36,000 poses), or with
``--layout`` on a Moving AI map as ``bench/tracker_load.py`` makes it (``--goals`` pick
locations, the ``--model`` profile; each worker its own seeded route over the floor, the same
length), the tables built first and not timed. Printed: CPU microseconds per pose (process
time, best of the passes) of the whole path, of decoding alone and of the core alone.
``--tree DIR`` runs another checkout's code (for a ratio, run both one after the other).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose code runs")
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--layout", help="a Moving AI map's name (default: the paper layout)")
    parser.add_argument("--goals", type=int, default=10)
    parser.add_argument("--model", default="paper")
    args = parser.parse_args()
    tree = args.tree.resolve()
    sys.path.insert(0, str(tree / "bench"))
    import tracker_load as tl  # ``tree``'s (it puts ``tree`` first on the path)

    from services.tracker.fetcher import Fetched
    from services.tracker.service import Tracker
    from services.tracker.settings import load_settings
    from shared.core.intent import IntentModel, advance, new_track
    from shared.fast.build import build_policy_fast
    from shared.layout_file import load_layout
    from shared.policy_store import as_stored, policy_key
    from shared.wire import decode_pose

    tmp = Path(tempfile.mkdtemp(prefix="aislesight-step-"))
    path = tl.bench_layout(
        argparse.Namespace(layout=args.layout, goals=args.goals, model=args.model), tmp
    )
    loaded = load_layout(path)
    key = policy_key(loaded.layout, loaded.model)
    tables = as_stored(build_policy_fast(loaded.layout, loaded.model), key, loaded.model)
    model = IntentModel(loaded.layout, tables, loaded.hmm, loaded.tracking)
    rows = tl.paper_rows()
    per, n_workers = int((len(rows) - 1) * 10), 100

    def route(i: int) -> list[tuple[float, float, float]]:
        return rows if args.layout is None else tl.floor_rows(path, len(rows), 1000 + i)

    walks = [tl.walk(route(i), 10.0, per, 1000 + i) for i in range(n_workers)]
    keys = [f"aislesight/workers/b{i}/pose" for i in range(n_workers)]
    flat = [(keys[i], walks[i][t]) for t in range(per) for i in range(n_workers)]
    poses = [decode_pose(p) for _, p in flat]

    class Wants:
        def want(self, layout_id: str) -> None: ...
        def want_active(self, wanted: bool = True) -> None: ...

    def whole() -> None:
        t = Tracker(load_settings(["--instance", "bench"], {}), Wants())
        t.prefill_started()
        t.on_prefill_done()
        t.settled_at = 0.0
        t.follow("L")
        t.on_fetched(Fetched("L", key, model))
        on_pose, clock = t.on_pose, time.perf_counter
        for k, p in flat:
            on_pose(k, True, p, clock())
        assert t.counters["poses_accepted"] == len(flat), dict(t.counters)

    def decoding() -> None:
        for _, p in flat:
            decode_pose(p)

    def core() -> None:
        tracks: dict[str, object] = {}
        for (k, _), p in zip(flat, poses, strict=True):
            track = tracks.get(k) or new_track(model)
            tracks[k] = advance(model, track, p.to_pose()).track  # type: ignore[arg-type]

    best: dict[str, float] = {}
    for _ in range(args.passes):
        for name, fn in (("whole pose path", whole), ("decode", decoding), ("core", core)):
            start = time.process_time()
            fn()
            us = (time.process_time() - start) / len(flat) * 1e6
            best[name] = min(best.get(name, us), us)
    import services.tracker.service as where

    assert Path(where.__file__).resolve().is_relative_to(tree), where.__file__
    where = (
        "paper layout"
        if args.layout is None
        else f"{args.layout}, {args.goals} goals, {args.model}"
    )
    print(f"tree: {tree}; {where}; {len(flat)} poses")
    for name, us in best.items():
        print(f"  {name}: {us:.1f} us/pose (CPU)")


if __name__ == "__main__":
    main()
