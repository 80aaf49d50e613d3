"""Seeded generators of hostile inputs for the zenoh doors of the services, each paired with
the rejection ``docs/contract.md`` promises for it.

A pose stream is made of :class:`Input` items: the valid poses of a walk, and between two of
them hostile payloads on the same key (garbage, truncated or deeply nested JSON, wrong types,
missing fields, non-finite and huge numbers, 1 MB bodies, poses off the map or in a rack, time
going backwards or standing still, jumps, unknown layouts, deletes). A hostile pose is built
from the worker's last accepted pose, so that its code is the one the contract names and it
can never be accepted: the worker's state stays exactly as the valid stream left it.

>>> import random
>>> rng = random.Random(0)
>>> body = pose_body(1.0, 5.5, 5.5, 0.0)
>>> json.loads(body)["x_m"]
5.5
>>> truncated(rng, body) != body
True
"""

from __future__ import annotations

import json
import math
import random
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from shared.core.layout import Layout
from shared.keys import KeySpace, valid_id
from shared.trajectory_file import TrajectoryRow

MEGABYTE = 1 << 20
ID_CHARS = "ABCXYZabcxyz0189_.:@+=~-"
"""Characters a valid worker id may hold (``@`` never first)."""
BAD_ID_CHARS = " !%,;\"'\\[]{}()<>|^`&é\u00e9\u4e2d\x01\x7f"
"""Characters no id may hold that zenoh still accepts in a key."""


@dataclass(frozen=True)
class Input:
    """One sample to send.

    Attributes:
        key: The key expression it is put on (or deleted).
        payload: The bytes; ``None`` for a delete.
        code: The rejection code it must get; ``None`` for a valid input (accepted).
        kind: What generator made it (for reports and failure messages); ``peer_*`` for
            the trackers' own keys, which are ignored rather than rejected.
    """

    key: str
    payload: bytes | None
    code: str | None
    kind: str
    attachment: bytes | None = None
    """The zenoh attachment sent with it (a tracker's pool, on the trackers' own keys)."""


@dataclass(frozen=True)
class Last:
    """A worker's last accepted pose (metres, seconds) and when its next valid pose is due."""

    t_s: float
    x_m: float
    y_m: float
    next_t_s: float


def pose_body(
    t_s: float | str,
    x_m: float | str,
    y_m: float | str,
    heading_rad: float | str | None,
    **extra: object,
) -> bytes:
    """A ``PoseSample`` as JSON text; a ``str`` value is written verbatim (``NaN``, ``1e400``)."""
    fields: dict[str, object] = {
        "schema_version": 1,
        "t_s": t_s,
        "x_m": x_m,
        "y_m": y_m,
        "heading_rad": heading_rad,
        **extra,
    }
    parts = [f"{json.dumps(k)}: {v if isinstance(v, str) and k in NUMERIC else json.dumps(v)}"
             for k, v in fields.items()]  # fmt: skip
    return ("{" + ", ".join(parts) + "}").encode()


NUMERIC = ("t_s", "x_m", "y_m", "heading_rad")


def truncated(rng: random.Random, body: bytes) -> bytes:
    """``body`` cut somewhere before its end (never valid JSON for an object)."""
    return body[: rng.randrange(0, len(body) - 1)]


def garbage(rng: random.Random, size: int) -> bytes:
    """``size`` random bytes that are not JSON (the first byte is never a JSON start)."""
    return b"\xff" + rng.randbytes(max(0, size - 1))


def nested(depth: int, opener: str) -> bytes:
    """JSON nested ``depth`` levels deep: ``[[[...]]]`` or ``{"a": {"a": ...}}``."""
    if opener == "[":
        return b"[" * depth + b"]" * depth
    return b'{"a": ' * depth + b"1" + b"}" * depth


def cell_centre(layout: Layout, cell: tuple[int, int]) -> tuple[float, float]:
    """The metric centre of a cell ``(x, y)``."""
    cs = layout.cell_size_m
    return layout.origin_m[0] + (cell[0] + 0.5) * cs, layout.origin_m[1] + (cell[1] + 0.5) * cs


@dataclass(frozen=True)
class Floor:
    """What the pose generators need to know of a layout."""

    layout: Layout
    free: list[tuple[int, int]]
    racks: list[tuple[int, int]]
    max_speed_mps: float

    @classmethod
    def of(cls, layout: Layout, max_speed_mps: float = 3.0) -> Floor:
        ys, xs = np.nonzero(layout.free)
        rys, rxs = np.nonzero(~layout.free)
        return cls(
            layout,
            [(int(x), int(y)) for x, y in zip(xs, ys, strict=True)],
            [(int(x), int(y)) for x, y in zip(rxs, rys, strict=True)],
            max_speed_mps,
        )


PoseMaker = Callable[[random.Random, Floor, Last], tuple[bytes | None, str]]


def _between(rng: random.Random, last: Last) -> float:
    """A time after the last accepted pose and before the next valid one."""
    return last.t_s + (last.next_t_s - last.t_s) * rng.uniform(0.05, 0.95)


def _good(rng: random.Random, last: Last) -> dict[str, object]:
    return {"t_s": _between(rng, last), "x_m": last.x_m, "y_m": last.y_m, "heading_rad": 0.0}


def _body(fields: dict[str, object], **extra: object) -> bytes:
    return pose_body(**fields, **extra)  # type: ignore[arg-type]


def _garbage(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    return garbage(rng, rng.randrange(1, 300)), "malformed_json"


def _truncated(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    return truncated(rng, _body(_good(rng, last))), "malformed_json"


def _not_an_object(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    choices = [b"[]", b"[1, 2, 3]", b'"pose"', b"42", b"null", b"true", b"", b"   ", b"{}{}"]
    return rng.choice(choices), "malformed_json"


def _deep(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    return nested(rng.choice([2_000, 20_000]), rng.choice("[{")), "malformed_json"


def _deep_field(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    fields = _good(rng, last)
    fields[rng.choice(["x_m", "y_m", "t_s"])] = nested(rng.randrange(1, 60), "[").decode()
    return _body(fields), "invalid_payload"


WRONG_TYPES = ["true", "false", '"1.5"', "[1.5]", '{"v": 1.5}', '""']


def _wrong_type(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    fields = _good(rng, last)
    field = rng.choice(NUMERIC)
    fields[field] = rng.choice(WRONG_TYPES)
    if field != "heading_rad" and rng.random() < 0.2:
        fields[field] = "null"  # heading_rad may be null, the others not
    return _body(fields), "invalid_payload"


def _wrong_layout_type(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    value = rng.choice([3, 1.5, True, [], {}, ["paper-20x20"]])
    return _body(_good(rng, last), layout_id=value), "invalid_payload"


def _missing(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    doc = json.loads(_body(_good(rng, last)))
    del doc[rng.choice(["schema_version", "t_s", "x_m", "y_m"])]
    return json.dumps(doc).encode(), "invalid_payload"


def _old_version(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    doc = json.loads(_body(_good(rng, last)))
    doc["schema_version"] = rng.choice([0, -1, -(10**6), "1", 1.5, None])
    return json.dumps(doc).encode(), "invalid_payload"


NON_FINITE = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1" + "0" * 400]


def _non_finite(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    fields = _good(rng, last)
    fields[rng.choice(NUMERIC)] = rng.choice(NON_FINITE)
    return _body(fields), "invalid_value"


def _huge_position(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    fields = _good(rng, last)
    fields[rng.choice(["x_m", "y_m"])] = rng.choice([1e300, -1e300, 1e18, 2.0**63, -(2.0**53)])
    return _body(fields), "off_map"


def _megabyte(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    if rng.random() < 0.5:
        return garbage(rng, MEGABYTE), "malformed_json"
    pad = "x" * MEGABYTE  # a 1 MB object with every field but one
    doc = json.loads(_body(_good(rng, last)))
    del doc["y_m"]
    doc["pad"] = pad
    return json.dumps(doc).encode(), "invalid_payload"


def _off_map(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    lay = floor.layout
    w, h = lay.free.shape[1], lay.free.shape[0]
    cell = rng.choice([(-1, 3), (w, 3), (3, -1), (3, h), (-50, -50), (w + 100, h + 100)])
    x, y = cell_centre(lay, cell)
    return _body({**_good(rng, last), "x_m": x, "y_m": y}), "off_map"


def _in_rack(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    x, y = cell_centre(floor.layout, rng.choice(floor.racks))
    return _body({**_good(rng, last), "x_m": x, "y_m": y}), "in_rack"


def _backwards(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    t = last.t_s - rng.choice([1e-9, 0.001, 0.5, 10.0, 1e6])
    return _body({**_good(rng, last), "t_s": t}), "time_not_increasing"


def _same_time(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    return _body({**_good(rng, last), "t_s": last.t_s}), "time_not_increasing"


def _jump(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    dt = rng.uniform(0.001, 0.05)
    limit = floor.max_speed_mps * dt + floor.layout.cell_size_m
    far = [
        cell_centre(floor.layout, c)
        for c in floor.free
        if math.dist(cell_centre(floor.layout, c), (last.x_m, last.y_m)) > limit + 0.5
    ]
    x, y = rng.choice(far)
    return _body({**_good(rng, last), "t_s": last.t_s + dt, "x_m": x, "y_m": y}), "jump"


def _unknown_layout(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    layout_id = rng.choice(["nope", "paper-20x20-old", "x" * 300, "a/b", "*", "", "active"])
    return _body(_good(rng, last), layout_id=layout_id), "wrong_layout"


def _delete(rng: random.Random, floor: Floor, last: Last) -> tuple[bytes | None, str]:
    return None, "not_a_put"


POSE_KINDS: dict[str, tuple[float, PoseMaker]] = {
    "garbage": (8, _garbage),
    "truncated_json": (10, _truncated),
    "not_an_object": (4, _not_an_object),
    "deeply_nested": (1, _deep),
    "nested_field": (3, _deep_field),
    "wrong_type": (10, _wrong_type),
    "wrong_layout_type": (3, _wrong_layout_type),
    "missing_field": (8, _missing),
    "bad_schema_version": (3, _old_version),
    "non_finite": (10, _non_finite),
    "huge_position": (4, _huge_position),
    "one_megabyte": (0.1, _megabyte),
    "off_map": (8, _off_map),
    "in_rack": (8, _in_rack),
    "time_backwards": (6, _backwards),
    "duplicate_time": (6, _same_time),
    "jump": (6, _jump),
    "unknown_layout": (5, _unknown_layout),
    "delete": (4, _delete),
}
"""Every kind of hostile pose: its relative weight and its maker."""


def hostile_pose(rng: random.Random, floor: Floor, last: Last, key: str) -> Input:
    """One hostile pose for a worker whose last accepted pose is ``last``."""
    names = list(POSE_KINDS)
    name = rng.choices(names, weights=[POSE_KINDS[n][0] for n in names])[0]
    payload, code = POSE_KINDS[name][1](rng, floor, last)
    return Input(key, payload, code, name)


def odd_worker_ids(rng: random.Random, n: int) -> list[str]:
    """``n`` distinct valid worker ids, odd ones included (every allowed character, 1 and 128
    characters long)."""
    ids = dict.fromkeys(["w", "~", "a" * 128, ID_CHARS, "0.0:0+0=0~0-0_0", "W@host:1"][:n])
    while len(ids) < n:
        size = rng.choice([1, 2, 8, 40, 127, 128])
        first = rng.choice(ID_CHARS.replace("@", ""))
        ids[first + "".join(rng.choice(ID_CHARS) for _ in range(size - 1))] = None
    assert all(valid_id(i) for i in ids)
    return list(ids)


def bad_worker_keys(rng: random.Random, keys: KeySpace, n: int) -> list[str]:
    """``n`` pose keys whose worker chunk is not a valid id (over-long, odd characters),
    which zenoh still delivers to ``workers/*/pose``."""
    out = []
    for _ in range(n):
        kind = rng.randrange(3)
        if kind == 0:
            chunk = "x" * rng.choice([129, 500, 4000])
        else:
            base = "".join(
                rng.choice(ID_CHARS.replace("@", "")) for _ in range(rng.randrange(0, 6))
            )
            pos = rng.randrange(0, len(base) + 1)
            chunk = base[:pos] + rng.choice(BAD_ID_CHARS) + base[pos:]
        assert not valid_id(chunk)
        out.append(f"{keys.root}/workers/{chunk}/pose")
    return out


def walk_inputs(
    rng: random.Random,
    floor: Floor,
    keys: KeySpace,
    workers: Sequence[str],
    rows: Sequence[TrajectoryRow],
    per_gap: int,
    padded_every: int = 0,
) -> list[list[Input]]:
    """For each worker, its valid walk (``rows``) with ``per_gap`` hostile poses (on average)
    after each valid pose but the last; every ``padded_every``-th valid pose carries a large
    unknown field (still valid). Returns one list per worker, in the order to send."""
    out = []
    for n, worker in enumerate(workers):
        key = keys.worker_pose(worker)
        seq: list[Input] = []
        for i, row in enumerate(rows):
            p = row.pose
            pad = {"note": "p" * 100_000} if padded_every and (i + n) % padded_every == 0 else {}
            seq.append(
                Input(key, pose_body(p.t_s, p.x_m, p.y_m, p.heading_rad, **pad), None, "valid")
            )
            if i + 1 < len(rows):
                last = Last(p.t_s, p.x_m, p.y_m, rows[i + 1].pose.t_s)
                for _ in range(rng.randrange(0, 2 * per_gap + 1)):
                    seq.append(hostile_pose(rng, floor, last, key))
        out.append(seq)
    return out


PEER_PAYLOADS: dict[str, tuple[float, Callable[[random.Random], bytes | None]]] = {
    "garbage": (4, lambda rng: garbage(rng, rng.randrange(1, 300))),
    "truncated": (4, lambda rng: truncated(rng, b'{"seq": 3, "worker_id": "w"}')),
    "deep": (4, lambda rng: nested(rng.choice([2_000, 20_000]), rng.choice("[{"))),
    "deep_seq": (4, lambda rng: b'{"seq": ' + nested(rng.choice([2_000, 20_000]), "[") + b"}"),
    "not_an_object": (2, lambda rng: rng.choice([b"[]", b'"seq"', b"1", b"null", b"true"])),
    "wrong_seq": (
        3,
        lambda rng: json.dumps({"seq": rng.choice(["9", 9.5, None, [9], {}])}).encode(),
    ),
    "huge_seq": (1, lambda rng: b'{"seq": 1e400}'),
    "megabyte": (0.1, lambda rng: garbage(rng, MEGABYTE)),
    "delete": (2, lambda rng: None),
}
"""Hostile payloads for the trackers' own keys (estimates, hand-overs, expiries), with their
relative weights: none names a ``seq`` a tracker could take for another tracker's progress, so
each is ignored."""


def peer_inputs(
    rng: random.Random, keys: KeySpace, worker: str, n: int, pool: bytes
) -> list[Input]:
    """``n`` hostile samples on ``worker``'s ``intent``, ``handover`` and ``expired`` keys,
    tagged with the trackers' ``pool`` (so that a tracker does not drop them unread)."""
    makers = {
        "intent": keys.worker_intent, "handover": keys.worker_handover,
        "expired": keys.worker_expired,
    }  # fmt: skip
    out = []
    for _ in range(n):
        where = rng.choice(list(makers))
        names = list(PEER_PAYLOADS)
        kind = rng.choices(names, weights=[PEER_PAYLOADS[n][0] for n in names])[0]
        if where == "expired" and kind not in ("garbage", "deep", "delete"):
            kind = "garbage"  # a tracker reads only the key of an expiry
        payload = PEER_PAYLOADS[kind][1](rng)
        out.append(Input(makers[where](worker), payload, None, f"peer_{where}_{kind}", pool))
    return out


def interleave(rng: random.Random, streams: Sequence[Sequence[Input]]) -> Iterator[Input]:
    """Merge streams at random, keeping each stream's own order."""
    pos = [0] * len(streams)
    live = [i for i, s in enumerate(streams) if s]
    while live:
        j = rng.choice(live)
        yield streams[j][pos[j]]
        pos[j] += 1
        if pos[j] == len(streams[j]):
            live.remove(j)


TINY = {
    "name": "tiny",
    "grid": ["....", ".##.", "...."],
    "goals": [{"id": "n", "cell": [1, 2]}, {"id": "s", "cell": [2, 0]}],
}


def _bad_document(rng: random.Random) -> bytes:
    """A document on ``layouts/{id}`` that is not a valid layout."""
    doc: dict[str, object] = json.loads(json.dumps(TINY))
    kind = rng.randrange(10)
    if kind == 0:
        return garbage(rng, rng.randrange(1, 200))
    if kind == 1:
        return truncated(rng, json.dumps(doc).encode())
    if kind == 2:
        return nested(rng.choice([2_000, 100_000]), rng.choice("[{"))
    if kind == 3:
        del doc[rng.choice(["grid", "goals"])]
    elif kind == 4:
        doc["goals"] = [{"id": "in-rack", "cell": [1, 1]}]
    elif kind == 5:
        doc["grid"] = ["....", "..", "...."]
    elif kind == 6:
        doc["cell_size_m"] = rng.choice([0, -1, None, [1]])
    elif kind == 7:
        doc["goals"] = [{"id": "off", "cell": [40, 40]}]
    elif kind == 8:
        return b"[" + json.dumps(doc).encode() + b"]"
    else:
        return json.dumps(doc).replace('"grid"', '"cell_size_m": NaN, "grid"').encode()
    return json.dumps(doc).encode()


ACTIVE_INVALID = [
    b"{}",
    b'{"schema_version": 1}',
    b'{"schema_version": 1, "layout_id": 5}',
    b'{"schema_version": 0, "layout_id": "paper-20x20"}',
    b'{"schema_version": 1, "layout_id": null}',
]
"""Bodies on ``layouts/active`` that are JSON objects but not an ``ActiveLayout``."""


def cache_requests(
    rng: random.Random, keys: KeySpace, n: int, registered: str, fresh_ids: int = 16
) -> list[Input]:
    """``n`` refused requests to the policy cache (puts and deletes under ``layouts/``), with
    the code each gets on ``rejected``; ``registered``: the id of a registered layout (a bad
    document for it must not replace it). New ids are drawn from ``fresh_ids`` names."""
    out = []
    active = keys.layouts_active()
    for _ in range(n):
        kind = rng.randrange(9)
        if kind == 0:
            lid = rng.choice([registered, *(f"bad-{i}" for i in range(fresh_ids))])
            out.append(
                Input(keys.layout(lid), _bad_document(rng), "invalid_layout", "bad_document")
            )
        elif kind == 1:
            chunk = rng.choice(["x" * 129, "a/b", "a b", "é", "x/y/z"])
            out.append(
                Input(
                    f"{keys.root}/layouts/{chunk}",
                    json.dumps(TINY).encode(),
                    "bad_key",
                    "bad_layout_key",
                )
            )
        elif kind == 2:
            lid = rng.choice([registered, "active", "tiny", "never"])
            out.append(Input(f"{keys.root}/layouts/{lid}", None, "not_a_put", "layout_delete"))
        elif kind == 3:
            out.append(
                Input(
                    active,
                    rng.choice([garbage(rng, 50), b"[]", b"{", nested(50_000, "[")]),
                    "malformed_json",
                    "active_garbage",
                )
            )
        elif kind == 4:
            body = rng.choice(ACTIVE_INVALID)
            out.append(Input(active, body, "invalid_payload", "active_invalid"))
        elif kind == 5:
            body = b'{"schema_version": NaN, "layout_id": "paper-20x20"}'
            out.append(Input(active, body, "invalid_value", "active_non_finite"))
        elif kind == 6:
            lid = rng.choice(["nope", "bad-0", "tiny", "x" * 128])
            body = json.dumps({"schema_version": 1, "layout_id": lid}).encode()
            out.append(Input(active, body, "unknown_layout", "active_unknown"))
        elif kind == 7:
            body = json.dumps(
                {"schema_version": 1, "layout_id": registered, "instance": "impostor"}
            ).encode()
            out.append(Input(active, body, "not_a_request", "active_forged"))
        else:
            big = rng.random() < 0.05
            body = garbage(rng, MEGABYTE) if big else truncated(rng, ACTIVE_INVALID[4])
            out.append(Input(active, body, "malformed_json", "active_truncated"))
    return out


def codes(inputs: Sequence[Input]) -> Counter[str]:
    """How many inputs of each rejection code."""
    return Counter(i.code for i in inputs if i.code is not None)
