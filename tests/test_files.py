import json
from pathlib import Path

import pytest

from shared.core.layout import Goal, Layout, parse_grid
from shared.layout_file import (
    LayoutFileError,
    layout_json_schema,
    load_layout,
    parse_layout_json,
    save_layout,
)
from shared.trajectory_file import TrajectoryFileError, read_trajectory

ROOT = Path(__file__).resolve().parents[1]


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
    assert committed == layout_json_schema()


def test_trajectory_optional_heading_and_extra_columns(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("t_s, x_m ,y_m,heading_rad,speed\n0,1,2,,9\n1,1.5,2,0.5,9\n")
    rows = read_trajectory(path)
    assert [r.line for r in rows] == [2, 3]
    assert rows[0].pose.heading_rad is None and rows[1].pose.heading_rad == 0.5
    assert rows[0].worker == "worker"


def test_trajectory_rejects_non_finite_and_extra_fields(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("t_s,x_m,y_m\n0,nan,2\n")
    with pytest.raises(TrajectoryFileError, match=r"t.csv:2: column 'x_m' is not finite"):
        read_trajectory(path)
    path.write_text("t_s,x_m,y_m\n0,1,2,3\n")
    with pytest.raises(TrajectoryFileError, match=r"t.csv:2: more fields"):
        read_trajectory(path)
