"""Registered layouts and their built tables: thread-safe state plus persistence on disk.

Registered layout documents are kept under ``<cache_dir>/layouts/<layout_id>.json`` and the
active id in ``<cache_dir>/layouts/active.json``, so a restarted cache knows them again; the
tables themselves live in the content-addressed :class:`shared.policy_store.PolicyCache`.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from shared.keys import ACTIVE, check_id
from shared.layout_file import LayoutFileError, LoadedLayout, parse_layout_json
from shared.policy_store import policy_key
from shared.wire import ActiveLayout, WireError, decode, encode

log = logging.getLogger("aislesight.policy_cache")


@dataclass(frozen=True, eq=False)
class Registered:
    """One registered layout: the document as received, parsed, and its tables' key."""

    layout_id: str
    text: str
    loaded: LoadedLayout
    key: str


@dataclass(frozen=True)
class Ready:
    """Built tables of one layout: the policy file's bytes; ``message`` names the cached tables
    an incremental rebuild started from (empty for a cold build or a load)."""

    key: str
    data: bytes
    cached: bool
    build_s: float
    message: str = ""


def parse_registration(layout_id: str, text: str) -> Registered:
    """Parse a layout document for ``layout_id`` (raises ``LayoutFileError``/``ValueError``)."""
    check_id(layout_id, "layout id")
    if layout_id == ACTIVE:
        raise ValueError(f"{ACTIVE!r} is reserved and cannot be a layout id")
    loaded = parse_layout_json(text, f"layout {layout_id!r}")
    return Registered(layout_id, text, loaded, policy_key(loaded.layout, loaded.model))


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class Registry:
    """Layouts, ready tables and the active id, shared by the serving and the build thread."""

    def __init__(self, cache_dir: Path) -> None:
        self.folder = cache_dir / "layouts"
        self._lock = threading.Lock()
        self._layouts: dict[str, Registered] = {}
        self._ready: dict[str, Ready] = {}
        self._failed: dict[str, tuple[str, str]] = {}
        self.active: str | None = None

    def load_from_disk(self) -> list[str]:
        """Re-register the layouts saved by an earlier run; returns their ids."""
        ids: list[str] = []
        if not self.folder.is_dir():
            return ids
        for path in sorted(self.folder.glob("*.json")):
            if path.stem == ACTIVE:
                continue
            try:
                reg = parse_registration(path.stem, path.read_text(encoding="utf-8"))
            except (OSError, LayoutFileError, ValueError) as exc:
                log.warning("ignoring saved layout %s: %s", path, exc)
                continue
            with self._lock:
                self._layouts[reg.layout_id] = reg
            ids.append(reg.layout_id)
        active_path = self.folder / f"{ACTIVE}.json"
        if active_path.is_file():
            try:
                active = decode(ActiveLayout, active_path.read_bytes()).layout_id
                if active in self._layouts:
                    self.active = active
            except (OSError, WireError) as exc:
                log.warning("ignoring saved active layout %s: %s", active_path, exc)
        return ids

    def register(self, reg: Registered) -> bool:
        """Add or replace a layout (and save it); True when its tables must be (re)built:
        the tables of this document are not there (a failed build is tried again)."""
        _write_atomic(self.folder / f"{reg.layout_id}.json", reg.text.encode())
        with self._lock:
            self._layouts[reg.layout_id] = reg
            self._failed.pop(reg.layout_id, None)
            ready = self._ready.get(reg.layout_id)
            return ready is None or ready.key != reg.key

    def set_active(self, layout_id: str) -> None:
        """Make ``layout_id`` (registered) the active layout, and save that."""
        with self._lock:
            if layout_id not in self._layouts:
                raise KeyError(layout_id)
        # saved first: a directory that cannot take it leaves the active layout as it was
        _write_atomic(self.folder / f"{ACTIVE}.json", encode(ActiveLayout(layout_id=layout_id)))
        with self._lock:
            self.active = layout_id

    def get(self, layout_id: str) -> Registered | None:
        """The registered layout, or ``None``."""
        with self._lock:
            return self._layouts.get(layout_id)

    def ready(self, layout_id: str) -> Ready | None:
        """The tables of the layout's current document, or ``None`` while not built."""
        with self._lock:
            reg, ready = self._layouts.get(layout_id), self._ready.get(layout_id)
            return ready if reg is not None and ready is not None and ready.key == reg.key else None

    def failure(self, layout_id: str) -> tuple[str, str] | None:
        """``(key, message)`` of the last failed build of the current document, or ``None``."""
        with self._lock:
            reg, failed = self._layouts.get(layout_id), self._failed.get(layout_id)
            return (
                failed if reg is not None and failed is not None and failed[0] == reg.key else None
            )

    def set_ready(self, layout_id: str, ready: Ready) -> None:
        """Store built tables (ignored by :meth:`ready` if the document changed meanwhile)."""
        with self._lock:
            self._ready[layout_id] = ready

    def set_failed(self, layout_id: str, key: str, message: str) -> None:
        """Remember that building ``key`` failed."""
        with self._lock:
            self._failed[layout_id] = (key, message)
