"""Which tracker instance tracks which worker: rendezvous (highest-random-weight) hashing over
the live tracker instances, as seen through their liveliness tokens.

Every tracker computes the same owner for a worker from the same set of live instances, with
no coordination: the owner is the instance with the highest ``weight(instance, worker)``. When
an instance joins or leaves, only the workers it wins or held move (about ``1/n`` of them).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

MEMO = 1 << 20
"""Owners memoised at most (worker ids that keep changing must not grow it without bound)."""


def weight(instance: str, worker: str) -> int:
    """A 64-bit weight, the same in every process (not Python's salted ``hash``)."""
    digest = hashlib.blake2b(f"{instance}\x00{worker}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner(worker: str, instances: Iterable[str]) -> str | None:
    """The instance that tracks ``worker`` (ties, impossible in practice, go to the larger id);
    ``None`` when there is no instance."""
    best: tuple[int, str] | None = None
    for inst in instances:
        key = (weight(inst, worker), inst)
        if best is None or key > best:
            best = key
    return None if best is None else best[1]


class Membership:
    """The live tracker instances, this one always included, and a memo of owners.

    Attributes:
        me: This instance's id.
        members: Live instance ids.
        epoch: Incremented at every change of ``members``.
    """

    def __init__(self, me: str) -> None:
        self.me = me
        self.members: frozenset[str] = frozenset({me})
        self.epoch = 0
        self._owner: dict[str, str | None] = {}

    def join(self, instance: str) -> bool:
        """Add a live instance; True if that changed the members."""
        return self._set(self.members | {instance})

    def leave(self, instance: str) -> bool:
        """Remove an instance (never this one); True if that changed the members."""
        if instance == self.me:
            return False
        return self._set(self.members - {instance})

    def owner_of(self, worker: str) -> str | None:
        """The owner of ``worker`` among the current members (memoised per epoch, at most
        ``MEMO`` workers)."""
        try:
            return self._owner[worker]
        except KeyError:
            if len(self._owner) >= MEMO:
                self._owner.clear()
            found = self._owner[worker] = owner(worker, self.members)
            return found

    def owns(self, worker: str) -> bool:
        """True when this instance tracks ``worker``."""
        return self.owner_of(worker) == self.me

    def _set(self, members: frozenset[str]) -> bool:
        if members == self.members:
            return False
        self.members = members
        self.epoch += 1
        self._owner.clear()
        return True
