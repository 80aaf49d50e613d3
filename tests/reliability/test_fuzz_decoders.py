"""Regression tests of the decoders for what the fuzz test found: JSON nested deeper than the
parser's recursion limit, and integers too large for a float."""

from __future__ import annotations

import pytest

from services.policy_cache.registry import parse_registration
from shared.layout_file import LayoutFileError, parse_layout_json
from shared.wire import ActiveLayout, WireError, decode, decode_pose
from tests.reliability.hostile import nested, pose_body


@pytest.mark.parametrize("opener", ["[", "{"])
def test_json_nested_too_deeply_is_malformed_not_an_internal_error(opener: str) -> None:
    deep = nested(200_000, opener)
    for decoder in (decode_pose, lambda p: decode(ActiveLayout, p)):
        with pytest.raises(WireError) as exc:
            decoder(deep)
        assert exc.value.code == "malformed_json" and "nested too deeply" in exc.value.message
    with pytest.raises(LayoutFileError, match=r"lay\.json: not valid JSON: nested too deeply"):
        parse_layout_json(deep.decode(), "lay.json")
    with pytest.raises(LayoutFileError):
        parse_registration("x", deep.decode())


@pytest.mark.parametrize("number", ["1" + "0" * 400, "-" + "9" * 309, "1e400"])
def test_a_number_too_large_for_a_float_is_an_invalid_value(number: str) -> None:
    with pytest.raises(WireError) as exc:
        decode_pose(pose_body(1.0, number, 5.5, 0.0))
    assert exc.value.code == "invalid_value" and "x_m" in exc.value.message


def test_a_large_but_finite_integer_is_a_number() -> None:
    assert decode_pose(pose_body(1.0, "1" + "0" * 300, 5.5, 0.0)).x_m == 1e300
