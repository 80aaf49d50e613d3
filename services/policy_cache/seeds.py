"""The layouts whose tables are in the cache directory, for incremental rebuilds.

When a layout is put with racks moved (the same id again, or a new id whose grid differs from
a cached layout's in a few tiles), its tables are rebuilt from the closest cached ones
(``shared.fast.incremental``) instead of cold. :class:`Seeds` remembers, per content address,
the layout and model whose tables became ready; only the build thread uses it (single writer,
no lock).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from shared.core.layout import Layout
from shared.core.params import ModelParams

SEEDS_KEPT = 16
"""How many ready layouts are remembered (the most recent); a layout is a few kB."""


@dataclass(frozen=True)
class Seed:
    """Cached tables an incremental rebuild can start from.

    Attributes:
        layout_id: The id the layout was registered under.
        layout: Its geometry and goals.
        key: Content address of its tables in the cache directory.
    """

    layout_id: str
    layout: Layout
    key: str


class Seeds:
    """The most recent :data:`SEEDS_KEPT` ready layouts, by model (build thread only)."""

    def __init__(self, kept: int = SEEDS_KEPT) -> None:
        self.kept = kept
        self._items: OrderedDict[str, tuple[Seed, ModelParams]] = OrderedDict()

    def add(self, seed: Seed, params: ModelParams) -> None:
        """Remember ready tables (the newest last; the oldest beyond ``kept`` forgotten)."""
        self._items.pop(seed.key, None)
        self._items[seed.key] = (seed, params)
        while len(self._items) > self.kept:
            self._items.popitem(last=False)

    def forget(self, key: str) -> None:
        """Drop a seed whose file turned out unusable."""
        self._items.pop(key, None)

    def closest(self, layout: Layout, params: ModelParams, key: str) -> Seed | None:
        """The seed to rebuild ``layout`` (tables ``key``) from: same model, other tables, the
        fewest changed tiles (``shared.fast.incremental.closest``); ``None`` when none is close
        enough."""
        from shared.fast.incremental import closest  # numba: imported where it is used

        pool = [s for s, p in self._items.values() if p == params and s.key != key]
        i = closest(layout, [s.layout for s in pool])
        return None if i is None else pool[i]
