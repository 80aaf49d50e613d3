"""``aislesight replay``: run the engine over a recorded trajectory, one JSON line per step."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, TextIO

from shared.core.intent import Estimate, IntentModel, Track, advance, new_track
from shared.estimate_record import estimate_record
from shared.layout_file import LayoutFileError, load_layout
from shared.policy_store import as_stored, policy_key
from shared.trajectory_file import TrajectoryFileError, has_worker_column, read_trajectory


def add_parser(sub: Any) -> None:
    """Register the sub-command."""
    p = sub.add_parser(
        "replay", help="replay a trajectory CSV and print the desire estimates", description=__doc__
    )
    p.add_argument("--layout", required=True, type=Path, help="layout JSON file")
    p.add_argument(
        "--trajectory", required=True, type=Path, help="CSV with t_s,x_m,y_m,heading_rad[,worker]"
    )
    p.add_argument(
        "--format",
        choices=("jsonl", "table"),
        default="jsonl",
        help="jsonl: one JSON object per step (default); table: for people",
    )
    p.add_argument(
        "--plot",
        type=Path,
        metavar="FILE.png",
        help="draw the desire probabilities and the walked path (PNG; missing directories "
        "are created; written whole or not at all)",
    )
    p.add_argument("--plot-worker", metavar="ID", help="worker to plot (default: the first)")
    p.add_argument(
        "--skip-invalid",
        action="store_true",
        help="report rejected poses on stderr and go on instead of failing",
    )
    p.set_defaults(run=run)


def _table_header(model: IntentModel, with_worker: bool) -> str:
    cols = ["step", "t_s", "state", "action"] + [f"P({n})" for n in model.state_names]
    cols.append("most_likely")
    return ("worker  " if with_worker else "") + "  ".join(f"{c:>10}" for c in cols)


def _table_row(model: IntentModel, est: Estimate, worker: str | None) -> str:
    m = est.motion
    state = f"({m.cell[0]},{m.cell[1]},{m.heading})"
    cells = [str(est.step), f"{m.t_s:.2f}", state, m.action.wire_name]
    cells += [f"{p:.3f}" for p in est.probabilities]
    cells.append(est.most_likely)
    prefix = f"{worker:<8}" if worker is not None else ""
    return prefix + "  ".join(f"{c:>10}" for c in cells)


def _emit(out: TextIO, fmt: str, model: IntentModel, est: Estimate, worker: str | None) -> None:
    if fmt == "jsonl":
        out.write(json.dumps(estimate_record(model, est, worker)) + "\n")
    else:
        out.write(_table_row(model, est, worker) + "\n")


def run(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Execute ``replay``; returns the exit status."""
    out = out or sys.stdout
    try:
        loaded = load_layout(args.layout)
        rows = read_trajectory(args.trajectory)
        with_worker = has_worker_column(args.trajectory)
    except (LayoutFileError, TrajectoryFileError) as exc:
        print(f"aislesight replay: {exc}", file=sys.stderr)
        return 2
    # The tables exactly as the policy cache stores and serves them, so replay and the tracker
    # agree bit for bit.
    from shared.fast.build import build_policy_fast  # numba: imported only when it runs

    key = policy_key(loaded.layout, loaded.model)
    tables = as_stored(build_policy_fast(loaded.layout, loaded.model), key, loaded.model)
    model = IntentModel(loaded.layout, tables, loaded.hmm, loaded.tracking)
    tracks: dict[str, Track] = {}
    history: dict[str, list[Estimate]] = {}
    if args.format == "table":
        out.write(_table_header(model, with_worker) + "\n")
    for row in rows:
        result = advance(model, tracks.get(row.worker) or new_track(model), row.pose)
        if result.rejection is not None:
            message = (
                f"{args.trajectory}:{row.line}: worker {row.worker!r}: {result.rejection.message}"
            )
            if not args.skip_invalid:
                print(f"aislesight replay: {message}", file=sys.stderr)
                return 1
            print(f"aislesight replay: skipped {message}", file=sys.stderr)
            continue
        tracks[row.worker] = result.track
        for est in result.estimates:
            history.setdefault(row.worker, []).append(est)
            _emit(out, args.format, model, est, row.worker if with_worker else None)
    if args.plot is not None:
        from services.cli.output import write_atomically
        from shared.plotting import plot_replay

        worker = args.plot_worker or next(iter(history), None)
        if worker is None or worker not in history:
            print(f"aislesight replay: no steps to plot for worker {worker!r}", file=sys.stderr)
            return 1
        title = f"{loaded.layout.name}: {worker}"
        try:
            args.plot.parent.mkdir(parents=True, exist_ok=True)
            write_atomically(args.plot, lambda tmp: plot_replay(model, history[worker], tmp, title))
        except OSError as exc:
            reason = f"{exc.strerror or exc}" + (f" ({exc.filename})" if exc.filename else "")
            print(
                f"aislesight replay: {args.plot}: cannot write the plot: {reason}", file=sys.stderr
            )
            return 2
    return 0
