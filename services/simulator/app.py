"""``aislesight simulate``: a fleet of simulated workers publishing ``PoseSample``s.

Workers ``{prefix}-1 .. {prefix}-N`` start on distinct random free cells (seeded) and walk from
goal to goal of the layout (to a random free cell where there is no other goal) along a
shortest path of the layout model's moves (:mod:`services.simulator.walk`) at ``--speed-mps``,
stopping 1 to 2 s at each goal. At ``--rate-hz`` each publishes its position with Gaussian
noise (``--noise-m``; a noisy point in a rack is replaced by the true one) and its true
direction of travel, without ``layout_id``, on ``workers/{worker_id}/pose`` of the site's key
space; ``t_s`` is wall-clock time (seconds since the epoch, never going backwards). Each worker
holds its ``workers/{worker_id}/alive`` liveliness token while it walks. It stops on
SIGINT/SIGTERM, after ``--duration-s``, or when ``--parent-pid`` is gone.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import zenoh

from services.flags import add_client_flags, connect_endpoints, key_space, refuse, zenoh_config
from services.process import configure_logging, parent_gone, stop_on_signals
from services.session import open_session
from services.simulator.walk import spawn_walkers
from shared.core.layout import Layout
from shared.keys import KeySpace, check_id
from shared.layout_file import LayoutFileError, load_layout
from shared.wire import PoseSample, encode

log = logging.getLogger("aislesight.simulator")
DEFAULT_LAYOUT = Path(__file__).resolve().parents[2] / "examples" / "paper" / "layout.json"


@dataclass(frozen=True)
class Settings:
    """Everything the simulator needs (each flag's default is its field's)."""

    connect: tuple[str, ...]
    keys: KeySpace
    layout_file: Path
    workers: int = 3
    rate_hz: float = 10.0
    speed_mps: float = 1.0
    noise_m: float = 0.05
    seed: int = 0
    prefix: str = "sim"
    duration_s: float | None = None
    parent_pid: int | None = None
    zenoh_config: Path | None = None
    """A zenoh configuration file (see :func:`services.session.client_config`)."""


def default(name: str) -> Any:
    """The default of a :class:`Settings` field."""
    return {f.name: f.default for f in fields(Settings)}[name]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The simulator's flags (shared by ``python -m services.simulator`` and the CLI)."""
    p.add_argument(
        "--workers", type=int, default=default("workers"), help="number of simulated workers"
    )
    p.add_argument("--layout", type=Path, default=DEFAULT_LAYOUT, help="layout JSON file")
    p.add_argument(
        "--rate-hz", type=float, default=default("rate_hz"), help="poses per second per worker"
    )
    p.add_argument("--speed-mps", type=float, default=default("speed_mps"), help="walking speed")
    p.add_argument(
        "--noise-m", type=float, default=default("noise_m"), help="position noise (std dev)"
    )
    p.add_argument("--seed", type=int, default=default("seed"), help="random seed")
    p.add_argument(
        "--prefix",
        default=default("prefix"),
        help="worker ids are <prefix>-1, <prefix>-2, ...",
    )
    p.add_argument("--duration-s", type=float, help="stop after this long (default: never)")
    add_client_flags(p)
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")


def settings_from_args(args: argparse.Namespace, env: Mapping[str, str]) -> Settings:
    """Settings from parsed flags, falling back to the environment."""
    if args.workers < 1 or not args.rate_hz > 0 or not args.speed_mps > 0 or args.noise_m < 0:
        raise ValueError("need --workers >= 1, --rate-hz > 0, --speed-mps > 0, --noise-m >= 0")
    check_id(f"{args.prefix}-1", "worker id prefix")
    return Settings(
        connect=connect_endpoints(args.zenoh_connect, env),
        keys=key_space(args.site, env),
        layout_file=args.layout,
        workers=args.workers,
        rate_hz=args.rate_hz,
        speed_mps=args.speed_mps,
        noise_m=args.noise_m,
        seed=args.seed,
        prefix=args.prefix,
        duration_s=args.duration_s,
        parent_pid=args.parent_pid,
        zenoh_config=zenoh_config(args.zenoh_config, env),
    )


def simulate(
    session: zenoh.Session,
    settings: Settings,
    layout: Layout,
    stop: threading.Event,
    connectivity: int,
) -> int:
    """Publish until ``stop`` (or the duration); returns the number of poses published.
    Walkers follow paths of the layout model's ``connectivity``."""
    walkers = spawn_walkers(layout, settings.workers, settings.seed, connectivity, settings.prefix)
    period = 1.0 / settings.rate_hz
    sent = 0
    with ExitStack() as declared:
        publishers = {
            w.worker_id: declared.enter_context(
                session.declare_publisher(settings.keys.worker_pose(w.worker_id))
            )
            for w in walkers
        }
        # each simulated worker holds its `alive` token: trackers end its track when it stops
        for w in walkers:
            declared.enter_context(
                session.liveliness().declare_token(settings.keys.worker_alive(w.worker_id))
            )
        start, wall_start = time.monotonic(), time.time()
        tick = start
        while not stop.is_set():
            now_s = wall_start + (time.monotonic() - start)  # wall-clock based, never backwards
            for w in walkers:
                x, y, heading = w.advance(layout, period, settings.speed_mps, settings.noise_m)
                sample = PoseSample(t_s=now_s, x_m=x, y_m=y, heading_rad=heading, layout_id=None)
                publishers[w.worker_id].put(encode(sample), encoding="application/json")
                sent += 1
            if settings.duration_s is not None and time.monotonic() - start >= settings.duration_s:
                break
            if parent_gone(settings.parent_pid):
                break
            tick += period
            stop.wait(max(0.0, tick - time.monotonic()))  # pacing, not synchronisation
    return sent


def run(settings: Settings) -> int:
    """Open the session, simulate, close; SIGINT/SIGTERM stop it."""
    try:
        loaded = load_layout(settings.layout_file)
    except LayoutFileError as exc:
        print(f"aislesight simulate: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    session = open_session(settings.connect, stop, config_file=settings.zenoh_config)
    if session is None:
        return 0
    try:
        sent = simulate(session, settings, loaded.layout, stop, loaded.model.connectivity)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    log.info("published %d poses", sent)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Composition root of ``python -m services.simulator``."""
    p = argparse.ArgumentParser(prog="python -m services.simulator", description=__doc__)
    add_arguments(p)
    args = p.parse_args(argv)
    configure_logging()
    try:
        settings = settings_from_args(args, os.environ)
    except ValueError as exc:
        refuse(p, exc)
    return run(settings)
