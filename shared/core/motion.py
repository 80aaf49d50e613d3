"""From pose samples to discrete actions.

A pose ``(t_s, x_m, y_m, heading_rad)`` maps to a cell through the layout's cell size and origin
and to the nearest of the 8 headings. Rules (documented in ``docs/model.md``):

* **Hysteresis.** The cell changes only once the pose is more than ``cell_hysteresis`` of a
  cell beyond the current cell's edge; the heading index changes only once the heading is more
  than ``22.5 deg + heading_hysteresis_deg`` from the current index. Noise at a boundary
  therefore never flaps.
* **Decomposition.** A change of discrete state becomes the turns first (shortest direction; a
  half turn goes counter-clockwise), then the moves of the shortest 4-connected walk through free
  cells (ties broken by the order ``up, down, left, right``). With connectivity 8 (the
  extension) the walk is 8-connected, diagonal moves after the four others in the tie order
  and never cutting a rack's corner.
* **Stay.** No change for ``stay_after_s`` becomes one ``stay``; a longer gap becomes one
  ``stay`` per whole interval, at most ``max_stays_per_gap``.
* **Rejection.** Non-finite values, time not increasing, a pose off the map or inside a rack,
  or a jump faster than ``max_speed_mps`` (plus one cell) is rejected with a reason; the state
  is left exactly as it was.
* **Heading from motion.** A missing heading is taken from the direction of the displacement
  since the last reference point once it exceeds ``min_motion_m``; until a heading is known the
  worker's state is not established and no action is emitted.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from shared.core.actions import Action, move_delta_map, move_deltas
from shared.core.layout import N_HEADINGS, Layout, PerLayout
from shared.core.params import TrackingParams

SECTOR = math.pi / 4.0
_new_object = object.__new__


@dataclass(frozen=True)
class Pose:
    """One pose sample in the layout's metric frame.

    Attributes:
        t_s: Time, seconds.
        x_m: Position east, metres.
        y_m: Position north, metres.
        heading_rad: Heading, radians, 0 = +x, counter-clockwise; ``None`` = unknown.
    """

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float | None = None


def make_pose(t_s: float, x_m: float, y_m: float, heading_rad: float | None = None) -> Pose:
    """``Pose(t_s, x_m, y_m, heading_rad)``, made without the frozen dataclass's
    ``object.__setattr__`` per field (the tracker makes one for every pose it receives).

    >>> make_pose(1.0, 2.0, 3.0) == Pose(1.0, 2.0, 3.0)
    True
    """
    pose: Pose = _new_object(Pose)
    d = pose.__dict__
    d["t_s"], d["x_m"], d["y_m"], d["heading_rad"] = t_s, x_m, y_m, heading_rad
    return pose


@dataclass(frozen=True)
class Rejection:
    """Why one pose was not used.

    Attributes:
        code: Machine-readable reason (``off_map``, ``in_rack``, ``jump``, ...).
        message: Human-readable explanation with the numbers.
    """

    code: str
    message: str


@dataclass(frozen=True)
class Step:
    """One discrete action recognised from the poses.

    Attributes:
        t_s: Time the worker was first seen in the state the action was taken from.
        detected_t_s: Time of the pose sample that revealed the action.
        cell: ``(x, y)`` before the action; ``heading``: index before the action.
        next_cell: ``(x, y)`` after; ``next_heading``: index after.
        action: The action.
    """

    t_s: float
    detected_t_s: float
    cell: tuple[int, int]
    heading: int
    next_cell: tuple[int, int]
    next_heading: int
    action: Action


@dataclass(frozen=True)
class MotionState:
    """A worker's discrete motion state (all ``None`` before the first accepted pose).

    Attributes:
        cell: Current cell ``(x, y)``.
        heading: Current heading index, ``None`` until a heading is known.
        since_t_s: Time the current discrete state was established.
        last_t_s, last_x_m, last_y_m: The last accepted pose.
        ref_x_m, ref_y_m: Reference point for heading from motion.
    """

    cell: tuple[int, int] | None = None
    heading: int | None = None
    since_t_s: float = 0.0
    last_t_s: float | None = None
    last_x_m: float = 0.0
    last_y_m: float = 0.0
    ref_x_m: float = 0.0
    ref_y_m: float = 0.0


def pose_cell(layout: Layout, x_m: float, y_m: float) -> tuple[int, int]:
    """The cell containing a metric point (may be off the map)."""
    cs = layout.cell_size_m
    return (
        math.floor((x_m - layout.origin_m[0]) / cs),
        math.floor((y_m - layout.origin_m[1]) / cs),
    )


def nearest_heading(heading_rad: float) -> int:
    """Index ``k`` of the nearest of the 8 headings (ties round half to even)."""
    return round(heading_rad / SECTOR) % N_HEADINGS


@PerLayout
def free_rows(layout: Layout) -> tuple[tuple[bool, ...], ...]:
    """``free[y][x]`` as nested tuples of Python bools (one look-up per pose, no numpy)."""
    return tuple(tuple(bool(v) for v in row) for row in layout.free)


@dataclass(frozen=True, eq=False)
class MotionRules:
    """The pose-to-action rules of one layout, tracking parameters and connectivity, with
    what every pose reads precomputed as plain Python numbers (one per
    :class:`~shared.core.intent.IntentModel`; :func:`motion_rules`).

    Attributes:
        layout: The layout.
        params: The tracking parameters.
        connectivity: 4 or 8 (the walk between two cells).
        free: ``free[y][x]`` of the layout (:func:`free_rows`).
        width, height: Map size, cells.
        margin: ``cell_hysteresis * cell_size_m``, metres.
        turn_beyond_rad: ``22.5 deg + heading_hysteresis_deg`` in radians: how far from the
            current heading index a heading must be to change it.
    """

    layout: Layout
    params: TrackingParams
    connectivity: int
    free: tuple[tuple[bool, ...], ...]
    width: int
    height: int
    margin: float
    turn_beyond_rad: float


def motion_rules(layout: Layout, p: TrackingParams, connectivity: int) -> MotionRules:
    """The :class:`MotionRules` of ``layout`` under ``p`` and ``connectivity``."""
    return MotionRules(
        layout,
        p,
        connectivity,
        free_rows(layout),
        layout.width,
        layout.height,
        p.cell_hysteresis * layout.cell_size_m,
        SECTOR / 2 + math.radians(p.heading_hysteresis_deg),
    )


def _rejection(rules: MotionRules, st: MotionState, pose: Pose) -> Rejection:
    """Why ``pose`` is rejected (called once a check has failed: the messages are built here
    only)."""
    layout, p = rules.layout, rules.params
    isfinite = math.isfinite
    if not (isfinite(pose.t_s) and isfinite(pose.x_m) and isfinite(pose.y_m)) or (
        pose.heading_rad is not None and not isfinite(pose.heading_rad)
    ):
        return Rejection("invalid_value", f"non-finite value in pose {pose}")
    cx, cy = pose_cell(layout, pose.x_m, pose.y_m)
    if not (0 <= cx < rules.width and 0 <= cy < rules.height):
        return Rejection(
            "off_map",
            f"pose ({pose.x_m:.3f}, {pose.y_m:.3f}) m is off the map (cell ({cx}, {cy}) outside "
            f"{rules.width}x{rules.height})",
        )
    if not rules.free[cy][cx]:
        return Rejection(
            "in_rack",
            f"pose ({pose.x_m:.3f}, {pose.y_m:.3f}) m is inside a rack "
            f"(cell ({cx}, {cy}) is blocked)",
        )
    assert st.last_t_s is not None
    dt = pose.t_s - st.last_t_s
    if dt <= 0.0:
        return Rejection(
            "time_not_increasing",
            f"t_s {pose.t_s} is not after the previous sample's {st.last_t_s}",
        )
    dist = math.hypot(pose.x_m - st.last_x_m, pose.y_m - st.last_y_m)
    limit = p.max_speed_mps * dt + layout.cell_size_m
    return Rejection(
        "jump",
        f"moved {dist:.2f} m in {dt:.3f} s (limit {limit:.2f} m at {p.max_speed_mps} m/s)",
    )


def _hysteresis_cell(
    rules: MotionRules, current: tuple[int, int], raw: tuple[int, int], x_m: float, y_m: float
) -> tuple[int, int]:
    """The cell of a pose at ``(x_m, y_m)`` (in cell ``raw``) seen from cell ``current``."""
    if raw == current:
        return current
    layout = rules.layout
    cs, margin = layout.cell_size_m, rules.margin
    x0 = layout.origin_m[0] + current[0] * cs - margin
    y0 = layout.origin_m[1] + current[1] * cs - margin
    inside = x0 <= x_m <= x0 + cs + 2 * margin and y0 <= y_m <= y0 + cs + 2 * margin
    return current if inside else raw


def _hysteresis_heading(rules: MotionRules, current: int | None, heading_rad: float) -> int:
    k = round(heading_rad / SECTOR) % N_HEADINGS
    if current is None or k == current:
        return k
    d = abs((heading_rad - current * SECTOR + math.pi) % (2 * math.pi) - math.pi)
    return k if d > rules.turn_beyond_rad else current


def turn_actions(k0: int, k1: int) -> list[Action]:
    """Shortest turn sequence from heading ``k0`` to ``k1`` (a half turn goes ccw)."""
    ccw = (k1 - k0) % N_HEADINGS
    if ccw == 0:
        return []
    if ccw <= 4:
        return [Action.TURN_CCW] * ccw
    return [Action.TURN_CW] * (N_HEADINGS - ccw)


def _can_move(layout: Layout, cell: tuple[int, int], dx: int, dy: int) -> bool:
    """The move from ``cell`` by ``(dx, dy)`` ends on a free cell; a diagonal move also needs
    both cells it passes between free (no corner cutting)."""
    x, y = cell
    if not layout.is_free(x + dx, y + dy):
        return False
    return dx == 0 or dy == 0 or (layout.is_free(x + dx, y) and layout.is_free(x, y + dy))


def walk_actions(
    layout: Layout, a: tuple[int, int], b: tuple[int, int], max_len: int, connectivity: int
) -> list[Action] | None:
    """Shortest walk through free cells from ``a`` to ``b`` as move actions.

    Breadth-first with neighbours in the order ``up, down, left, right`` (then ``up_right,
    up_left, down_right, down_left`` with connectivity 8), so the walk is deterministic;
    ``None`` when no walk of at most ``max_len`` moves exists.
    """
    if a == b:
        return []
    moves = move_deltas(connectivity)
    if max_len < 1:
        return None
    for action, (dx, dy) in moves:
        if (a[0] + dx, a[1] + dy) == b and _can_move(layout, a, dx, dy):
            return [action]  # the common case: one step to a neighbour
    parent: dict[tuple[int, int], tuple[tuple[int, int], Action]] = {}
    frontier = deque([(a, 0)])
    seen = {a}
    while frontier:
        cell, depth = frontier.popleft()
        if depth >= max_len:
            continue
        for action, (dx, dy) in moves:
            nxt = (cell[0] + dx, cell[1] + dy)
            if nxt in seen or not _can_move(layout, cell, dx, dy):
                continue
            seen.add(nxt)
            parent[nxt] = (cell, action)
            if nxt == b:
                out: list[Action] = []
                while nxt != a:
                    nxt, act = parent[nxt]
                    out.append(act)
                return out[::-1]
            frontier.append((nxt, depth + 1))
    return None


def _steps_for_change(
    layout: Layout,
    st: MotionState,
    cell: tuple[int, int],
    k: int,
    t_s: float,
    max_len: int,
    connectivity: int,
) -> list[Step] | None:
    assert st.cell is not None and st.heading is not None
    moves = walk_actions(layout, st.cell, cell, max_len, connectivity)
    if moves is None:
        return None
    deltas = move_delta_map(connectivity)
    steps: list[Step] = []
    cur_cell, cur_k = st.cell, st.heading
    for action in turn_actions(st.heading, k) + moves:
        nxt_cell, nxt_k = cur_cell, cur_k
        delta = deltas.get(action)
        if delta is not None:
            nxt_cell = (cur_cell[0] + delta[0], cur_cell[1] + delta[1])
        else:
            nxt_k = (cur_k + (1 if action is Action.TURN_CCW else -1)) % N_HEADINGS
        started = st.since_t_s if not steps else t_s
        steps.append(Step(started, t_s, cur_cell, cur_k, nxt_cell, nxt_k, action))
        cur_cell, cur_k = nxt_cell, nxt_k
    return steps


def _stay_steps(p: TrackingParams, st: MotionState, t_s: float) -> tuple[list[Step], float]:
    assert st.cell is not None and st.heading is not None
    n = math.floor((t_s - st.since_t_s) / p.stay_after_s + 1e-9)
    if n <= 0:
        return [], st.since_t_s
    n_emit = min(n, p.max_stays_per_gap)
    steps = [
        Step(
            st.since_t_s + i * p.stay_after_s,
            t_s,
            st.cell,
            st.heading,
            st.cell,
            st.heading,
            Action.STAY,
        )
        for i in range(n_emit)
    ]
    since = st.since_t_s + n * p.stay_after_s if n == n_emit else t_s
    return steps, since


class Ingested(NamedTuple):
    """What one pose sample did to a motion state (:func:`ingest_pose`); unpacks as
    ``(state, steps, rejection)``.

    Attributes:
        state: The motion state after the pose.
        steps: The actions the pose revealed, in order.
        rejection: Why the pose was rejected, or ``None``.
    """

    state: MotionState
    steps: list[Step]
    rejection: Rejection | None


def ingest_pose(
    layout: Layout, p: TrackingParams, st: MotionState, pose: Pose, connectivity: int
) -> Ingested:
    """Advance a worker's motion state by one pose sample (:func:`ingest` on the rules of
    ``layout``, ``p`` and ``connectivity``).

    Args:
        connectivity: Moves the walk between two cells is made of: the model's
            ``ModelParams.connectivity``, 4 (the paper) or 8 (also diagonal moves).

    Returns:
        The new state and the recognised actions; on rejection the state is ``st`` unchanged
        and there are no steps.
    """
    return ingest(motion_rules(layout, p, connectivity), st, pose)


def _motion_state(
    cell: tuple[int, int] | None,
    heading: int | None,
    since_t_s: float,
    last_t_s: float,
    last_x_m: float,
    last_y_m: float,
    ref_x_m: float,
    ref_y_m: float,
) -> MotionState:
    """``MotionState(...)`` of these fields, made without the frozen dataclass's
    ``object.__setattr__`` per field (a third of the cost: one is made for every pose)."""
    st: MotionState = _new_object(MotionState)
    d = st.__dict__
    d["cell"], d["heading"], d["since_t_s"], d["last_t_s"] = cell, heading, since_t_s, last_t_s
    d["last_x_m"], d["last_y_m"], d["ref_x_m"], d["ref_y_m"] = last_x_m, last_y_m, ref_x_m, ref_y_m
    return st


def ingest(rules: MotionRules, st: MotionState, pose: Pose) -> Ingested:
    """Advance a worker's motion state by one pose sample, under ``rules``.

    Returns:
        The new state and the recognised actions; on rejection the state is ``st`` unchanged
        and there are no steps.
    """
    t, x, y, heading = pose.t_s, pose.x_m, pose.y_m, pose.heading_rad
    layout, p = rules.layout, rules.params
    cs, (ox, oy) = layout.cell_size_m, layout.origin_m
    isfinite, last = math.isfinite, st.last_t_s
    # the checks of the rules, in order; the reason is worked out by ``_rejection``
    if not (isfinite(t) and isfinite(x) and isfinite(y)) or (
        heading is not None and not isfinite(heading)
    ):
        return Ingested(st, [], _rejection(rules, st, pose))
    cx, cy = math.floor((x - ox) / cs), math.floor((y - oy) / cs)
    if not (0 <= cx < rules.width and 0 <= cy < rules.height and rules.free[cy][cx]):
        return Ingested(st, [], _rejection(rules, st, pose))
    if last is not None:
        dt = t - last
        if dt <= 0.0 or math.hypot(x - st.last_x_m, y - st.last_y_m) > p.max_speed_mps * dt + cs:
            return Ingested(st, [], _rejection(rules, st, pose))
        ref_x, ref_y = st.ref_x_m, st.ref_y_m
    else:
        ref_x, ref_y = x, y
    if heading is None:
        if math.hypot(x - ref_x, y - ref_y) >= p.min_motion_m:
            heading = math.atan2(y - ref_y, x - ref_x)
            ref_x, ref_y = x, y
    else:
        ref_x, ref_y = x, y
    cell, k0 = st.cell, st.heading
    if cell is None or k0 is None:
        cell = (cx, cy) if cell is None else _hysteresis_cell(rules, cell, (cx, cy), x, y)
        k = None if heading is None else nearest_heading(heading)
        return Ingested(_motion_state(cell, k, t, t, x, y, ref_x, ref_y), [], None)
    if cx != cell[0] or cy != cell[1]:
        cell = _hysteresis_cell(rules, cell, (cx, cy), x, y)
    k = k0 if heading is None else _hysteresis_heading(rules, k0, heading)
    if k == k0 and cell == st.cell:
        since = st.since_t_s
        if math.floor((t - since) / p.stay_after_s + 1e-9) <= 0:  # most poses: nothing new
            return Ingested(_motion_state(cell, k, since, t, x, y, ref_x, ref_y), [], None)
        steps, since = _stay_steps(p, st, t)
        return Ingested(_motion_state(cell, k, since, t, x, y, ref_x, ref_y), steps, None)
    assert last is not None
    dt = t - last
    reach_m = p.max_speed_mps * dt + cs
    max_len = 2 * math.ceil(reach_m / cs) + 2
    steps_or_none = _steps_for_change(layout, st, cell, k, t, max_len, rules.connectivity)
    if steps_or_none is None:
        return Ingested(
            st,
            [],
            Rejection(
                "unreachable_step",
                f"no walk of at most {max_len} moves (2*ceil((max_speed_mps*dt + cell_size_m)"
                f"/cell_size_m) + 2, dt = {dt:.3f} s) from cell {st.cell} to {cell} "
                "through free cells",
            ),
        )
    return Ingested(_motion_state(cell, k, t, t, x, y, ref_x, ref_y), steps_or_none, None)
