import json
from dataclasses import fields
from pathlib import Path

import pytest

from shared.core.layout import Goal, Layout, parse_grid
from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.docstrings import attribute_docs
from shared.layout_file import (
    LayoutFileError,
    layout_json_schema,
    load_layout,
    parse_layout_json,
    save_layout,
)

ROOT = Path(__file__).resolve().parents[2]


def test_round_trip(tmp_path: Path) -> None:
    lay = Layout("rt", parse_grid(["..#", "..."]), (Goal("a", (2, 0)),), 0.5, (3.0, -1.0))
    save_layout(lay, tmp_path / "l.json")
    back = load_layout(tmp_path / "l.json").layout
    assert (back.free == lay.free).all()
    assert back.goals == lay.goals
    assert back.cell_size_m == 0.5 and back.origin_m == (3.0, -1.0)


def test_model_section_sets_parameters() -> None:
    doc = {
        "name": "m",
        "grid": ["..."],
        "goals": [{"id": "a", "cell": [0, 0]}],
        "model": {
            "gamma": 0.9,
            "fov_deg": 90,
            "hmm": {"window": 4},
            "tracking": {"stay_after_s": 2.0},
        },
    }
    loaded = parse_layout_json(json.dumps(doc))
    assert loaded.model.gamma == 0.9 and loaded.model.fov_deg == 90
    assert loaded.hmm.window == 4 and loaded.tracking.stay_after_s == 2.0
    assert loaded.model.eps_r == 3.0  # default kept


def test_layout_file_selects_the_model_extensions() -> None:
    doc = {"name": "x", "grid": [".."], "goals": [{"id": "a", "cell": [0, 0]}],
           "model": {"hmm": {"inference": "forward", "stay_holds_belief": True, "window": 8},
                     "tracking": {"heading_hysteresis_deg": 20.0}}}  # fmt: skip
    loaded = parse_layout_json(json.dumps(doc))
    assert loaded.hmm.inference == "forward" and loaded.hmm.stay_holds_belief
    assert loaded.hmm.window == 8 and loaded.tracking.heading_hysteresis_deg == 20.0
    assert parse_layout_json(json.dumps({**doc, "model": {}})).hmm.inference == "viterbi"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{not json", "not valid JSON"),
        ('{"grid": ["."], "goals": [{"id": "a", "cell": [0, 0]}]}', "name: Field required"),
        (
            '{"name": "x", "grid": ["."], "goals": [{"id": "a", "cell": [0, 0]}], '
            '"model": {"gama": 0.9}}',
            "model.gama: Extra inputs are not permitted",
        ),
        (
            '{"name": "x", "grid": [".", ".."], "goals": [{"id": "a", "cell": [0, 0]}]}',
            "grid row 2 has 2 columns",
        ),
        ('{"name": "x", "grid": [".."], "goals": [{"id": "a", "cell": [5, 0]}]}', "off the"),
        (
            '{"name": "x", "grid": [".."], "goals": [{"id": "a", "cell": [0, 0]}], '
            '"model": {"gamma": 1.5}}',
            "gamma must be in (0, 1)",
        ),
        (
            '{"name": "x", "grid": [".."], "goals": [{"id": "a", "cell": [0, 0]}], '
            '"model": {"hmm": {"inference": "smoothing"}}}',
            "model.hmm.inference",
        ),
    ],
)
def test_layout_errors_name_the_problem(text: str, needle: str) -> None:
    with pytest.raises(LayoutFileError) as err:
        parse_layout_json(text, "site.json")
    assert str(err.value).startswith("site.json: ")
    assert needle in str(err.value)


def test_committed_schema_is_current() -> None:
    committed = json.loads((ROOT / "docs" / "layout.schema.json").read_text())
    assert committed == layout_json_schema(), (
        "docs/layout.schema.json is out of date; regenerate it with: python -c 'import json; "
        "from shared.layout_file import layout_json_schema as s; "
        'open("docs/layout.schema.json", "w").write(json.dumps(s(), indent=2, '
        "ensure_ascii=False) + chr(10))'"
    )


@pytest.mark.parametrize(
    ("record", "section"),
    [(ModelParams, "ModelSection"), (HmmParams, "HmmSection"), (TrackingParams, "TrackingSection")],
)
def test_the_model_section_is_the_parameter_records(record: type, section: str) -> None:
    """Every key of the ``model`` section is a field of a parameter record, with its default
    and its docstring's description (``goal_reward`` is not a key of the file)."""
    props = layout_json_schema()["$defs"][section]["properties"]
    own = {"ModelSection": {"profile", "hmm", "tracking"}}.get(section, set())
    keys = [f.name for f in fields(record) if f.name != "goal_reward"]
    assert [k for k in props if k not in own] == keys
    for f in fields(record):
        if f.name in keys:
            assert props[f.name]["default"] == f.default, f.name
            assert props[f.name]["description"] == attribute_docs(record)[f.name], f.name
    assert attribute_docs(HmmParams)["goal_stay"] == "P(goal -> same goal) (paper: 0.8)."


def test_choices_and_types_come_from_the_records() -> None:
    defs = layout_json_schema()["$defs"]
    assert defs["ModelSection"]["properties"]["connectivity"]["enum"] == [4, 8]
    assert defs["HmmSection"]["properties"]["inference"]["enum"] == [
        "viterbi", "forward", "planning",
    ]  # fmt: skip
    assert defs["HmmSection"]["properties"]["window"]["type"] == "integer"
    assert defs["HmmSection"]["properties"]["stay_holds_belief"]["type"] == "boolean"
    doc = {"name": "x", "grid": [".."], "goals": [{"id": "a", "cell": [0, 0]}]}
    for model, needle in [
        ({"connectivity": 6}, "model.connectivity: Input should be 4 or 8"),
        ({"goal_reward": 1.0}, "model.goal_reward: Extra inputs are not permitted"),
        ({"hmm": {"window": 2.5}}, "model.hmm.window: Input should be a valid integer"),
        ({"tracking": {"stay_after_s": "x"}}, "model.tracking.stay_after_s: Input should be"),
    ]:
        with pytest.raises(LayoutFileError) as err:
            parse_layout_json(json.dumps({**doc, "model": model}))
        assert needle in str(err.value)
    loaded = parse_layout_json(json.dumps(doc))
    assert (loaded.model, loaded.hmm, loaded.tracking) == (
        ModelParams(), HmmParams(), TrackingParams(),
    )  # fmt: skip
