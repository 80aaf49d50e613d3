"""Which workers a tracker lets go, stops holding or takes over when the set of live trackers
changes: pure decisions over worker ids (:class:`services.tracker.app.TrackerService` carries
them out, in the order of the fields of :class:`Moves`)."""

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
