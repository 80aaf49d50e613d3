"""Policy tables on disk: a compact, versioned binary format with a checksum, and a cache.

File layout (little-endian)::

    b"AISLPOL\\x01"          8 bytes, magic
    header length             uint32
    header                    UTF-8 JSON: format version, key, params, goal ids and cells,
                              grid shape, shapes, dtypes, offsets
    arrays                    raw bytes, in header order
    sha256                    32 bytes, over everything before it

Format 2 keeps what the online step needs and nothing it can recompute: the values ``v``, the
orientations ``theta_goal`` and the grid (bit-packed), from which the gains ``q`` are computed
again on load, exactly as the build computes them (:func:`shared.core.mdp.q_values` over the
entry rewards of the orientations); ``q`` is stored only when it is not that function of the
values (tables made some other way). ``v`` is stored as float32 when the gains recomputed
from the rounded values change no decision (same optimal and worst action and the same
consistency of every action in every state, observations within 1e-4), checked on every save;
otherwise as float64, and the gains are then the build's bit for bit. ``theta_goal`` is always
float64: an incremental rebuild reuses it, and its result must equal a cold build's bit for
bit. ``reachable`` is bit-packed; ``region_box`` (what an incremental rebuild needs) is int16;
both ``theta_goal`` and ``region_box`` are zlib-compressed (``COMPRESSED``, lossless).
Files of format 1 (every gain stored) are reported as another format and rebuilt. Files are
written to a temporary name, fsynced and renamed, so a reader never sees a partial file; a file
whose checksum or header does not verify is reported, never served.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action
from shared.core.layout import Layout
from shared.core.params import ModelParams
from shared.core.policy import PolicyTables, gains, gains_per_goal

MAGIC = b"AISLPOL\x01"
FORMAT_VERSION = 2
KEY_VERSION = 1
COMPRESSED = frozenset({"theta_goal", "region_box"})
"""Arrays stored zlib-compressed (level 1): orientations take few distinct values, neighbouring
cells share region boxes; both shrink several times, and losslessly."""
"""Part of every key: files of a new format are found under the same keys (and rebuilt)."""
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
    h.update(f"aislesight-policy-v{KEY_VERSION}|".encode())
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
    return all(decisions_kept(q[g], q[g].astype(np.float32)) for g in range(q.shape[0]))


def decisions_kept(q: npt.NDArray[np.float64], q32: npt.NDArray[Any]) -> bool:
    """True when gains ``q32`` (one hypothesis, ``(S, A)``, e.g. rounded) make the same
    decisions as ``q`` and move no observation by more than ``OBS_TOL``.

    Per state: the action ``q32`` ranks best (worst; the first of equals) is within a relative
    ``TIE_REL`` of the best (worst) by ``q``; no action's consistency (gain at least that of
    ``stay``, to a relative 1e-9) flips unless ``q`` ties it with ``stay`` within ``TIE_REL``;
    and every observation (the gain scaled to ``[0, 1]`` between the state's worst and best)
    moves by at most ``OBS_TOL``. Compiled (one pass over the states): a save checks every
    goal of the tables.
    """
    from shared.fast import kernels  # numba: imported where it is used

    q64 = np.ascontiguousarray(q, dtype=np.float64)
    r64 = np.ascontiguousarray(q32, dtype=np.float64)
    return bool(kernels.decisions_kept(q64, r64, int(Action.STAY), TIE_REL, OBS_TOL))


def _compact(tables: PolicyTables) -> bool:
    """True when the gains are those the values give (:func:`shared.core.policy.gains`), so a
    file need not hold them."""
    if tables.free is None or tables.goal_cells is None:
        return False
    v = np.asarray(tables.v, dtype=np.float64)
    rows = gains_per_goal(tables.free, tables.goal_cells, tables.params, v, tables.theta_goal)
    return all(np.array_equal(row, tables.q[g]) for g, row in enumerate(rows))


def _values_float32_safe(tables: PolicyTables) -> bool:
    """True when gains recomputed from float32-rounded values keep every decision."""
    assert tables.free is not None and tables.goal_cells is not None
    v32 = np.asarray(tables.v, dtype=np.float32).astype(np.float64)
    rows = gains_per_goal(tables.free, tables.goal_cells, tables.params, v32, tables.theta_goal)
    return all(decisions_kept(tables.q[g], row) for g, row in enumerate(rows))


def _encode(tables: PolicyTables, key: str, params: ModelParams) -> list[bytes | memoryview]:
    """The file's parts, in order (the checksum is appended by the writer)."""
    arrays: dict[str, npt.NDArray[Any]] = {}
    header: dict[str, Any] = {}
    if _compact(tables):
        assert tables.free is not None and tables.goal_cells is not None
        precision = np.float32 if _values_float32_safe(tables) else np.float64
        arrays["free"] = np.packbits(tables.free, axis=None)
        header["grid_shape"] = list(tables.free.shape)
        header["goal_cells"] = np.asarray(tables.goal_cells).tolist()
    else:
        precision = np.float32 if float32_is_safe(tables.q) else np.float64
        arrays["q"] = np.ascontiguousarray(tables.q, dtype=precision)
    arrays["v"] = np.ascontiguousarray(tables.v, dtype=precision)
    arrays["theta_goal"] = np.ascontiguousarray(tables.theta_goal, dtype=np.float64)
    arrays["reachable"] = np.packbits(tables.reachable, axis=None)
    if tables.region_box is not None:
        arrays["region_box"] = np.ascontiguousarray(tables.region_box, dtype=np.int16)
    entries, offset, blobs = [], 0, []
    for name, arr in arrays.items():
        blob: bytes | memoryview = arr.reshape(-1).view(np.uint8).data
        entry = {"name": name, "dtype": arr.dtype.str, "shape": list(arr.shape), "offset": offset}
        if name in COMPRESSED:
            blob = zlib.compress(blob, 1)
            entry["codec"] = "zlib"
        entry["nbytes"] = len(blob)
        entries.append(entry)
        blobs.append(blob)
        offset += len(blob)
    header |= {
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
    return parts + blobs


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
            raw: bytes | memoryview = blob[e["offset"] : e["offset"] + e["nbytes"]]
            if e.get("codec") == "zlib":
                raw = zlib.decompress(raw)
            arrays[e["name"]] = np.frombuffer(raw, dtype=e["dtype"]).reshape(e["shape"])
    except (KeyError, ValueError, TypeError, zlib.error) as exc:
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
        params = ModelParams(**header["params"])
        v = arrays["v"].astype(np.float64)
        theta = arrays["theta_goal"].astype(np.float64)
        free = goal_cells = None
        if "q" in arrays:
            q = arrays["q"].astype(np.float64)
        else:
            grid = tuple(header["grid_shape"])
            free = np.unpackbits(arrays["free"])[: int(np.prod(grid))].astype(bool).reshape(grid)
            goal_cells = np.asarray(header["goal_cells"], dtype=np.int64).reshape(-1, 2)
            q = gains(free, goal_cells, params, v, theta)
        tables = PolicyTables(
            goal_ids=tuple(header["goal_ids"]),
            q=q,
            v=v,
            reachable=reachable.reshape(shape),
            theta_goal=theta,
            iterations=int(header["iterations"]),
            params=params,
            region_box=arrays["region_box"].copy() if "region_box" in arrays else None,
            free=free,
            goal_cells=goal_cells,
        )
    except (KeyError, ValueError, TypeError, IndexError) as exc:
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
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is not None:
            raise
        # a failed write names no file ("[Errno 28] No space left on device"): name it
        raise type(exc)(exc.errno, exc.strerror, str(target)) from exc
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
class StoredFile:
    """A policy file found and verified (checksum, format, key, goals and states) without
    decoding its tables (:meth:`PolicyCache.find`).

    Attributes:
        key: Content address.
        path: The file.
        iterations: Value-iteration sweeps of its tables.
        nbytes: File size.
    """

    key: str
    path: Path
    iterations: int
    nbytes: int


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


@dataclass(frozen=True)
class StoredBuild:
    """What :meth:`PolicyCache.store` did.

    Attributes:
        key: Content address.
        path: The file the tables live in.
        cached: True when a verified file was there already (nothing was built).
        nbytes: File size.
        rebuilt_reason: Why a present file was not used (corrupt, ...), else ``None``.
    """

    key: str
    path: Path
    cached: bool
    nbytes: int
    rebuilt_reason: str | None = None


TEMPORARY_GLOB = ".*.aislpol.*"
"""The temporary files of :func:`save_tables` (``.<key>.aislpol.<random>``)."""
STALE_TEMPORARY_S = 60.0
"""A temporary file not modified for this long belongs to a write that never finished."""


class PolicyCache:
    """Content-addressed policy files in one directory (``<key>.aislpol``)."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    def remove_stale_temporaries(
        self, older_than_s: float = STALE_TEMPORARY_S, now: float | None = None
    ) -> list[Path]:
        """Remove the temporary files of writes that never finished (a writer killed
        mid-write) and not modified for ``older_than_s`` seconds before ``now`` (default: the
        wall clock). A write in progress, in this process or another one sharing the directory,
        keeps its file fresh and is left alone; a writer stalled for longer loses its file, and
        its rename then fails and is reported as its own failure. Table files are never
        touched. Returns the files removed (one that cannot be removed is skipped)."""
        limit = (time.time() if now is None else now) - older_than_s
        removed = []
        for path in sorted(self.directory.glob(TEMPORARY_GLOB)):
            try:
                if path.is_file() and path.stat().st_mtime < limit:
                    path.unlink()
                    removed.append(path)
            except OSError:
                continue
        return removed

    def path_for(self, key: str) -> Path:
        """Where the tables of ``key`` live."""
        return self.directory / f"{key}.aislpol"

    def find(self, layout: Layout, params: ModelParams) -> StoredFile | None:
        """The verified file of ``(layout, params)`` without decoding its tables (the gains are
        recomputed only when they are needed: :meth:`get_or_build`), or ``None`` when there is
        none or it does not verify (then :meth:`get_or_build` rebuilds it)."""
        found = self._verified(layout, params)
        return found if isinstance(found, StoredFile) else None

    def _verified(self, layout: Layout, params: ModelParams) -> StoredFile | str | None:
        """The file of ``(layout, params)`` checked without decoding its tables: the file, why
        it is there but unusable, or ``None`` when there is none."""
        key = policy_key(layout, params)
        path = self.path_for(key)
        if not path.exists():
            return None
        try:
            data = path.read_bytes()
            header, arrays = _read(data, str(path))
        except (OSError, PolicyStoreError) as exc:
            return str(exc)
        v = arrays.get("v")
        if header.get("key") != key:
            return f"{path}: written for key {header.get('key')!r}, not {key!r}"
        if v is None or v.shape != (len(layout.goals), layout.n_states):
            return f"{path}: tables do not match the layout's goals or states"
        if tuple(header.get("goal_ids", ())) != layout.goal_ids:
            return f"{path}: tables do not match the layout's goals or states"
        return StoredFile(key, path, int(header.get("iterations", 0)), len(data))

    def store(self, layout: Layout, params: ModelParams, build: Any) -> StoredBuild:
        """:meth:`get_or_build` for a server of the files' bytes: the same file, found and
        verified (:meth:`find`) or built with ``build(layout, params)`` and stored, but its
        tables are never decoded (no gains recomputed, nothing read back)."""
        found = self._verified(layout, params)
        if isinstance(found, StoredFile):
            return StoredBuild(found.key, found.path, True, found.nbytes)
        key = policy_key(layout, params)
        path = self.path_for(key)
        nbytes = save_tables(path, build(layout, params), key, params)
        return StoredBuild(key, path, False, nbytes, found)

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
