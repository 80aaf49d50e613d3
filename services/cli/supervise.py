"""When ``aislesight up`` restarts a child that exited, and when it gives up: pure decisions over
start and exit times, so that they are tested without processes or clocks.

A child that exits is restarted after a delay that starts at ``initial_backoff_s`` and doubles
with every exit in a row that came soon after its start (within ``healthy_after_s``), up to
``max_backoff_s``. A child that ran at least ``healthy_after_s`` before it exited starts the
count again. ``max_quick_exits`` exits in a row, each soon after the start, mean the child cannot
start at all: ``up`` then stops the stack.

>>> policy = RestartPolicy()
>>> child = exited(started(None, now_s=0.0), now_s=1.0, policy=policy)
>>> child.restart_at_s, child.quick_exits, gave_up(child, policy)
(1.5, 1, False)
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class RestartPolicy:
    """How ``up`` restarts children.

    Attributes:
        initial_backoff_s: Delay before the first restart after an exit.
        max_backoff_s: The delay doubles with every quick exit in a row, up to this.
        healthy_after_s: A child that ran this long before it exited is restarted after
            ``initial_backoff_s``, and its quick exits are forgotten.
        max_quick_exits: This many quick exits in a row: the child cannot start; give up.
    """

    initial_backoff_s: float = 0.5
    max_backoff_s: float = 10.0
    healthy_after_s: float = 10.0
    max_quick_exits: int = 5

    def __post_init__(self) -> None:
        if not 0.0 < self.initial_backoff_s <= self.max_backoff_s:
            raise ValueError("need 0 < initial_backoff_s <= max_backoff_s")
        if self.healthy_after_s < 0.0 or self.max_quick_exits < 1:
            raise ValueError("need healthy_after_s >= 0 and max_quick_exits >= 1")


@dataclass(frozen=True)
class ChildState:
    """One child's supervision record.

    Attributes:
        started_s: When the running (or last) process of the child started.
        restarts: How many times the child was restarted.
        quick_exits: Exits in a row, each within ``healthy_after_s`` of the start.
        restart_at_s: When to start it again; ``None`` while it runs.
        last_run_s: How long the last process ran before it exited.
    """

    started_s: float
    restarts: int = 0
    quick_exits: int = 0
    restart_at_s: float | None = None
    last_run_s: float = 0.0


def started(state: ChildState | None, now_s: float) -> ChildState:
    """The record of a child (first start when ``state`` is ``None``) started at ``now_s``."""
    if state is None:
        return ChildState(started_s=now_s)
    return replace(state, started_s=now_s, restarts=state.restarts + 1, restart_at_s=None)


def backoff_s(quick_exits: int, policy: RestartPolicy) -> float:
    """The delay before a restart after ``quick_exits`` quick exits in a row (0: a healthy one).

    >>> [backoff_s(k, RestartPolicy()) for k in range(7)]
    [0.5, 0.5, 1.0, 2.0, 4.0, 8.0, 10.0]
    """
    return min(policy.initial_backoff_s * 2.0 ** max(quick_exits - 1, 0), policy.max_backoff_s)


def exited(state: ChildState, now_s: float, policy: RestartPolicy) -> ChildState:
    """The record of a running child that exited at ``now_s``: its restart time set."""
    ran_s = max(now_s - state.started_s, 0.0)
    quick = 0 if ran_s >= policy.healthy_after_s else state.quick_exits + 1
    return replace(
        state,
        quick_exits=quick,
        restart_at_s=now_s + backoff_s(quick, policy),
        last_run_s=ran_s,
    )


def gave_up(state: ChildState, policy: RestartPolicy) -> bool:
    """True when the child exited too often in a row soon after its start to try again."""
    return state.quick_exits >= policy.max_quick_exits


def due(state: ChildState, now_s: float) -> bool:
    """True when an exited child's restart time has come."""
    return state.restart_at_s is not None and now_s >= state.restart_at_s
