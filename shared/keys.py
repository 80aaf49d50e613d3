"""Every zenoh key expression of aislesight, built (and parsed) here and nowhere else.

All keys live under one root: ``aislesight`` by default, or ``site/<name>/aislesight`` for one
site of a multi-site deployment (:func:`root_for`). Under the root::

    workers/{worker_id}/pose          PoseSample, published by whoever tracks people
    workers/{worker_id}/intent        IntentEstimate, one per HMM step (tracker)
    workers/{worker_id}/rejected      Rejection of an input, with its reason (tracker)
    workers/{worker_id}/expired       WorkerExpired: the tracker stopped tracking the worker
    workers/{worker_id}/handover      TrackHandover: state passed on when a worker changes tracker
    workers/{worker_id}/alive         liveliness token a pose source may hold (optional)
    workers/{worker_id}/tracked/{instance}  liveliness token: this tracker tracks the worker
    layouts/{layout_id}               put: register a layout document; get: read it back
    layouts/active                    put/get: the active layout id
    policy/{layout_id}                get: the serving tables (policy file bytes)
    policy/{layout_id}/status         PolicyStatus (build progress, ready, failed)
    services/{service}/{instance}     liveliness token of a running service
    trackers/{pool}/{instance}        liveliness token: a tracker sharing the workers of a pool
    services/{service}/{instance}/stats  ServiceStats, counters published now and then

Ids (worker, layout, service, instance, site) are single key chunks: letters, digits and
``. _ - : @ + = ~`` (no ``/``, no wildcards), at most 128 characters; ``active`` is not a
layout id.

>>> KeySpace().worker_pose("w1")
'aislesight/workers/w1/pose'
>>> KeySpace(root_for("dc-3")).policy_status("aisle-7")
'site/dc-3/aislesight/policy/aisle-7/status'
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_ROOT = "aislesight"
ACTIVE = "active"
_ID = re.compile(r"[A-Za-z0-9_.:@+=~-]{1,128}")


def valid_id(value: str) -> bool:
    """True when ``value`` can be used as one key chunk (an id)."""
    return bool(_ID.fullmatch(value))


def check_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a valid id, else raise ``ValueError`` naming ``what``."""
    if not isinstance(value, str) or not valid_id(value):
        raise ValueError(
            f"{what} {value!r} is not a valid key chunk (1-128 of A-Z a-z 0-9 _ . : @ + = ~ -)"
        )
    return value


def root_for(site: str | None = None, base: str = DEFAULT_ROOT) -> str:
    """The key root: ``base``, or ``site/<site>/<base>`` when a site is given."""
    check_root(base)
    return base if site is None else f"site/{check_id(site, 'site')}/{base}"


def check_root(root: str) -> str:
    """Return ``root`` if every ``/``-separated chunk of it is a valid id."""
    if not root or not all(valid_id(c) for c in root.split("/")):
        raise ValueError(f"key root {root!r} must be non-empty chunks of valid ids joined by '/'")
    return root


@dataclass(frozen=True)
class KeySpace:
    """The key expressions under one root.

    Attributes:
        root: ``aislesight`` or ``site/<name>/aislesight`` (see :func:`root_for`).
    """

    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        check_root(self.root)

    def _k(self, *chunks: str) -> str:
        return "/".join((self.root, *chunks))

    # workers -----------------------------------------------------------------------------
    def worker_pose(self, worker_id: str) -> str:
        """Where a worker's pose samples are published."""
        return self._k("workers", check_id(worker_id, "worker id"), "pose")

    def worker_intent(self, worker_id: str) -> str:
        """Where a worker's intent estimates are published."""
        return self._k("workers", check_id(worker_id, "worker id"), "intent")

    def worker_rejected(self, worker_id: str) -> str:
        """Where rejections of a worker's inputs are published."""
        return self._k("workers", check_id(worker_id, "worker id"), "rejected")

    def worker_expired(self, worker_id: str) -> str:
        """Where the end of a worker's tracking is reported."""
        return self._k("workers", check_id(worker_id, "worker id"), "expired")

    def worker_handover(self, worker_id: str) -> str:
        """Where a tracker letting a worker go publishes its state."""
        return self._k("workers", check_id(worker_id, "worker id"), "handover")

    def all_handovers(self) -> str:
        """Every worker's hand-over messages (a wildcard expression)."""
        return self._k("workers", "*", "handover")

    def worker_alive(self, worker_id: str) -> str:
        """Liveliness token a worker's pose source may declare (its loss ends the track)."""
        return self._k("workers", check_id(worker_id, "worker id"), "alive")

    def worker_tracked(self, worker_id: str, instance: str) -> str:
        """Liveliness token of the tracker instance that tracks the worker."""
        return self._k(
            "workers", check_id(worker_id, "worker id"), "tracked", check_id(instance, "instance")
        )

    def all_alive(self) -> str:
        """Every worker's ``alive`` token (a wildcard expression)."""
        return self._k("workers", "*", "alive")

    def all_tracked(self) -> str:
        """Every ``tracked`` token (a wildcard expression)."""
        return self._k("workers", "*", "tracked", "*")

    def all_expired(self) -> str:
        """Every worker's expiry reports (a wildcard expression)."""
        return self._k("workers", "*", "expired")

    def tracked_of(self, key: str) -> tuple[str, str] | None:
        """``(worker_id, instance)`` of a ``tracked`` token key, or ``None``."""
        head = f"{self.root}/workers/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 3 or parts[1] != "tracked" or not all(map(valid_id, parts[::2])):
            return None
        return parts[0], parts[2]

    def all_poses(self) -> str:
        """Every worker's poses (a wildcard expression)."""
        return self._k("workers", "*", "pose")

    def all_intents(self) -> str:
        """Every worker's intent estimates (a wildcard expression)."""
        return self._k("workers", "*", "intent")

    def all_rejected(self) -> str:
        """Every worker's rejections (a wildcard expression)."""
        return self._k("workers", "*", "rejected")

    def worker_of(self, key: str, kind: str) -> str | None:
        """The worker id in ``root/workers/{id}/{kind}``, or ``None`` if ``key`` is not one."""
        return self._single_chunk(key, "workers/", f"/{kind}")

    # layouts -----------------------------------------------------------------------------
    def layout(self, layout_id: str) -> str:
        """A layout document (put to register, get to read)."""
        if layout_id == ACTIVE:
            raise ValueError(f"{ACTIVE!r} is reserved and cannot be a layout id")
        return self._k("layouts", check_id(layout_id, "layout id"))

    def layouts_active(self) -> str:
        """The active layout id."""
        return self._k("layouts", ACTIVE)

    def all_layouts(self) -> str:
        """Every layout key, ``layouts/active`` included (a wildcard expression)."""
        return self._k("layouts", "*")

    def layout_of(self, key: str) -> str | None:
        """The layout id in ``root/layouts/{id}`` (``"active"`` for the active-layout key)."""
        return self._single_chunk(key, "layouts/", "")

    # policy ------------------------------------------------------------------------------
    def policy(self, layout_id: str) -> str:
        """A layout's serving tables (queryable)."""
        return self._k("policy", check_id(layout_id, "layout id"))

    def policy_status(self, layout_id: str) -> str:
        """Build status of a layout's tables."""
        return self._k("policy", check_id(layout_id, "layout id"), "status")

    def all_policies(self) -> str:
        """Every layout's tables (a wildcard expression)."""
        return self._k("policy", "*")

    def all_policy_status(self) -> str:
        """Every layout's build status (a wildcard expression)."""
        return self._k("policy", "*", "status")

    def policy_of(self, key: str) -> str | None:
        """The layout id in ``root/policy/{id}``, or ``None``."""
        return self._single_chunk(key, "policy/", "")

    def policy_status_of(self, key: str) -> str | None:
        """The layout id in ``root/policy/{id}/status``, or ``None``."""
        return self._single_chunk(key, "policy/", "/status")

    # services ----------------------------------------------------------------------------
    def service(self, service: str, instance: str) -> str:
        """Liveliness token of one running service instance."""
        return self._k("services", check_id(service, "service"), check_id(instance, "instance"))

    def service_stats(self, service: str, instance: str) -> str:
        """Counters of one running service instance."""
        return self.service(service, instance) + "/stats"

    def tracker_member(self, pool: str, instance: str) -> str:
        """Liveliness token of a tracker in a pool (the trackers that share workers)."""
        return self._k("trackers", check_id(pool, "pool"), check_id(instance, "instance"))

    def all_tracker_members(self, pool: str | None = None) -> str:
        """Every tracker of a pool, or of every pool (a wildcard expression)."""
        return self._k("trackers", "*" if pool is None else check_id(pool, "pool"), "*")

    def tracker_member_of(self, key: str) -> tuple[str, str] | None:
        """``(pool, instance)`` of a ``trackers/{pool}/{instance}`` key, or ``None``."""
        head = f"{self.root}/trackers/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 2 or not all(map(valid_id, parts)):
            return None
        return parts[0], parts[1]

    def all_services(self, service: str | None = None) -> str:
        """Liveliness tokens of every instance (of one service, or of all)."""
        return self._k("services", "*" if service is None else check_id(service, "service"), "*")

    def _single_chunk(self, key: str, head: str, tail: str) -> str | None:
        prefix = f"{self.root}/{head}"
        if not key.startswith(prefix) or not key.endswith(tail):
            return None
        middle = key[len(prefix) : len(key) - len(tail)] if tail else key[len(prefix) :]
        return middle if valid_id(middle) else None
