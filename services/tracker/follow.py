"""Which layout the tracker tracks on, and when tracks are carried to new tables.

A tracker follows the policy cache's active layout (``layouts/active``), unless it is pinned to
one. :class:`Following` holds the layout and the model, decides when to (re)fetch (the
:class:`~services.tracker.fetcher.Fetcher` does it off the serving thread) and, when new
tables arrive, whether the tracks must be carried over (:mod:`shared.core.carry`): when the
layout or its goals changed, or the tables were replaced. Beliefs are kept either way.
"""

from __future__ import annotations

from services.tracker.fetcher import Fetched
from shared.core.intent import IntentModel
from shared.wire import PolicyStatus


class Following:
    """The active layout and the model tracked on.

    Args:
        pinned: The layout this tracker is pinned to (``--layout-id``), or ``None`` to follow
            ``layouts/active``.

    Attributes:
        active: The layout tracked on (``None`` until known).
        model, model_key: Its model and tables' key once fetched (``None`` while fetching).
        goals, layout: The goals (and layout) the tracks' beliefs refer to.
    """

    def __init__(self, pinned: str | None) -> None:
        self.pinned = pinned
        self.active: str | None = pinned
        self.model: IntentModel | None = None
        self.model_key: str | None = None
        self.goals: tuple[str, ...] | None = None
        self.layout: str | None = None

    def switch(self, layout_id: str) -> bool:
        """Follow ``layout_id``; True when that is a change (fetch its tables; poses are held
        until they arrive). A pinned tracker never switches."""
        if self.pinned is not None or layout_id == self.active:
            return False
        self.active, self.model, self.model_key = layout_id, None, None
        return True

    def refetch(self, status: PolicyStatus) -> bool:
        """True when ``status`` announces new tables of the layout tracked on."""
        fresh = status.state == "ready" and status.key != self.model_key
        return status.layout_id == self.active and fresh

    def wanted(self, item: Fetched) -> bool:
        """True when ``item`` is the active layout's and not the tables already loaded."""
        return item.layout_id == self.active and item.key != self.model_key

    def load(self, item: Fetched, has_tracks: bool) -> tuple[str, ...] | None:
        """Track on ``item`` (see :meth:`wanted`).

        Args:
            item: The fetched layout and tables.
            has_tracks: Whether any worker is tracked.

        Returns:
            The goals the tracks' beliefs referred to when they must be carried onto the new
            model (another layout, other goals, or replaced tables), else ``None``.
        """
        model = item.model
        goals = model.layout.goal_ids
        carry_from = None
        if has_tracks and self.goals is not None:
            changed = self.layout != item.layout_id or self.goals != goals
            if changed or self.model_key is not None:
                carry_from = self.goals
        self.model, self.model_key = model, item.key
        self.goals, self.layout = goals, item.layout_id
        return carry_from
