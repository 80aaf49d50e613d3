"""Which workers a tracker lets go, stops holding or takes over when the set of live trackers
changes, where a pose goes, and when the loop stalled: pure decisions over worker ids
(:class:`services.tracker.service.Tracker` carries them out, the moves in the order of the
fields of :class:`Moves`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Moves:
    """What to do with each worker after the members changed.

    Attributes:
        release: Tracked here and now another tracker's: hand over (publish the state).
        unhold: Poses held here (no tables yet) and now another tracker's: move the poses to
            the worker's buffer.
        acquire: Buffered here (tracked elsewhere) and now this tracker's: take over once the
            members have settled.
        unacquire: Being taken over and now another tracker's: stop the take-over.
    """

    release: tuple[str, ...] = ()
    unhold: tuple[str, ...] = ()
    acquire: tuple[str, ...] = ()
    unacquire: tuple[str, ...] = ()


def members_changed(
    owns: Callable[[str], bool],
    tracked: Iterable[str],
    held: Iterable[str],
    elsewhere: Iterable[str],
    acquiring: Iterable[str],
) -> Moves:
    """The moves after the live trackers changed, ``owns`` telling the new owner.

    Args:
        owns: True for a worker this tracker now tracks.
        tracked: Workers tracked here.
        held: Workers with poses held here while no tables are loaded.
        elsewhere: Workers buffered here because another tracker tracks them.
        acquiring: Workers being taken over.

    >>> mine = {"a", "c"}.__contains__
    >>> members_changed(mine, ["a", "b"], ["b"], ["c", "d"], ["d"])
    Moves(release=('b',), unhold=('b',), acquire=('c',), unacquire=('d',))
    """
    return Moves(
        release=tuple(w for w in tracked if not owns(w)),
        unhold=tuple(w for w in held if not owns(w)),
        acquire=tuple(w for w in elsewhere if owns(w)),
        unacquire=tuple(w for w in acquiring if not owns(w)),
    )


STALL_S = 1.0
"""A pass of the loop this much later than the previous one means the process was stopped or
starved: long enough for the router to expire the session (lease 2 s) soon after."""
STALL_GRACE_S = 2.5
"""After a stall, workers are taken over again this much later (the session reconnects within
about 1.5 s and the other trackers let go)."""

KEEP = "keep"
WAIT = "wait"
TRACK = "track"


def route_pose(owned: bool, tracked: bool, acquiring: bool, settling: bool) -> str:
    """Where a pose of a worker goes.

    Args:
        owned: This tracker now tracks the worker (rendezvous hashing).
        tracked: The worker is tracked here already.
        acquiring: The worker is waiting for its take-over.
        settling: The live trackers changed lately (or this tracker is still asking them for
            their estimates): a previous owner may still be letting go.

    Returns:
        ``keep`` (buffer it: another tracker's, or one waiting for its take-over), ``wait``
        (buffer it and take the worker over once settled) or ``track``.

    >>> route_pose(True, False, False, True), route_pose(True, True, False, True)
    ('wait', 'track')
    """
    if not owned or acquiring:
        return KEEP
    if not tracked and settling:
        return WAIT
    return TRACK


def stalled(gap_s: float) -> bool:
    """True when the loop's passes were ``gap_s`` apart, or a pass spent ``gap_s`` not running
    (:func:`stopped_within`): long enough for a stall."""
    return gap_s > STALL_S


def stopped_within(wall_s: float, cpu_s: float) -> float:
    """At least how many seconds of a pass of ``wall_s`` the process was stopped (or the
    machine starved it), given the CPU seconds ``cpu_s`` all its threads used meanwhile: a stop
    in the middle of a pass, which the gap between passes does not show (the pass ends, and
    the next one starts, after the stop). Threads of the process that wait for each other
    (the interpreter lock) do not count: another one runs meanwhile.

    >>> stopped_within(3.5, 0.25), stopped_within(0.002, 0.003)
    (3.25, 0.0)
    """
    return max(wall_s - cpu_s, 0.0)
