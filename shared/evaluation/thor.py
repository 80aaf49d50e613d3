"""THÖR experiment 1: walking segments, their labels and the lab layout.

``exp1/exp-1-run-2.csv`` has no header; columns ``t_s, person_id, x_m, y_m, speed_mps,
motion_angle_rad`` at 2.5 Hz. Each ``person_id`` is one segment. **Label:** the true goal is
the goal nearest (Euclidean, goal coordinates of ``goals.csv``) to the segment's last point,
if it is within ``max_goal_distance_m`` (3.5 m); other segments are dropped and counted.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from shared.core.motion import Pose
from shared.evaluation.harness import Walk
from shared.importers import ImportedLayout, import_layout
from shared.importers.goals import read_goals_csv

RUN_FILE = Path("exp1") / "exp-1-run-2.csv"
MAP_FILE = Path("exp1") / "map.yaml"
GOALS_FILE = Path("exp1") / "goals.csv"
MAX_GOAL_DISTANCE_M = 3.5
HEADINGS = ("motion", "given")


class ThorDataError(ValueError):
    """The THÖR files are missing or malformed; the message names the file."""


@dataclass(frozen=True)
class ThorRow:
    """One row of the recording (metres, seconds, radians)."""

    t_s: float
    person: str
    x_m: float
    y_m: float
    speed_mps: float
    motion_angle_rad: float


@dataclass(frozen=True)
class ThorSegments:
    """Labelled segments.

    Attributes:
        walks: The kept segments, in the recording's order of first appearance.
        n_segments: Segments in the recording.
        dropped: Ids of segments with no goal within the distance limit.
    """

    walks: tuple[Walk, ...]
    n_segments: int
    dropped: tuple[str, ...]


def thor_available(thor_dir: Path) -> str | None:
    """``None`` when every file is present, else the reason why not."""
    for rel in (RUN_FILE, MAP_FILE, GOALS_FILE):
        if not (thor_dir / rel).is_file():
            return f"THÖR file {thor_dir / rel} not found"
    return None


def read_rows(path: Path) -> list[ThorRow]:
    """Read the header-less recording."""
    rows: list[ThorRow] = []
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            for line_no, rec in enumerate(csv.reader(handle), start=1):
                if not rec:
                    continue
                if len(rec) < 6:
                    raise ThorDataError(f"{path}:{line_no}: expected 6 columns, got {len(rec)}")
                t, pid, x, y, speed, angle = rec[:6]
                rows.append(
                    ThorRow(float(t), pid.strip(), float(x), float(y), float(speed), float(angle))
                )
    except OSError as exc:
        raise ThorDataError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ThorDataError(f"{path}: {exc}") from None
    return rows


def _pose(row: ThorRow, heading: str) -> Pose:
    if heading == "given" and row.speed_mps > 0.0:
        return Pose(row.t_s, row.x_m, row.y_m, row.motion_angle_rad)
    return Pose(row.t_s, row.x_m, row.y_m, None)


def label_segments(
    rows: list[ThorRow],
    goals: list[tuple[str, float, float]],
    goal_ids: tuple[str, ...],
    heading: str = "motion",
    max_goal_distance_m: float = MAX_GOAL_DISTANCE_M,
) -> ThorSegments:
    """Split rows into segments by person id and label each with its true goal.

    Args:
        rows: The recording.
        goals: ``(id, x_m, y_m)`` of every goal (unsnapped).
        goal_ids: Goal ids in the layout's hypothesis order.
        heading: ``"motion"``: headings left to the engine (taken from the displacement);
            ``"given"``: ``motion_angle_rad`` where ``speed_mps > 0``, else none.
        max_goal_distance_m: Largest distance from the last point to its goal.
    """
    if heading not in HEADINGS:
        raise ValueError(f"heading must be one of {HEADINGS}, got {heading!r}")
    by_person: dict[str, list[ThorRow]] = {}
    for row in rows:
        by_person.setdefault(row.person, []).append(row)
    walks: list[Walk] = []
    dropped: list[str] = []
    for person, seg in by_person.items():
        seg = sorted(seg, key=lambda r: r.t_s)
        last = seg[-1]
        dists = [(math.hypot(last.x_m - gx, last.y_m - gy), gid) for gid, gx, gy in goals]
        d, gid = min(dists)
        if d > max_goal_distance_m:
            dropped.append(person)
            continue
        poses = tuple(_pose(r, heading) for r in seg)
        walks.append(Walk(f"thor-{person}", "thor", poses, goal_ids.index(gid)))
    return ThorSegments(tuple(walks), len(by_person), tuple(dropped))


def load_thor_layout(thor_dir: Path, cell_size_m: float = 0.5) -> ImportedLayout:
    """The lab map at ``cell_size_m`` with the five goals (snapped to free cells)."""
    return import_layout(
        thor_dir / MAP_FILE, goals=thor_dir / GOALS_FILE, cell_size_m=cell_size_m, name="thor-exp1"
    )


def load_thor(
    thor_dir: Path, cell_size_m: float = 0.5, heading: str = "motion"
) -> tuple[ImportedLayout, ThorSegments]:
    """Layout and labelled segments of THÖR experiment 1 run 2."""
    imported = load_thor_layout(thor_dir, cell_size_m)
    goals = [(g.id, g.x_m, g.y_m) for g in read_goals_csv(thor_dir / GOALS_FILE)]
    rows = read_rows(thor_dir / RUN_FILE)
    segments = label_segments(rows, goals, imported.layout.goal_ids, heading)
    return imported, segments
