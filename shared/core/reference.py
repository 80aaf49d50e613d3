"""Straightforward reference implementation of the paper's equations (small, obvious, slow).

This module is the oracle the optimised code is tested against, on small maps only. It uses
plain Python loops, dictionaries and exact rational geometry, and shares no code with the fast
path beyond the input records.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from fractions import Fraction

from shared.core.layout import Layout
from shared.core.params import HmmParams, ModelParams

Cell = tuple[int, int]
State = tuple[int, int, int]
ACTIONS = ("up", "down", "left", "right", "turn_cw", "turn_ccw", "stay")
DIAGONALS = ("up_right", "up_left", "down_right", "down_left")
DELTA = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}
DIAGONAL_DELTA = {
    "up_right": (1, 1),
    "up_left": (-1, 1),
    "down_right": (1, -1),
    "down_left": (-1, -1),
}


def actions(connectivity: int = 4) -> tuple[str, ...]:
    """Action names in table order: the paper's seven, then the diagonals (connectivity 8)."""
    return ACTIONS if connectivity == 4 else ACTIONS + DIAGONALS


def deltas(connectivity: int = 4) -> dict[str, Cell]:
    """``name -> (dx, dy)`` of every move."""
    return DELTA if connectivity == 4 else {**DELTA, **DIAGONAL_DELTA}


def can_move(layout: Layout, c: Cell, d: Cell) -> bool:
    """A move by ``d`` from ``c`` ends on a free cell and cuts no corner."""
    n = (c[0] + d[0], c[1] + d[1])
    if not layout.is_free(*n):
        return False
    return d[0] == 0 or d[1] == 0 or (layout.is_free(n[0], c[1]) and layout.is_free(c[0], n[1]))


def slip(eps: float, connectivity: int = 4) -> dict[str, dict[str, float]]:
    """The paper's eq. (4) as a nested mapping ``T[intended][realised]``; with connectivity 8 a
    diagonal move slips to each of its two 4-connected parts."""
    lateral = {
        "up": ("left", "right"),
        "down": ("left", "right"),
        "left": ("up", "down"),
        "right": ("up", "down"),
    }
    t: dict[str, dict[str, float]] = {}
    for a in ("up", "down", "left", "right"):
        t[a] = {a: 1 - 2 * eps, lateral[a][0]: eps, lateral[a][1]: eps}
    t["turn_cw"] = {"turn_cw": 1 - eps, "stay": eps}
    t["turn_ccw"] = {"turn_ccw": 1 - eps, "stay": eps}
    t["stay"] = {"stay": 1.0}
    if connectivity == 8:
        for name in DIAGONALS:
            vert, horiz = name.split("_")
            t[name] = {name: 1 - 2 * eps, vert: eps, horiz: eps}
    return t


def free_cells(layout: Layout) -> list[Cell]:
    """All free cells, any order."""
    return [(x, y) for y in range(layout.height) for x in range(layout.width) if layout.free[y, x]]


def _segment_hits_open_square(p: Cell, q: Cell, b: Cell) -> bool:
    """Exact: does the open segment from centre p to centre q meet the open interior of b?"""
    t0, t1 = Fraction(0), Fraction(1)
    for axis in (0, 1):
        start, d = Fraction(p[axis]), Fraction(q[axis] - p[axis])
        lo, hi = Fraction(2 * b[axis] - 1, 2), Fraction(2 * b[axis] + 1, 2)
        if d == 0:
            if not lo < start < hi:
                return False
            continue
        ta, tb = (lo - start) / d, (hi - start) / d
        if ta > tb:
            ta, tb = tb, ta
        t0, t1 = max(t0, ta), min(t1, tb)
    return t0 < t1


def line_of_sight(layout: Layout, p: Cell, q: Cell) -> bool:
    """Visibility of q's centre from p's centre by brute force over every blocked tile."""
    if p == q:
        return True
    xs = range(min(p[0], q[0]), max(p[0], q[0]) + 1)
    ys = range(min(p[1], q[1]), max(p[1], q[1]) + 1)
    for y in ys:
        for x in xs:
            if not layout.free[y, x] and _segment_hits_open_square(p, q, (x, y)):
                return False
    # Lattice corners crossed by the segment: blocked when both side tiles are blocked.
    dx, dy = q[0] - p[0], q[1] - p[1]
    steps = math.gcd(abs(dx), abs(dy)) * 2
    for i in range(1, steps):
        t = Fraction(i, steps)
        cx, cy = p[0] + t * dx, p[1] + t * dy
        if cx.denominator == 2 and cy.denominator == 2:
            around = [(math.floor(cx) + ox, math.floor(cy) + oy) for ox in (0, 1) for oy in (0, 1)]
            side = [c for c in around if not _segment_hits_closed_square_centre_line(p, q, c)]
            if len(side) == 2 and all(not layout.free[c[1], c[0]] for c in side):
                return False
    return True


def _segment_hits_closed_square_centre_line(p: Cell, q: Cell, c: Cell) -> bool:
    """Is cell c one the segment passes through (interior) near a corner, i.e. on the path?"""
    return c in (p, q) or _segment_hits_open_square(p, q, c)


def visible(layout: Layout, params: ModelParams, state: State) -> set[Cell]:
    """The free tiles visible from ``state``."""
    x, y, k = state
    theta = k * math.pi / 4
    out: set[Cell] = set()
    for c in free_cells(layout):
        if c == (x, y):
            continue
        bearing = math.atan2(c[1] - y, c[0] - x)
        diff = abs((bearing - theta + math.pi) % (2 * math.pi) - math.pi)
        if diff > params.fov_rad / 2 + 1e-9:
            continue
        reach = math.inf if params.vision_range_m is None else params.vision_range_m
        if math.dist(c, (x, y)) > reach / layout.cell_size_m + 1e-9:
            continue
        if line_of_sight(layout, (x, y), c):
            out.add(c)
    return out


def distances(layout: Layout, goal: Cell) -> dict[Cell, int]:
    """Breadth-first distances to ``goal`` over free 4-neighbours."""
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        c = queue.popleft()
        for dx, dy in DELTA.values():
            n = (c[0] + dx, c[1] + dy)
            if layout.is_free(*n) and n not in dist:
                dist[n] = dist[c] + 1
                queue.append(n)
    return dist


def octile_distances(layout: Layout, goal: Cell) -> dict[Cell, tuple[int, int]]:
    """8-connected distances to ``goal`` as exact ``(straight, diagonal)`` move counts.

    Length ``a + b sqrt 2``; compared exactly (``sqrt 2`` is irrational, so two lengths are
    equal only when both counts are). Moves are symmetric, so distances from the goal are
    distances to it.
    """

    def length(ab: tuple[int, int]) -> float:
        return ab[0] + ab[1] * math.sqrt(2.0)

    def less(p: tuple[int, int], q: tuple[int, int]) -> bool:
        # a + b r < c + d r  <=>  (a - c) < (d - b) r, decided in integers
        x, y = p[0] - q[0], q[1] - p[1]
        if y >= 0:
            return x < 0 or x * x < 2 * y * y
        return x < 0 and x * x > 2 * y * y

    dist = {goal: (0, 0)}
    heap = [(0.0, (0, 0), goal)]
    done: set[Cell] = set()
    while heap:
        _, ab, c = heapq.heappop(heap)
        if c in done:
            continue
        done.add(c)
        for d in deltas(8).values():
            if not can_move(layout, c, d):
                continue
            n = (c[0] + d[0], c[1] + d[1])
            nab = (ab[0] + 1, ab[1]) if not (d[0] and d[1]) else (ab[0], ab[1] + 1)
            if n not in dist or less(nab, dist[n]):
                dist[n] = nab
                heapq.heappush(heap, (length(nab), nab, n))
    return dist


def all_shortest_paths(
    layout: Layout, start: Cell, goal: Cell, connectivity: int = 4
) -> list[list[tuple[str, Cell]]]:
    """Every shortest path as ``[(action, cell), ...]``, start excluded, goal included."""
    # distances as exact (straight, diagonal) move counts; 4-connected: (steps, 0)
    if connectivity == 4:
        dist = {c: (d, 0) for c, d in distances(layout, goal).items()}
    else:
        dist = octile_distances(layout, goal)
    if start not in dist:
        return []
    moves = deltas(connectivity)
    out: list[list[tuple[str, Cell]]] = []

    def closer(here: tuple[int, int], there: tuple[int, int], d: Cell) -> bool:
        a, b = here
        return there == ((a, b - 1) if d[0] and d[1] else (a - 1, b))

    def extend(c: Cell, acc: list[tuple[str, Cell]]) -> None:
        if c == goal:
            out.append(list(acc))
            return
        for name, d in moves.items():
            n = (c[0] + d[0], c[1] + d[1])
            if n in dist and can_move(layout, c, d) and closer(dist[c], dist[n], d):
                acc.append((name, n))
                extend(n, acc)
                acc.pop()

    extend(start, [])
    return out


def vision_path(layout: Layout, params: ModelParams, state: State, goal: Cell) -> list[Cell]:
    """Among all shortest paths, most visible tiles; ties: smallest action sequence."""
    seen = visible(layout, params, state)
    order = {a: i for i, a in enumerate(actions(params.connectivity))}
    paths = all_shortest_paths(layout, state[:2], goal, params.connectivity)
    if not paths:
        return []
    best = max(paths, key=lambda p: (sum(c in seen for _, c in p), [-order[a] for a, _ in p]))
    return [c for _, c in best]


def paper_astar(layout: Layout, params: ModelParams, state: State, goal: Cell) -> list[Cell]:
    """The paper's modified A*: epsilon-reduced heuristic and step cost on visible tiles."""
    seen = visible(layout, params, state)
    eps = 1.0 / (4 * (layout.n_cells + 1))
    start = state[:2]

    def h(c: Cell) -> float:
        return abs(goal[0] - c[0]) + abs(goal[1] - c[1]) - (eps if c in seen else 0.0)

    g = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    heap = [(h(start), 0, start)]
    counter = 0
    closed: set[Cell] = set()
    while heap:
        _, _, c = heapq.heappop(heap)
        if c in closed:
            continue
        if c == goal:
            path = [c]
            while path[-1] != start:
                path.append(parent[path[-1]])
            return path[::-1][1:]
        closed.add(c)
        for dx, dy in DELTA.values():
            n = (c[0] + dx, c[1] + dy)
            if not layout.is_free(*n) or n in closed:
                continue
            cost = g[c] + 1.0 - (eps if n in seen else 0.0)
            if cost < g.get(n, math.inf) - 1e-12:
                g[n] = cost
                parent[n] = c
                counter += 1
                heapq.heappush(heap, (cost + h(n), counter, n))
    return []


def average_orientation(layout: Layout, params: ModelParams, state: State, goal: Cell) -> float:
    """The paper's eq. (2) for one state and goal."""
    seen = visible(layout, params, state)
    x, y, k = state
    bearings = [
        math.atan2(c[1] - y, c[0] - x)
        for c in vision_path(layout, params, state, goal)
        if c in seen
    ]
    if not bearings:
        return k * math.pi / 4 + math.pi
    return math.atan2(sum(math.sin(b) for b in bearings), sum(math.cos(b) for b in bearings))


def reward(layout: Layout, params: ModelParams, state: State, goal: Cell) -> float:
    """The paper's eq. (5): reward for entering ``state`` under the hypothesis ``goal``."""
    if state[:2] == goal:
        return params.goal_reward
    theta_g = average_orientation(layout, params, state, goal)
    d = abs((theta_g - state[2] * math.pi / 4 + math.pi) % (2 * math.pi) - math.pi)
    return -(params.eps_r + d)


def realise(layout: Layout, state: State, action: str) -> State:
    """The state an action leads to when realised exactly (blocked moves stay)."""
    x, y, k = state
    moves = deltas(8)
    if action in moves:
        d = moves[action]
        return (x + d[0], y + d[1], k) if can_move(layout, (x, y), d) else state
    if action == "turn_cw":
        return (x, y, (k - 1) % 8)
    if action == "turn_ccw":
        return (x, y, (k + 1) % 8)
    return state


def transitions(
    layout: Layout, eps: float, state: State, action: str, connectivity: int = 4
) -> dict[State, float]:
    """``P(s' | s, a)``: the slip row, with impossible moves' mass moved to ``stay``."""
    out: dict[State, float] = {}
    for realised, p in slip(eps, connectivity)[action].items():
        nxt = realise(layout, state, realised)
        out[nxt] = out.get(nxt, 0.0) + p
    return out


def solve(
    layout: Layout, params: ModelParams
) -> tuple[dict[tuple[str, State], float], dict[tuple[str, State, str], float], int]:
    """Value iteration over all hypotheses with the paper's stop rule.

    Returns:
        ``(V, Q, iterations)`` keyed by ``(goal_id, state)`` and ``(goal_id, state, action)``.
    """
    states = [(x, y, k) for (x, y) in free_cells(layout) for k in range(8)]
    goals = {g.id: g.cell for g in layout.goals}
    conn = params.connectivity
    acts = actions(conn)
    r = {(gid, s): reward(layout, params, s, gc) for gid, gc in goals.items() for s in states}
    trans = {(s, a): transitions(layout, params.slip_eps, s, a, conn) for s in states for a in acts}
    # a diagonal move covers sqrt 2 cells: its base cost eps_r is charged sqrt 2 times
    extra = {a: (math.sqrt(2.0) - 1.0) * params.eps_r if a in DIAGONALS else 0.0 for a in acts}
    v = {(gid, s): 0.0 for gid in goals for s in states}

    def q_of(vals: dict[tuple[str, State], float], gid: str, s: State, a: str) -> float:
        return (
            sum(p * (r[(gid, n)] + params.gamma * vals[(gid, n)]) for n, p in trans[(s, a)].items())
            - extra[a]
        )

    iterations = 0
    while True:
        iterations += 1
        new = {}
        for gid, gc in goals.items():
            for s in states:
                new[(gid, s)] = 0.0 if s[:2] == gc else max(q_of(v, gid, s, a) for a in acts)
        change = sum(abs(new[key] - v[key]) for key in v)
        v = new
        if change < params.eta:
            break
    q = {(gid, s, a): q_of(v, gid, s, a) for gid in goals for s in states for a in acts}
    return v, q, iterations


def observation(q: dict[tuple[str, State, str], float], gid: str, s: State, a: str) -> float:
    """The paper's eq. (9) (non-degenerate case)."""
    gains = [q[(gid, s, b)] for b in ACTIONS]
    return (q[(gid, s, a)] - min(gains)) / (max(gains) - min(gains))


def hmm_run(observations: list[list[float]], p: HmmParams) -> list[list[float]]:
    """Normalised Viterbi deltas after every step, with explicit loops (eqs. 8, 10, 11)."""
    n = len(observations[0])
    m = n + 2
    t = [[0.0] * m for _ in range(m)]
    for i in range(n):
        t[i][i] = p.goal_stay
        t[i][n] = p.goal_to_unknown
        t[n][i] = p.unknown_to_goals / n
    t[n][n], t[n][n + 1] = p.unknown_stay, p.unknown_to_irrational
    t[n + 1][n + 1], t[n + 1][n] = p.irrational_stay, p.irrational_to_unknown
    delta = [0.0] * m
    delta[n] = 1.0
    out = []
    for step, o in enumerate(observations):
        window = observations[max(0, step - p.window + 1) : step + 1]
        phi = max(sum(w[i] for w in window) / len(window) for i in range(n))
        if phi > p.phi_threshold:
            b = [math.tanh(v) for v in o] + [math.tanh(p.unknown_emission_rational), 0.0]
        else:
            b = [math.tanh(v / 2) for v in o] + [
                math.tanh(p.unknown_emission_irrational),
                math.tanh(1 - phi),
            ]
        zb = sum(b)
        b = [v / zb for v in b]
        new = [max(delta[j] * t[j][i] for j in range(m)) * b[i] for i in range(m)]
        z = sum(new)
        delta = [v / z for v in new]
        out.append(delta)
    return out


def _course(action: str, k: int) -> float:
    """``cos`` of the angle between a move and heading ``k``; 0 for turns and ``stay``."""
    moves = deltas(8)
    if action not in moves:
        return 0.0
    dx, dy = moves[action]
    return math.cos(math.atan2(dy, dx) - k * math.pi / 4)


def _ahead(k: int, usable: list[str]) -> str | None:
    """The usable move straight along heading ``k``, if any."""
    for name in deltas(8):
        if name in usable and _course(name, k) > 1.0 - 1e-9:
            return name
    return None


def leads_closer(layout: Layout, g: int, cell: Cell, move: str, n_actions: int) -> bool:
    """The move from ``cell`` lands on a cell closer to goal ``g`` by exactly its own length:
    breadth-first steps (4 moves), or exact ``(straight, diagonal)`` octile counts (8 moves)."""
    goal = layout.goals[g].cell
    dx, dy = deltas(8)[move]
    there = (cell[0] + dx, cell[1] + dy)
    if n_actions <= 7:
        steps = distances(layout, goal)
        return cell in steps and there in steps and steps[there] == steps[cell] - 1
    octile = octile_distances(layout, goal)
    if cell not in octile or there not in octile or cell == goal:
        return False
    a, b = octile[there]
    return (a + 1, b) == octile[cell] if not (dx and dy) else (a, b + 1) == octile[cell]


def planning_run(
    layout: Layout,
    q: list[list[list[float]]],
    reachable: list[list[bool]],
    steps: list[tuple[State, str]],
    p: HmmParams,
) -> list[list[float]]:
    """Posteriors of Bayesian inverse planning after every step, with explicit loops.

    Hidden states: goals, ``unknown``, ``irrational``. ``P(a | s, g) = exp(β Q_g(s, a)) /
    Σ_b exp(β Q_g(s, b))`` over the actions ``b`` that change the state when carried out (plus
    turns and ``stay``), 0 for a goal the cell cannot reach; ``unknown``: the goals' mean;
    ``irrational``: one over the number of those actions. Transition: keep the state with
    ``1 − h``, else draw it from ``π`` (``prior_unknown``, ``prior_irrational``, the rest even
    over the goals); ``π`` is the start. A ``stay`` under ``stay_holds_belief`` changes nothing.
    Turns use ``turn_rationality`` for ``β``. With ``lapse`` ``ε`` a goal's likelihood is
    ``(1 − ε)`` that plus ``ε`` over the number of those actions. Course keeping (``ρ`` =
    ``course_keeping`` > 0): where the move straight along the heading is usable and its
    ``Q_g`` is at least the best usable move's minus ``course_slack`` (``course_gate``
    ``"distance"``: where that move lands one move length closer to the goal), the Boltzmann
    term is
    ``ρ [act is that move] + (1 − ρ)`` times itself. ``unknown``:
    ``exp(κ cos(move direction − heading))`` over the same actions, turns and ``stay``
    counting as ``exp(0)``.

    Args:
        q: ``q[g][s][a]`` expected value gains; ``reachable[g][c]`` per goal and cell index.
        steps: ``((x, y, k), action name)`` of each recognised action.
    """
    n = len(q)
    m = n + 2
    names = actions(8 if len(q[0][0]) > 7 else 4)
    pi = [(1.0 - p.prior_unknown - p.prior_irrational) / n] * n
    pi += [p.prior_unknown, p.prior_irrational]
    h = p.goal_hazard
    t = [[(1.0 - h) * (i == j) + h * pi[j] for j in range(m)] for i in range(m)]
    belief = list(pi)
    out = []
    for state, act in steps:
        if act == "stay" and p.stay_holds_belief:
            out.append(list(belief))
            continue
        s = layout.state_of(*state)
        cell = s // 8
        usable = [
            b
            for b in names
            if b in ("turn_cw", "turn_ccw", "stay") or realise(layout, state, b) != state
        ]
        lik = []
        for g in range(n):
            if not reachable[g][cell]:
                lik.append(0.0)
                continue
            beta = p.turn_rationality if act in ("turn_cw", "turn_ccw") else p.rationality
            scores = [beta * q[g][s][names.index(b)] for b in usable]
            top = max(scores)
            z = sum(math.exp(v - top) for v in scores)
            boltzmann = math.exp(beta * q[g][s][names.index(act)] - top) / z
            ahead = _ahead(state[2], usable)
            if p.course_keeping > 0 and ahead is not None:
                if p.course_gate == "distance":
                    leads = leads_closer(layout, g, (state[0], state[1]), ahead, len(names))
                else:
                    moves = [q[g][s][names.index(b)] for b in usable if b in deltas(8)]
                    leads = q[g][s][names.index(ahead)] >= max(moves) - p.course_slack
                if leads:
                    rho = p.course_keeping
                    boltzmann = rho * (act == ahead) + (1.0 - rho) * boltzmann
            lik.append((1.0 - p.lapse) * boltzmann + p.lapse / len(usable))
        weights = {b: math.exp(p.course_rationality * _course(b, state[2])) for b in usable}
        lik.append(weights[act] / sum(weights.values()))
        lik.append(1.0 / len(usable))
        new = [sum(belief[j] * t[j][i] for j in range(m)) * lik[i] for i in range(m)]
        total = sum(new)
        belief = [v / total for v in new]
        out.append(list(belief))
    return out
