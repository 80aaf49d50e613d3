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
    rejected                          Rejection of a request with no valid worker id (site-wide)
    pinned/{layout_id}/...            what trackers pinned to a layout publish: the same
                                      workers/{worker_id}/{intent,rejected,expired,handover,
                                      tracked/{instance}} and rejected keys, under this prefix,
                                      plus pinned/{layout_id}/trackers/{instance} tokens

Everything a pool of trackers publishes lives in its namespace: the root for the trackers of the
active layout, ``pinned/{layout_id}`` under the root for trackers pinned to a layout (the
``layout_id`` parameter of the worker methods below), so that one key carries one ``seq``
stream. Poses (``workers/{worker_id}/pose``) and ``alive`` tokens are the same for everyone.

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
PINNED = "pinned"
ID_PATTERN = r"^[A-Za-z0-9_.:+=~-][A-Za-z0-9_.:@+=~-]{0,127}$"
"""What an id is: 1 to 128 of ``A-Z a-z 0-9 _ . : @ + = ~ -``, not starting with ``@`` (zenoh
keeps a chunk that starts with ``@`` verbatim: no wildcard matches it, so nobody subscribed to
``workers/*/pose`` would see ``workers/@x/pose``)."""
_ID = re.compile(ID_PATTERN[1:-1])


def valid_id(value: str) -> bool:
    """True when ``value`` can be used as one key chunk (an id)."""
    return bool(_ID.fullmatch(value))


def check_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a valid id, else raise ``ValueError`` naming ``what``."""
    if not isinstance(value, str) or not valid_id(value):
        raise ValueError(
            f"{what} {value!r} is not a valid key chunk (1-128 of A-Z a-z 0-9 _ . : @ + = ~ -, "
            "not starting with @)"
        )
    return value


def check_layout_id(value: str) -> str:
    """Return ``value`` if it is a valid layout id (a valid id other than ``active``)."""
    if value == ACTIVE:
        raise ValueError(f"{ACTIVE!r} is reserved and cannot be a layout id")
    return check_id(value, "layout id")


def pool_name(layout_id: str | None) -> str:
    """The default pool of a tracker: ``active`` when it follows the active layout,
    ``layout-{layout_id}`` when it is pinned to one.

    >>> pool_name(None), pool_name("aisle-7")
    ('active', 'layout-aisle-7')
    """
    return ACTIVE if layout_id is None else f"layout-{check_layout_id(layout_id)}"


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
    def _ns(self, layout_id: str | None) -> tuple[str, ...]:
        """The chunks of a pool's namespace under the root (none for the active layout's)."""
        return () if layout_id is None else (PINNED, check_layout_id(layout_id))

    def _w(self, worker_id: str, kind: str, layout_id: str | None = None) -> str:
        return self._k(*self._ns(layout_id), "workers", check_id(worker_id, "worker id"), kind)

    def _all(self, kind: str, layout_id: str | None = None) -> str:
        return self._k(*self._ns(layout_id), "workers", "*", kind)

    def worker_pose(self, worker_id: str) -> str:
        """Where a worker's pose samples are published (the same for every pool)."""
        return self._w(worker_id, "pose")

    def worker_intent(self, worker_id: str, layout_id: str | None = None) -> str:
        """Where a worker's intent estimates are published (by the trackers of the active
        layout, or by those pinned to ``layout_id``)."""
        return self._w(worker_id, "intent", layout_id)

    def worker_rejected(self, worker_id: str, layout_id: str | None = None) -> str:
        """Where rejections of a worker's inputs are published."""
        return self._w(worker_id, "rejected", layout_id)

    def worker_expired(self, worker_id: str, layout_id: str | None = None) -> str:
        """Where the end of a worker's tracking is reported."""
        return self._w(worker_id, "expired", layout_id)

    def worker_handover(self, worker_id: str, layout_id: str | None = None) -> str:
        """Where a tracker letting a worker go publishes its state."""
        return self._w(worker_id, "handover", layout_id)

    def all_handovers(self, layout_id: str | None = None) -> str:
        """Every worker's hand-over messages (a wildcard expression)."""
        return self._all("handover", layout_id)

    def worker_alive(self, worker_id: str) -> str:
        """Liveliness token a worker's pose source may declare (its loss ends the track)."""
        return self._w(worker_id, "alive")

    def worker_tracked(self, worker_id: str, instance: str, layout_id: str | None = None) -> str:
        """Liveliness token of the tracker instance that tracks the worker."""
        return self._w(worker_id, "tracked", layout_id) + "/" + check_id(instance, "instance")

    def all_alive(self) -> str:
        """Every worker's ``alive`` token (a wildcard expression)."""
        return self._all("alive")

    def all_tracked(self, layout_id: str | None = None) -> str:
        """Every ``tracked`` token of a namespace (a wildcard expression)."""
        return self._all("tracked", layout_id) + "/*"

    def all_expired(self, layout_id: str | None = None) -> str:
        """Every worker's expiry reports (a wildcard expression)."""
        return self._all("expired", layout_id)

    def tracked_of(self, key: str, layout_id: str | None = None) -> tuple[str, str] | None:
        """``(worker_id, instance)`` of a ``tracked`` token key of a namespace, or ``None``."""
        head = self._k(*self._ns(layout_id), "workers") + "/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 3 or parts[1] != "tracked" or not all(map(valid_id, parts[::2])):
            return None
        return parts[0], parts[2]

    def all_poses(self) -> str:
        """Every worker's poses (a wildcard expression)."""
        return self._all("pose")

    def all_intents(self, layout_id: str | None = None) -> str:
        """Every worker's intent estimates of a namespace (a wildcard expression)."""
        return self._all("intent", layout_id)

    def all_rejected(self, layout_id: str | None = None) -> str:
        """Every worker's rejections of a namespace (a wildcard expression)."""
        return self._all("rejected", layout_id)

    def worker_of(self, key: str, kind: str, layout_id: str | None = None) -> str | None:
        """The worker id in ``root/[pinned/{layout_id}/]workers/{id}/{kind}``, or ``None`` if
        ``key`` is not one."""
        ns = "".join(f"{c}/" for c in self._ns(layout_id))
        return self._single_chunk(key, f"{ns}workers/", f"/{kind}")

    def rejected(self, layout_id: str | None = None) -> str:
        """Rejections that name no valid worker: poses on a key whose worker id is invalid
        (trackers of the namespace), and every refused request to the policy cache."""
        return self._k(*self._ns(layout_id), "rejected")

    def pinned_tracker(self, layout_id: str, instance: str) -> str:
        """Liveliness token of a tracker pinned to ``layout_id`` (whatever its pool): the
        trackers of the active layout leave poses for that layout to it."""
        return self._k(*self._ns(layout_id), "trackers", check_id(instance, "instance"))

    def all_pinned_trackers(self) -> str:
        """Every pinned tracker's token (a wildcard expression)."""
        return self._k(PINNED, "*", "trackers", "*")

    def pinned_tracker_of(self, key: str) -> tuple[str, str] | None:
        """``(layout_id, instance)`` of a ``pinned/{layout_id}/trackers/{instance}`` key."""
        head = f"{self.root}/{PINNED}/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 3 or parts[1] != "trackers" or not all(map(valid_id, parts[::2])):
            return None
        return parts[0], parts[2]

    # layouts -----------------------------------------------------------------------------
    def layout(self, layout_id: str) -> str:
        """A layout document (put to register, get to read)."""
        return self._k("layouts", check_layout_id(layout_id))

    def layouts_active(self) -> str:
        """The active layout id."""
        return self._k("layouts", ACTIVE)

    def all_layouts(self) -> str:
        """Every layout key, ``layouts/active`` included (a wildcard expression)."""
        return self._k("layouts", "*")

    def layout_requests(self) -> str:
        """Every key under ``layouts`` at any depth (the policy cache answers puts on keys that
        are not ``layouts/{layout_id}`` with a ``bad_key`` rejection)."""
        return self._k("layouts", "**")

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
        return self._two_chunks(key, "trackers/")

    def all_services(self, service: str | None = None) -> str:
        """Liveliness tokens of every instance (of one service, or of all)."""
        return self._k("services", "*" if service is None else check_id(service, "service"), "*")

    def all_service_stats(self) -> str:
        """Every service instance's counters (a wildcard expression)."""
        return self.all_services() + "/stats"

    def service_of(self, key: str) -> tuple[str, str] | None:
        """``(service, instance)`` of a ``services/{service}/{instance}`` token key, or
        ``None``."""
        return self._two_chunks(key, "services/")

    def _two_chunks(self, key: str, head: str) -> tuple[str, str] | None:
        """The two ids after ``root/head`` in ``key`` (and nothing more), or ``None``."""
        prefix = f"{self.root}/{head}"
        if not key.startswith(prefix):
            return None
        parts = key[len(prefix) :].split("/")
        if len(parts) != 2 or not all(map(valid_id, parts)):
            return None
        return parts[0], parts[1]

    def _single_chunk(self, key: str, head: str, tail: str) -> str | None:
        prefix = f"{self.root}/{head}"
        if not key.startswith(prefix) or not key.endswith(tail):
            return None
        middle = key[len(prefix) : len(key) - len(tail)] if tail else key[len(prefix) :]
        return middle if valid_id(middle) else None
