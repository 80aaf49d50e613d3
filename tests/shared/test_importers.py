"""Map importers: Moving AI ``.map``, ROS ``map.yaml`` + PGM/PNG, goal CSVs (files in tmp_path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shared.core.layout import format_grid
from shared.core.motion import pose_cell
from shared.importers import LayoutImportError, import_layout
from shared.importers.goals import GoalPoint, nearest_free_cell, parse_goals_csv, place_goals
from shared.importers.movingai import MovingAiMapError, parse_movingai_map
from shared.importers.rosmap import downsample_free, parse_pgm, read_map_image
from shared.layout_file import load_layout, save_layout

# 6 x 4, first text row = north. Free: . G S; blocked: @ O T W.
MAP_ROWS = ["TTTTTT", "T.G.@T", "TS.O.T", "TW...T"]


def write_map(path: Path, rows: list[str], height: int | None = None) -> Path:
    h = len(rows) if height is None else height
    width = len(rows[0])
    path.write_text(f"type octile\nheight {h}\nwidth {width}\nmap\n" + "\n".join(rows) + "\n")
    return path


def write_goals(path: Path, rows: list[tuple[str, float, float]]) -> Path:
    path.write_text("id,x_m,y_m\n" + "".join(f"{i},{x},{y}\n" for i, x, y in rows))
    return path


def write_pgm(path: Path, image: np.ndarray, plain: bool = False) -> Path:
    """``image``: (H, W) uint8, first row = top (north) row."""
    h, w = image.shape
    if plain:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in image)
        path.write_text(f"P2\n# a comment\n{w} {h}\n255\n{body}\n")
    else:
        path.write_bytes(f"P5\n# a comment\n{w} {h}\n255\n".encode() + image.tobytes())
    return path


def write_yaml(path: Path, image: str, **overrides: object) -> Path:
    keys: dict[str, object] = {
        "image": image,
        "resolution": 0.1,
        "origin": "[0.0, 0.0, 0.0]",
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    keys.update(overrides)
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    return path


# -- Moving AI ----------------------------------------------------------------------------------


def test_movingai_first_row_is_north_and_chars_map() -> None:
    free = parse_movingai_map("type octile\nheight 4\nwidth 6\nmap\n" + "\n".join(MAP_ROWS))
    assert free.shape == (4, 6)
    assert free[0].tolist() == [False, False, True, True, True, False]  # last text row
    assert free[2, 2] and free[1, 1]  # 'G' and 'S'
    assert not free[3].any()  # the first text row is the northern wall


def test_movingai_round_trip_through_layout_json(tmp_path: Path) -> None:
    src = write_map(tmp_path / "tiny.map", MAP_ROWS)
    goals = write_goals(tmp_path / "g.csv", [("a", 1.5, 2.5), ("b", 4.2, 0.9)])
    result = import_layout(src, goals)
    out = tmp_path / "tiny.json"
    save_layout(result.layout, out)
    lay = load_layout(out).layout
    assert (lay.name, lay.cell_size_m, lay.origin_m) == ("tiny", 1.0, (0.0, 0.0))
    for r, text_row in enumerate(MAP_ROWS):
        y = len(MAP_ROWS) - 1 - r
        for x, ch in enumerate(text_row):
            assert lay.is_free(x, y) == (ch in ".GS"), (x, y, ch)
    assert [(g.id, g.cell) for g in lay.goals] == [("a", (1, 2)), ("b", (4, 0))]
    assert result.snaps == ()


def test_movingai_cell_size_scales_but_keeps_one_char_per_cell(tmp_path: Path) -> None:
    src = write_map(tmp_path / "tiny.map", MAP_ROWS)
    goals = write_goals(tmp_path / "g.csv", [("a", 0.75, 1.25)])
    lay = import_layout(src, goals, cell_size_m=0.5, name="half").layout
    assert (lay.width, lay.height, lay.cell_size_m, lay.name) == (6, 4, 0.5, "half")
    assert lay.goals[0].cell == (1, 2)
    assert format_grid(lay.free) == [
        row.translate(str.maketrans("GS@OTW", "..####")) for row in MAP_ROWS
    ]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("type octile\nwidth 3\nheight 1\nmap\n...\n", "expected a 'height' header"),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n", "height 2 but 1 rows"),
        ("type octile\nheight 1\nwidth 3\nmap\n..\n", ":5: row has 2 characters"),
        ("type octile\nheight 1\nwidth 3\nmap\n.x.\n", "column 2: unknown map character 'x'"),
        ("type octile\nheight zero\nwidth 3\nmap\n...\n", "height must be a positive integer"),
        ("type octile\n", "header is incomplete"),
    ],
)
def test_movingai_errors_name_the_problem(text: str, match: str) -> None:
    with pytest.raises(MovingAiMapError, match=match):
        parse_movingai_map(text, "bad.map")


def test_movingai_no_free_cells_is_an_error(tmp_path: Path) -> None:
    src = write_map(tmp_path / "solid.map", ["TT", "TT"])
    goals = write_goals(tmp_path / "g.csv", [("a", 0.5, 0.5)])
    with pytest.raises(LayoutImportError, match=r"solid\.map: the map has no free cells"):
        import_layout(src, goals)


# -- ROS map_server -----------------------------------------------------------------------------


def one_free_cell_image(free_value: int, blocked_value: int) -> np.ndarray:
    """20 x 15 px; with 5 px cells only cell (2, 1) is free (plus 1 px row/col beyond cells)."""
    img = np.full((16, 21), blocked_value, dtype=np.uint8)
    # cell (2, 1): columns 10..14, rows 5..9 from the south = image rows 16-1-9 .. 16-1-5
    img[6:11, 10:15] = free_value
    img[0, :] = free_value  # the northern-most row lies beyond the last whole cell: dropped
    img[:, 20] = free_value  # so does the eastern-most column
    return img


@pytest.mark.parametrize(("negate", "free_v", "blocked_v"), [(0, 254, 0), (1, 0, 254)])
def test_ros_map_negate_origin_and_pose_to_cell(
    tmp_path: Path, negate: int, free_v: int, blocked_v: int
) -> None:
    write_pgm(tmp_path / "m.pgm", one_free_cell_image(free_v, blocked_v))
    src = write_yaml(tmp_path / "map.yaml", "m.pgm", origin="[-2.0, 3.0, 0.0]", negate=negate)
    # centre of cell (2, 1) in the map frame: x = -2 + 2.5 * 0.5, y = 3 + 1.5 * 0.5
    goals = write_goals(tmp_path / "g.csv", [("g", -0.75, 3.75)])
    lay = import_layout(src, goals, cell_size_m=0.5).layout
    assert (lay.width, lay.height) == (4, 3)
    assert lay.origin_m == (-2.0, 3.0)
    assert lay.cell_size_m == 0.5
    assert np.argwhere(lay.free).tolist() == [[1, 2]]  # [y, x]
    assert lay.goals[0].cell == (2, 1)
    assert pose_cell(lay, -0.75, 3.75) == (2, 1)
    assert pose_cell(lay, -1.01, 3.51) == (1, 1)


def test_ros_map_default_cell_is_one_pixel_and_unknown_is_not_free(tmp_path: Path) -> None:
    # top row: free, unknown grey (205), occupied; bottom row: free, free, free
    img = np.array([[254, 205, 0], [255, 254, 250]], dtype=np.uint8)
    write_pgm(tmp_path / "m.pgm", img, plain=True)
    src = write_yaml(tmp_path / "map.yaml", "m.pgm", resolution=0.05, mode="trinary")
    goals = write_goals(tmp_path / "g.csv", [("g", 0.01, 0.06)])
    lay = import_layout(src, goals).layout
    assert lay.cell_size_m == 0.05
    assert format_grid(lay.free) == [".##", "..."]


def test_free_fraction_decides_mixed_cells() -> None:
    free_px = np.ones((4, 4), dtype=bool)
    free_px[0, 0] = False  # 2 x 2 cells: cell (0, 0) is 3/4 free
    free_px[2, 2:4] = False  # cell (1, 1) is 2/4 free; the 4 x 4 cell is 13/16 free
    assert downsample_free(free_px, 2, 0.9).tolist() == [[False, True], [True, False]]
    assert downsample_free(free_px, 2, 0.75).tolist() == [[True, True], [True, False]]
    assert downsample_free(free_px, 2, 0.5).tolist() == [[True, True], [True, True]]
    assert downsample_free(free_px, 4, 0.8).tolist() == [[True]]
    assert downsample_free(free_px, 4, 0.9).tolist() == [[False]]
    assert downsample_free(free_px[:3, :3], 2, 0.9).shape == (1, 1)  # partial cells dropped


def test_png_image_through_pillow(tmp_path: Path) -> None:
    rgb = np.zeros((2, 2, 3), dtype=np.uint8)
    rgb[1, :] = 255  # bottom row white = free
    Image.fromarray(rgb, "RGB").save(tmp_path / "m.png")
    src = write_yaml(tmp_path / "map.yaml", "m.png", resolution=1.0)
    goals = write_goals(tmp_path / "g.csv", [("g", 1.5, 0.5)])
    assert format_grid(import_layout(src, goals).layout.free) == ["##", ".."]
    assert read_map_image(tmp_path / "m.png").tolist() == [[0.0, 0.0], [255.0, 255.0]]


def test_raw_mode_reads_percent(tmp_path: Path) -> None:
    img = np.array([[0, 10, 100, 255]], dtype=np.uint8)
    write_pgm(tmp_path / "m.pgm", img)
    src = write_yaml(tmp_path / "map.yaml", "m.pgm", mode="raw")
    goals = write_goals(tmp_path / "g.csv", [("g", 0.05, 0.05)])
    assert format_grid(import_layout(src, goals).layout.free) == ["..##"]


def test_pgm_16_bit_and_truncated() -> None:
    data = b"P5 2 1 65535\n" + np.array([0, 65535], dtype=">u2").tobytes()
    assert parse_pgm(data).tolist() == [[0.0, 255.0]]
    with pytest.raises(ValueError, match=r"x\.pgm: PGM pixel data is truncated"):
        parse_pgm(b"P5 2 2 255\n\x00\x00", "x.pgm")
    with pytest.raises(ValueError, match="not a PGM image"):
        parse_pgm(b"P6 1 1 255\n\x00\x00\x00", "x.pgm")


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"origin": "[0.0, 0.0, 0.5]"}, "rotated maps are not supported"),
        ({"free_thresh": None}, "missing key.*free_thresh"),
        ({"resolution": "abc"}, "'resolution' must be a number"),
        ({"mode": "fancy"}, "'mode' must be one of"),
        ({"negate": 2}, "'negate' must be 0 or 1"),
        ({"origin": "[1.0, 2.0]"}, "'origin' must be a list"),
        ({"image": "missing.pgm"}, r"missing\.pgm: cannot read map image"),
    ],
)
def test_ros_yaml_errors_name_the_file(
    tmp_path: Path, overrides: dict[str, object], match: str
) -> None:
    write_pgm(tmp_path / "m.pgm", np.full((2, 2), 254, dtype=np.uint8))
    image = str(overrides.pop("image", "m.pgm"))
    src = write_yaml(tmp_path / "map.yaml", image, **overrides)
    goals = write_goals(tmp_path / "g.csv", [("g", 0.05, 0.05)])
    with pytest.raises(LayoutImportError, match=match) as info:
        import_layout(src, goals)
    assert ".yaml" in str(info.value) or ".pgm" in str(info.value)


def test_ros_cell_size_must_be_whole_multiple(tmp_path: Path) -> None:
    write_pgm(tmp_path / "m.pgm", np.full((4, 4), 254, dtype=np.uint8))
    src = write_yaml(tmp_path / "map.yaml", "m.pgm")
    goals = write_goals(tmp_path / "g.csv", [("g", 0.05, 0.05)])
    with pytest.raises(LayoutImportError, match="not a whole multiple of the map resolution"):
        import_layout(src, goals, cell_size_m=0.25)
    with pytest.raises(LayoutImportError, match="free fraction must be in"):
        import_layout(src, goals, free_fraction=1.5)


def test_unreadable_image_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "m.png").write_bytes(b"not an image")
    src = write_yaml(tmp_path / "map.yaml", "m.png")
    goals = write_goals(tmp_path / "g.csv", [("g", 0.05, 0.05)])
    with pytest.raises(LayoutImportError, match=r"m\.png: cannot read map image"):
        import_layout(src, goals)


# -- goals --------------------------------------------------------------------------------------


def test_nearest_free_cell_breaks_ties_by_smallest_y_then_x() -> None:
    free = np.zeros((3, 3), dtype=bool)
    free[0, 1] = free[1, 0] = free[1, 2] = free[2, 1] = True  # all at distance 1 from (1, 1)
    assert nearest_free_cell(free, (1, 1)) == (1, 0)
    free[0, 1] = False
    assert nearest_free_cell(free, (1, 1)) == (0, 1)
    assert nearest_free_cell(free, (2, 1)) == (2, 1)


def test_blocked_goal_is_snapped_with_distance_in_metres() -> None:
    free = np.zeros((3, 4), dtype=bool)
    free[2, 3] = True
    goals, snaps = place_goals([GoalPoint("g", 0.1, 0.1)], free, 0.5, (0.0, 0.0))
    assert goals[0].cell == (3, 2)
    assert snaps[0].from_cell == (0, 0) and snaps[0].to_cell == (3, 2)
    assert snaps[0].distance_m == pytest.approx(0.5 * np.hypot(3, 2))


def test_goal_off_the_map_is_an_error(tmp_path: Path) -> None:
    src = write_map(tmp_path / "tiny.map", MAP_ROWS)
    goals = write_goals(tmp_path / "g.csv", [("a", 1.5, 1.5), ("far", 6.0, 1.0)])
    with pytest.raises(LayoutImportError, match=r"g\.csv:3: goal 'far' at \(6, 1\) m is off"):
        import_layout(src, goals)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name,x,y\na,1,2\n", "header lacks column"),
        ("id,x_m,y_m\na,1\n", ":2: row does not have the header's columns"),
        ("id,x_m,y_m\na,1,2,3\n", ":2: row does not have the header's columns"),
        ("id,x_m,y_m\na,one,2\n", ":2: column 'x_m' is not a number: 'one'"),
        ("id,x_m,y_m\na,1,nan\n", "not finite"),
        ("id,x_m,y_m\n,1,2\n", "goal id is empty"),
        ("id,x_m,y_m\na,1,2\na,3,4\n", ":3: duplicate goal id 'a' \\(first on line 2\\)"),
        ("id,x_m,y_m\n", "no goals"),
    ],
)
def test_goal_csv_errors(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        parse_goals_csv(text, "goals.csv")
    assert "goals.csv" in str(info.value)


def test_goal_csv_extra_columns_and_spaces() -> None:
    pts = parse_goals_csv("id, x_m, y_m, note\nG1, 1.5, -2, near door\n")
    assert pts == [GoalPoint("G1", 1.5, -2.0, 2)]


def test_reserved_goal_id_is_reported_with_the_goals_file(tmp_path: Path) -> None:
    src = write_map(tmp_path / "tiny.map", MAP_ROWS)
    goals = write_goals(tmp_path / "g.csv", [("unknown", 1.5, 1.5)])
    with pytest.raises(LayoutImportError, match=r"g\.csv: goal id 'unknown' is reserved"):
        import_layout(src, goals)


def test_unknown_suffix_and_free_fraction_for_movingai(tmp_path: Path) -> None:
    goals = write_goals(tmp_path / "g.csv", [("a", 1.5, 1.5)])
    (tmp_path / "m.txt").write_text("")
    with pytest.raises(LayoutImportError, match=r"unknown map format '\.txt'"):
        import_layout(tmp_path / "m.txt", goals)
    src = write_map(tmp_path / "tiny.map", MAP_ROWS)
    with pytest.raises(LayoutImportError, match="free fraction applies to ROS maps only"):
        import_layout(src, goals, free_fraction=0.5)
