"""Policy tables on disk: a compact, versioned binary format with a checksum, and a cache.

File layout (little-endian)::

    b"AISLPOL\\x01"          8 bytes, magic + format version
    header length             uint32
    header                    UTF-8 JSON: key, params, goal ids, shapes, dtypes, offsets
    arrays                    raw bytes, in header order
    sha256                    32 bytes, over everything before it

``q`` and ``v`` are stored as float32 when that changes no decision (same optimal and worst
action and the same consistency of every action in every state, observations within 1e-4);
otherwise as float64. ``theta_goal`` is always float64: an incremental rebuild reuses it, and
its result must equal a cold build's bit for bit. ``reachable`` is bit-packed;
``region_box`` (what an incremental rebuild needs) is int16. Files are written to a temporary name,
fsynced and renamed, so a reader never sees a partial file; a file whose checksum or header does
not verify is reported, never served.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action
from shared.core.layout import Layout
from shared.core.params import ModelParams
from shared.core.policy import PolicyTables

MAGIC = b"AISLPOL\x01"
FORMAT_VERSION = 1
OBS_TOL = 1e-4


class PolicyStoreError(ValueError):
    """A stored policy file is unreadable, corrupt or for another layout."""


KEY_NEUTRAL_FIELDS = {"connectivity": 4}
"""Model fields added after tables were first stored, with the value under which the tables
are what they were before the field existed: left out of the key at that value, so an upgrade
does not rebuild (or orphan) every stored table."""


def policy_key(layout: Layout, params: ModelParams) -> str:
    """Content address of a layout's tables: hash of geometry, goals and model parameters."""
    fields = {
        k: v
        for k, v in params.as_dict().items()
        if not (k in KEY_NEUTRAL_FIELDS and v == KEY_NEUTRAL_FIELDS[k])
    }
    h = hashlib.sha256()
    h.update(f"aislesight-policy-v{FORMAT_VERSION}|".encode())
    h.update(layout.fingerprint().encode())
    h.update(json.dumps(fields, sort_keys=True).encode())
    return h.hexdigest()[:32]


TIE_REL = 1e-6


def float32_is_safe(q: npt.NDArray[np.float64]) -> bool:
    """True when storing ``q`` as float32 changes no decision and no observation by > 1e-4.

    A decision is the optimal action, the worst action and the consistency of each action; it
    counts as changed unless the float64 gains already tie within a relative 1e-6 (then either
    choice is the same decision). Checked one hypothesis at a time to bound memory.
    """
    return all(_float32_safe_one(q[g]) for g in range(q.shape[0]))


def _float32_safe_one(q: npt.NDArray[np.float64]) -> bool:
    """:func:`float32_is_safe` for one hypothesis, ``q`` ``(S, A)``."""
    q32 = q.astype(np.float32).astype(np.float64)
    scale = np.maximum(1.0, np.abs(q).max(axis=1))
    tie = TIE_REL * scale
    rows = np.arange(q.shape[0])
    best64, worst64 = q.max(axis=1), q.min(axis=1)
    if np.any(q[rows, np.argmax(q32, axis=1)] < best64 - tie):
        return False
    if np.any(q[rows, np.argmin(q32, axis=1)] > worst64 + tie):
        return False
    stay = int(Action.STAY)
    gap64 = q - q[:, stay : stay + 1]
    gap32 = q32 - q32[:, stay : stay + 1]
    flipped = (gap64 >= -1e-9 * scale[:, None]) != (
        gap32 >= -1e-9 * np.maximum(1.0, np.abs(q32).max(axis=1))[:, None]
    )
    if np.any(flipped & (np.abs(gap64) > tie[:, None])):
        return False
    spread = np.where(best64 - worst64 > 0, best64 - worst64, 1.0)[:, None]
    lo32, hi32 = q32.min(axis=1, keepdims=True), q32.max(axis=1, keepdims=True)
    spread32 = np.where(hi32 - lo32 > 0, hi32 - lo32, 1.0)
    obs64 = (q - worst64[:, None]) / spread
    return bool(np.abs(obs64 - (q32 - lo32) / spread32).max() <= OBS_TOL)


def _encode(tables: PolicyTables, key: str, params: ModelParams) -> list[bytes | memoryview]:
    """The file's parts, in order (the checksum is appended by the writer)."""
    precision = np.float32 if float32_is_safe(tables.q) else np.float64
    arrays = {
        "q": np.ascontiguousarray(tables.q, dtype=precision),
        "v": np.ascontiguousarray(tables.v, dtype=precision),
        "theta_goal": np.ascontiguousarray(tables.theta_goal, dtype=np.float64),
        "reachable": np.packbits(tables.reachable, axis=None),
    }
    if tables.region_box is not None:
        arrays["region_box"] = np.ascontiguousarray(tables.region_box, dtype=np.int16)
    entries, offset = [], 0
    for name, arr in arrays.items():
        entries.append(
            {
                "name": name,
                "dtype": arr.dtype.str,
                "shape": list(arr.shape),
                "offset": offset,
                "nbytes": arr.nbytes,
            }
        )
        offset += arr.nbytes
    header = {
        "format_version": FORMAT_VERSION,
        "key": key,
        "params": params.as_dict(),
        "goal_ids": list(tables.goal_ids),
        "iterations": tables.iterations,
        "reachable_shape": list(tables.reachable.shape),
        "arrays": entries,
    }
    head = json.dumps(header, sort_keys=True).encode()
    parts: list[bytes | memoryview] = [MAGIC, struct.pack("<I", len(head)), head]
    parts += [a.reshape(-1).view(np.uint8).data for a in arrays.values()]
    return parts


def _read(data: bytes, source: str) -> tuple[dict[str, Any], dict[str, npt.NDArray[Any]]]:
    """The verified header and the stored arrays (views of ``data``, as stored)."""
    if len(data) < len(MAGIC) + 4 + 32 or data[: len(MAGIC)] != MAGIC:
        raise PolicyStoreError(f"{source}: not a policy file (bad magic or truncated)")
    body, digest = data[:-32], data[-32:]
    if hashlib.sha256(body).digest() != digest:
        raise PolicyStoreError(f"{source}: checksum mismatch (file is corrupt)")
    (n,) = struct.unpack("<I", body[len(MAGIC) : len(MAGIC) + 4])
    start = len(MAGIC) + 4
    try:
        header = json.loads(body[start : start + n])
        blob = memoryview(body)[start + n :]
        arrays = {}
        for e in header["arrays"]:
            raw = blob[e["offset"] : e["offset"] + e["nbytes"]]
            arrays[e["name"]] = np.frombuffer(raw, dtype=e["dtype"]).reshape(e["shape"])
    except (KeyError, ValueError, TypeError) as exc:
        raise PolicyStoreError(f"{source}: malformed header: {exc}") from None
    if header.get("format_version") != FORMAT_VERSION:
        raise PolicyStoreError(
            f"{source}: format version {header.get('format_version')} is not {FORMAT_VERSION}"
        )
    return header, arrays


def _decode(data: bytes, source: str) -> tuple[PolicyTables, dict[str, Any]]:
    header, arrays = _read(data, source)
    try:
        shape = tuple(header["reachable_shape"])
        reachable = np.unpackbits(arrays["reachable"])[: int(np.prod(shape))].astype(bool)
        tables = PolicyTables(
            goal_ids=tuple(header["goal_ids"]),
            q=arrays["q"].astype(np.float64),
            v=arrays["v"].astype(np.float64),
            reachable=reachable.reshape(shape),
            theta_goal=arrays["theta_goal"].astype(np.float64),
            iterations=int(header["iterations"]),
            params=ModelParams(**header["params"]),
            region_box=arrays["region_box"].copy() if "region_box" in arrays else None,
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise PolicyStoreError(f"{source}: malformed header: {exc}") from None
    return tables, header


@dataclass(frozen=True)
class Orientations:
    """What an incremental rebuild reuses from stored tables (``shared.fast.incremental``).

    Attributes:
        goal_ids: Goal ids in hypothesis order (``G``).
        theta_goal: ``(G, S)`` float64 average orientations, as built.
        region_box: ``(G, C, 4)`` int16 shortest-path region boxes, or ``None`` when the file
            has none (then no incremental rebuild can start from it).
    """

    goal_ids: tuple[str, ...]
    theta_goal: npt.NDArray[np.float64]
    region_box: npt.NDArray[np.int16] | None


def load_orientations(path: str | Path, expect_key: str) -> Orientations:
    """Read and verify a policy file (checksum, format, key) and return only what an
    incremental rebuild reuses, without decoding the gains (on the largest maps those are
    most of the file)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise PolicyStoreError(f"{p}: cannot read policy file: {exc.strerror or exc}") from None
    header, arrays = _read(data, str(p))
    if header.get("key") != expect_key:
        raise PolicyStoreError(f"{p}: holds tables for key {header.get('key')}, not {expect_key}")
    try:
        box = arrays.get("region_box")
        return Orientations(
            goal_ids=tuple(header["goal_ids"]),
            theta_goal=arrays["theta_goal"].astype(np.float64),
            region_box=None if box is None else box.copy(),
        )
    except KeyError as exc:
        raise PolicyStoreError(f"{p}: malformed header: {exc}") from None


def as_stored(tables: PolicyTables, key: str, params: ModelParams) -> PolicyTables:
    """The tables exactly as a policy file holds them (float32 where no decision changes), so
    every consumer, file or not, computes with the same numbers."""
    return loads_tables(
        b"".join(bytes(p) for p in _with_digest(_encode(tables, key, params))), key, "<in memory>"
    )


def _with_digest(parts: list[bytes | memoryview]) -> list[bytes | memoryview]:
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part)
    return [*parts, digest.digest()]


def save_tables(path: str | Path, tables: PolicyTables, key: str, params: ModelParams) -> int:
    """Write atomically (temporary file, fsync, rename), streaming the arrays; returns the size
    in bytes."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    size = 0
    try:
        digest = hashlib.sha256()
        with os.fdopen(fd, "wb") as handle:
            for part in _encode(tables, key, params):
                digest.update(part)
                handle.write(part)
                size += len(part)
            handle.write(digest.digest())
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(target.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return size + 32


def loads_tables(
    data: bytes, expect_key: str | None = None, source: str = "<policy>"
) -> PolicyTables:
    """Decode and verify policy-file bytes (checksum, format, and key when given)."""
    tables, header = _decode(data, source)
    if expect_key is not None and header.get("key") != expect_key:
        raise PolicyStoreError(
            f"{source}: holds tables for key {header.get('key')}, not {expect_key}"
        )
    return tables


def load_tables(path: str | Path, expect_key: str | None = None) -> PolicyTables:
    """Read and verify a policy file (checksum, format, and key when given)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise PolicyStoreError(f"{p}: cannot read policy file: {exc.strerror or exc}") from None
    return loads_tables(data, expect_key, str(p))


@dataclass(frozen=True)
class CacheResult:
    """What :meth:`PolicyCache.get_or_build` did.

    Attributes:
        tables: The tables.
        key: Content address.
        path: The file they live in.
        cached: True when read from disk rather than built.
        nbytes: File size.
        rebuilt_reason: Why a present file was not used (corrupt, ...), else ``None``.
    """

    tables: PolicyTables
    key: str
    path: Path
    cached: bool
    nbytes: int
    rebuilt_reason: str | None = None


class PolicyCache:
    """Content-addressed policy files in one directory (``<key>.aislpol``)."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    def path_for(self, key: str) -> Path:
        """Where the tables of ``key`` live."""
        return self.directory / f"{key}.aislpol"

    def get_or_build(self, layout: Layout, params: ModelParams, build: Any) -> CacheResult:
        """Load the tables of ``(layout, params)``, or build them with ``build(layout, params)``
        and store them. A corrupt file is rebuilt, never served. Either way the tables are
        returned as stored (float32 where no decision changes, :func:`as_stored`)."""
        key = policy_key(layout, params)
        path = self.path_for(key)
        reason = None
        if path.exists():
            try:
                tables = load_tables(path, expect_key=key)
                if tables.goal_ids == layout.goal_ids and tables.n_states == layout.n_states:
                    return CacheResult(tables, key, path, True, path.stat().st_size)
                reason = f"{path}: tables do not match the layout's goals or states"
            except PolicyStoreError as exc:
                reason = str(exc)
        nbytes = save_tables(path, build(layout, params), key, params)
        # what was built, exactly as the file holds it: a miss and a hit return the same numbers
        return CacheResult(load_tables(path, expect_key=key), key, path, False, nbytes, reason)
