from pathlib import Path

import numpy as np
import pytest

from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.policy_store import (
    PolicyCache,
    PolicyStoreError,
    as_stored,
    float32_is_safe,
    load_tables,
    policy_key,
    save_tables,
)
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##.#.", "......"], {"a": (0, 0), "b": (5, 2)})


@pytest.fixture(scope="module")
def tables():  # type: ignore[no-untyped-def]
    return build_policy(LAY, ModelParams())


def test_round_trip_keeps_every_decision(tmp_path: Path, tables) -> None:  # type: ignore[no-untyped-def]
    key = policy_key(LAY, ModelParams())
    n = save_tables(tmp_path / "t.aislpol", tables, key, ModelParams())
    assert n == (tmp_path / "t.aislpol").stat().st_size
    back = load_tables(tmp_path / "t.aislpol", expect_key=key)
    assert back.goal_ids == tables.goal_ids and back.iterations == tables.iterations
    assert np.array_equal(back.reachable, tables.reachable)
    assert np.allclose(back.q, tables.q, rtol=1e-6)
    assert back.region_box is None
    assert list(tmp_path.iterdir()) == [tmp_path / "t.aislpol"]  # no temporary left behind


def test_key_depends_on_layout_and_parameters() -> None:
    other = layout_from_rows(["......", ".##.#.", "......"], {"a": (0, 0), "b": (4, 2)})
    keys = {
        policy_key(LAY, ModelParams()),
        policy_key(other, ModelParams()),
        policy_key(LAY, ModelParams(gamma=0.99)),
        policy_key(LAY, ModelParams(connectivity=8)),
    }
    assert len(keys) == 4
    # stored tables are found by this key, so it must not change between releases
    assert policy_key(LAY, ModelParams()) == "b3bb1904d7ce3a099207e0c7294510e5"
    assert policy_key(LAY, ModelParams(connectivity=8)) == "9bf1e818417d17e46c4dbefcb04ea6c4"


def test_the_paper_models_key_is_the_one_from_before_connectivity_existed() -> None:
    """Tables stored before ``connectivity`` was a field are 4-connected: still found."""
    import hashlib
    import json

    before = {k: v for k, v in ModelParams(gamma=0.99).as_dict().items() if k != "connectivity"}
    h = hashlib.sha256()
    h.update(b"aislesight-policy-v1|")
    h.update(LAY.fingerprint().encode())
    h.update(json.dumps(before, sort_keys=True).encode())
    assert policy_key(LAY, ModelParams(gamma=0.99)) == h.hexdigest()[:32]


def test_corruption_is_detected(tmp_path: Path, tables) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "t.aislpol"
    save_tables(path, tables, "k", ModelParams())
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(PolicyStoreError, match="checksum mismatch"):
        load_tables(path)
    path.write_bytes(bytes(data[:10]))
    with pytest.raises(PolicyStoreError, match="not a policy file"):
        load_tables(path)
    save_tables(path, tables, "k", ModelParams())
    with pytest.raises(PolicyStoreError, match="not other"):
        load_tables(path, expect_key="other")


def test_cache_builds_once_and_rebuilds_corrupt_files(tmp_path: Path) -> None:
    calls = []

    def build(layout, params):  # type: ignore[no-untyped-def]
        calls.append(1)
        return build_policy(layout, params)

    cache = PolicyCache(tmp_path)
    first = cache.get_or_build(LAY, ModelParams(), build)
    second = cache.get_or_build(LAY, ModelParams(), build)
    assert (first.cached, second.cached, len(calls)) == (False, True, 1)
    data = first.path.read_bytes()
    first.path.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # the checksum no longer fits
    third = cache.get_or_build(LAY, ModelParams(), build)
    assert not third.cached and len(calls) == 2
    assert third.rebuilt_reason is not None and "checksum" in third.rebuilt_reason
    assert load_tables(third.path).iterations == first.tables.iterations


def test_store_writes_what_get_or_build_writes_without_decoding_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shared.policy_store as store

    calls = []

    def build(layout, params):  # type: ignore[no-untyped-def]
        calls.append(1)
        return build_policy(layout, params)

    reference = PolicyCache(tmp_path / "a").get_or_build(LAY, ModelParams(), build)
    cache = PolicyCache(tmp_path / "b")
    with monkeypatch.context() as m:  # no file there: nothing may be decoded
        m.setattr(store, "load_tables", lambda *a, **k: pytest.fail("tables decoded"))
        first = cache.store(LAY, ModelParams(), build)
        second = cache.store(LAY, ModelParams(), build)
    assert (first.cached, second.cached, len(calls)) == (False, True, 2)
    assert (first.key, first.rebuilt_reason) == (reference.key, None)
    assert first.path.read_bytes() == reference.path.read_bytes()
    assert first.nbytes == reference.nbytes
    data = first.path.read_bytes()
    first.path.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # the checksum no longer fits
    third = cache.store(LAY, ModelParams(), build)
    assert not third.cached and len(calls) == 3
    assert third.rebuilt_reason is not None and "checksum" in third.rebuilt_reason
    assert third.path.read_bytes() == reference.path.read_bytes()


def test_a_miss_and_a_hit_return_the_same_stored_tables(tmp_path: Path) -> None:
    """The tables a build returns are the stored ones (float32-rounded where safe), so what is
    computed with them does not depend on whether the cache had them."""
    cache = PolicyCache(tmp_path)
    built = build_policy(LAY, ModelParams())
    miss = cache.get_or_build(LAY, ModelParams(), lambda lay, params: built)
    hit = cache.get_or_build(LAY, ModelParams(), lambda lay, params: built)
    assert (miss.cached, hit.cached) == (False, True)
    assert float32_is_safe(built.q)  # stored as float32: rounding changes the values
    assert not np.array_equal(built.q, built.q.astype(np.float32))
    stored = as_stored(built, miss.key, ModelParams())
    for name in ("q", "v", "theta_goal", "reachable"):
        assert np.array_equal(getattr(miss.tables, name), getattr(hit.tables, name)), name
        assert np.array_equal(getattr(miss.tables, name), getattr(stored, name)), name
        assert getattr(miss.tables, name).dtype == getattr(hit.tables, name).dtype, name
    assert miss.tables.params == hit.tables.params == ModelParams()


def test_float32_check() -> None:
    q = np.array([[[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]]])
    assert float32_is_safe(q)
    tied = np.array([[[-101.08854634] * 2 + [-107.0] * 5]])
    assert float32_is_safe(tied)  # an exact tie: either optimal action is the same decision
    # gains spread over 6e-5 around -100: float32 steps (7.6e-6) move observations by > 1e-4
    close = np.array([[[-100.0 + 1e-5 * i for i in range(7)]]])
    assert not float32_is_safe(close)


def test_region_boxes_survive_a_round_trip(tmp_path: Path) -> None:
    from shared.fast.build import build_policy_fast

    fast = build_policy_fast(LAY, ModelParams())
    save_tables(tmp_path / "f.aislpol", fast, "k", ModelParams())
    back = load_tables(tmp_path / "f.aislpol")
    assert back.region_box is not None and fast.region_box is not None
    assert np.array_equal(back.region_box, fast.region_box)


def test_orientations_are_stored_at_full_precision(tmp_path: Path) -> None:
    """An incremental rebuild reuses stored orientations: they must be a cold build's exactly."""
    built = build_policy(LAY, ModelParams())
    save_tables(tmp_path / "t.aislpol", built, "k", ModelParams())
    loaded = load_tables(tmp_path / "t.aislpol")
    assert np.array_equal(loaded.theta_goal, built.theta_goal)
    assert loaded.theta_goal.dtype == np.float64


def _stored_names(path: Path) -> list[str]:
    import json
    import struct

    data = path.read_bytes()
    (n,) = struct.unpack("<I", data[8:12])
    return [e["name"] for e in json.loads(data[12 : 12 + n])["arrays"]]


def test_the_file_keeps_values_and_recomputes_the_gains(tmp_path: Path) -> None:
    """Format 2: no gains on disk; on load they are the gains of the stored (float32) values,
    computed as the build computes them, and every decision is the build's."""
    from shared.core.policy import gains
    from shared.policy_store import decisions_kept

    built = build_policy(LAY, ModelParams())
    n = save_tables(tmp_path / "t.aislpol", built, "k", ModelParams())
    assert "q" not in _stored_names(tmp_path / "t.aislpol")
    assert n < built.v.size * 4 + built.theta_goal.size * 8 + 2_000
    loaded = load_tables(tmp_path / "t.aislpol")
    v32 = built.v.astype(np.float32).astype(np.float64)
    assert np.array_equal(loaded.v, v32)
    assert built.free is not None and built.goal_cells is not None
    want = gains(built.free, built.goal_cells, ModelParams(), v32, built.theta_goal)
    assert np.array_equal(loaded.q, want) and not np.array_equal(loaded.q, built.q)
    assert all(decisions_kept(built.q[g], loaded.q[g]) for g in range(len(LAY.goals)))
    again = tmp_path / "again.aislpol"
    save_tables(again, loaded, "k", ModelParams())  # stored tables store to the same bytes
    assert again.read_bytes() == (tmp_path / "t.aislpol").read_bytes()


def test_values_stay_float64_where_rounding_would_change_a_decision(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shared.policy_store as store

    built = build_policy(LAY, ModelParams())
    monkeypatch.setattr(store, "_values_float32_safe", lambda tables: False)
    save_tables(tmp_path / "t.aislpol", built, "k", ModelParams())
    loaded = load_tables(tmp_path / "t.aislpol")
    assert np.array_equal(loaded.v, built.v) and np.array_equal(loaded.q, built.q)


def test_gains_that_are_not_the_values_own_are_stored(tmp_path: Path) -> None:
    from dataclasses import replace

    built = build_policy(LAY, ModelParams())
    odd = replace(built, q=built.q + 0.5)
    save_tables(tmp_path / "t.aislpol", odd, "k", ModelParams())
    assert "q" in _stored_names(tmp_path / "t.aislpol")
    loaded = load_tables(tmp_path / "t.aislpol")
    assert np.array_equal(loaded.q, (built.q + 0.5).astype(np.float32))
    bare = replace(built, free=None, goal_cells=None)
    save_tables(tmp_path / "b.aislpol", bare, "k", ModelParams())
    assert "q" in _stored_names(tmp_path / "b.aislpol")


def test_a_format_1_file_is_refused_and_rebuilt(tmp_path: Path) -> None:
    import hashlib
    import json
    import struct

    cache = PolicyCache(tmp_path)
    first = cache.get_or_build(LAY, ModelParams(), lambda lay, params: build_policy(lay, params))
    data = first.path.read_bytes()
    (n,) = struct.unpack("<I", data[8:12])
    header = json.loads(data[12 : 12 + n])
    header["format_version"] = 1
    head = json.dumps(header, sort_keys=True).encode()
    body = data[:8] + struct.pack("<I", len(head)) + head + data[12 + n : -32]
    first.path.write_bytes(body + hashlib.sha256(body).digest())
    with pytest.raises(PolicyStoreError, match="format version 1 is not 2"):
        load_tables(first.path)
    again = cache.get_or_build(LAY, ModelParams(), lambda lay, params: build_policy(lay, params))
    assert not again.cached and again.rebuilt_reason is not None
    assert again.path.read_bytes() == data


def test_orientations_load_alone_and_only_from_a_sound_file(tmp_path: Path) -> None:
    from shared.fast.build import build_policy_fast
    from shared.policy_store import PolicyStoreError, load_orientations

    fast = build_policy_fast(LAY, ModelParams())
    path = tmp_path / "t.aislpol"
    save_tables(path, fast, "k", ModelParams())
    got = load_orientations(path, expect_key="k")
    assert got.goal_ids == fast.goal_ids
    assert np.array_equal(got.theta_goal, fast.theta_goal)
    assert got.region_box is not None and np.array_equal(got.region_box, fast.region_box)
    with pytest.raises(PolicyStoreError, match="not other"):
        load_orientations(path, expect_key="other")
    data = path.read_bytes()
    path.write_bytes(data[:-100])
    with pytest.raises(PolicyStoreError, match="checksum"):
        load_orientations(path, expect_key="k")
    tampered = bytearray(data)
    tampered[len(data) // 2] ^= 1
    path.write_bytes(bytes(tampered))
    with pytest.raises(PolicyStoreError, match="checksum"):
        load_orientations(path, expect_key="k")


def test_find_verifies_a_file_without_decoding_it(tmp_path: Path) -> None:
    cache = PolicyCache(tmp_path)
    assert cache.find(LAY, ModelParams()) is None
    built = cache.get_or_build(LAY, ModelParams(), lambda lay, params: build_policy(lay, params))
    found = cache.find(LAY, ModelParams())
    assert found is not None and (found.key, found.path) == (built.key, built.path)
    assert (found.iterations, found.nbytes) == (built.tables.iterations, built.nbytes)
    assert cache.find(LAY, ModelParams(gamma=0.99)) is None  # another key: not there
    data = built.path.read_bytes()
    built.path.write_bytes(data[:100] + bytes([data[100] ^ 1]) + data[101:])
    assert cache.find(LAY, ModelParams()) is None  # fails its checksum


def _decisions_kept_by_arrays(q: np.ndarray, q32: np.ndarray) -> bool:
    """The rule of ``decisions_kept`` written over whole arrays (numpy), as a reference."""
    from shared.core.actions import Action
    from shared.policy_store import OBS_TOL, TIE_REL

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


@pytest.mark.parametrize("seed", range(40))
def test_decisions_kept_follows_its_rule(seed: int) -> None:
    """The compiled check against the rule over whole arrays, on gains rounded, nudged by
    amounts around each tolerance, with ties and with actions equal to ``stay``."""
    from shared.policy_store import decisions_kept

    rng = np.random.default_rng(seed)
    q = -rng.uniform(0.0, 400.0, size=(300, 7))
    q[rng.random(300) < 0.2, 3] = q[rng.random(300) < 0.2, 6].mean()  # some ties with stay
    q[::7, 1] = q[::7, 0]  # exact ties for the best
    scale = rng.choice([0.0, 1e-9, 1e-7, 1e-5, 1e-3, 1.0])
    nudged = q + scale * rng.standard_normal(q.shape) * (rng.random(q.shape) < 0.05)
    for q32 in (q.astype(np.float32).astype(np.float64), nudged):
        assert decisions_kept(q, q32) == _decisions_kept_by_arrays(q, q32)
