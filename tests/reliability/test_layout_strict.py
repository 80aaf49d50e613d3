"""The layout reader is as strict as ``docs/layout.schema.json``: for every mutated document
(a table of hand-picked ones, then hypothesis' replacements of any value), the reader's
document stage (:func:`~shared.layout_file.parse_layout_doc`) accepts exactly what the JSON
schema accepts, and a refusal names the field."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.layout_file import LayoutFileError, parse_layout_doc, parse_layout_json
from tests.integration.support import ROOT

jsonschema = pytest.importorskip("jsonschema", reason="the jsonschema package is not installed")

SCHEMA = json.loads((ROOT / "docs" / "layout.schema.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)
BASE: dict[str, Any] = {
    "name": "aisle-3", "cell_size_m": 1.0, "origin_m": [0.0, 0.0],
    "grid": ["....", ".##.", "...."],
    "goals": [{"id": "north", "cell": [1, 2]}, {"id": "south", "cell": [2, 0]}],
    "model": {"profile": "paper", "gamma": 0.999, "eps_r": 3.0, "fov_deg": 120,
              "connectivity": 4, "hmm": {"window": 5}, "tracking": {"stay_after_s": 1.0}},
}  # fmt: skip
MISSING = object()


def mutated(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    """BASE with the value at ``path`` replaced (removed when ``value`` is MISSING)."""
    doc = copy.deepcopy(BASE)
    parent = doc
    for part in path[:-1]:
        parent = parent[part]
    if value is MISSING:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


def reader_accepts(doc: Any) -> tuple[bool, str]:
    try:
        parse_layout_doc(json.dumps(doc), "site.json")
    except LayoutFileError as exc:
        return False, str(exc)
    return True, ""


TABLE: list[tuple[tuple[Any, ...], Any]] = [
    (("cell_size_m",), "1"), (("cell_size_m",), 1), (("cell_size_m",), True),
    (("cell_size_m",), None), (("cell_size_m",), 0), (("cell_size_m",), -0.5),
    (("cell_size_m",), [1.0]), (("cell_size_m",), MISSING),
    (("origin_m",), [0, 0]), (("origin_m",), ["0", 0]), (("origin_m",), [0.0, 0.0, 0.0]),
    (("origin_m",), [0.0]), (("origin_m",), {"x": 0}),
    (("name",), 3), (("name",), ""), (("name",), MISSING),
    (("grid",), []), (("grid",), "...."), (("grid", 0), 4),
    (("goals",), []), (("goals", 0, "cell"), [1.0, 2]), (("goals", 0, "cell"), [1.5, 2]),
    (("goals", 0, "cell"), ["1", 2]), (("goals", 0, "cell"), [True, 2]),
    (("goals", 0, "cell"), [1, 2, 3]), (("goals", 0, "id"), ""), (("goals", 0, "id"), 7),
    (("goals", 0, "extra"), 1),
    (("model",), None), (("model",), "paper"), (("model", "profile"), "fast"),
    (("model", "gamma"), "0.9"), (("model", "fov_deg"), 120.0), (("model", "fov_deg"), "120"),
    (("model", "connectivity"), 8), (("model", "connectivity"), 6),
    (("model", "connectivity"), 4.0), (("model", "connectivity"), "4"),
    (("model", "hmm", "window"), 5.5), (("model", "hmm", "window"), False),
    (("model", "tracking", "stay_after_s"), False), (("model", "unknown"), 1),
    (("model", "hmm", "unknown"), 1), (("extra_top_level",), {"kept": "ignored"}),
]  # fmt: skip
"""Mutations of BASE: type changes, ranges, shapes, missing and unknown keys."""


@pytest.mark.parametrize(("path", "value"), TABLE, ids=lambda v: repr(v)[:30])
def test_the_reader_and_the_schema_agree_on_each_mutation(
    path: tuple[Any, ...], value: Any
) -> None:
    doc = mutated(path, value)
    accepted, message = reader_accepts(doc)
    assert accepted == VALIDATOR.is_valid(doc), (doc, message)
    if not accepted:
        field = ".".join(str(p) for p in path)
        named = field if value is not MISSING else path[-1]
        assert message.startswith("site.json: ") and str(named) in message, message


def test_a_number_given_as_a_string_is_refused_naming_the_field() -> None:
    with pytest.raises(
        LayoutFileError, match=r"site\.json: cell_size_m: Input should be a valid number"
    ):
        parse_layout_json(json.dumps(mutated(("cell_size_m",), "1")), "site.json")


def leaf_paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value in a decoded JSON document (containers included)."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += leaf_paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += leaf_paths(v, (*prefix, i))
    return out


JSON_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=False, allow_infinity=False, width=64), st.text(max_size=8),
)  # fmt: skip
JSON_VALUES = st.recursive(
    JSON_SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)


@given(path=st.sampled_from(leaf_paths(BASE)), value=JSON_VALUES)
def test_the_reader_and_the_schema_agree_on_any_replaced_value(
    path: tuple[Any, ...], value: Any
) -> None:
    doc = mutated(path, value)
    accepted, message = reader_accepts(doc)
    assert accepted == VALIDATOR.is_valid(doc), (doc, message)
