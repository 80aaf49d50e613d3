"""``aislesight layout import`` / ``generate`` run as a subprocess on files in tmp_path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from shared.core.generator import movingai_like_warehouse
from shared.core.layout import format_grid
from shared.layout_file import RECOMMENDED_PROFILE, load_layout

REPO = Path(__file__).resolve().parents[2]
MAP_ROWS = ["@@@@@", "@...@", "@.T.@", "@@@@@"]


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "layout", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def write_map(path: Path) -> Path:
    head = f"type octile\nheight {len(MAP_ROWS)}\nwidth {len(MAP_ROWS[0])}\nmap\n"
    path.write_text(head + "\n".join(MAP_ROWS) + "\n")
    return path


def write_goals(path: Path, text: str) -> Path:
    path.write_text("id,x_m,y_m\n" + text)
    return path


def write_ros_map(tmp_path: Path) -> Path:
    """4 x 2 px of 0.25 m with negate 1 (black = free), origin (10, -5): 2 x 1 cells of 0.5 m."""
    img = np.zeros((2, 4), dtype=np.uint8)
    img[:, 2:] = 255  # the eastern cell is occupied
    (tmp_path / "floor.pgm").write_bytes(b"P5\n4 2\n255\n" + img.tobytes())
    yaml = tmp_path / "map.yaml"
    yaml.write_text(
        "image: floor.pgm\nresolution: 0.25\norigin: [10.0, -5.0, 0.0]\nnegate: 1\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return yaml


def test_import_movingai_writes_layout_json(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    goals = write_goals(tmp_path / "g.csv", "a,1.5,1.5\nb,3.9,2.2\n")
    res = cli("import", write_map(tmp_path / "w.map"), "--goals", goals, "-o", out)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    doc = json.loads(out.read_text())
    assert doc["name"] == "w"
    assert doc["cell_size_m"] == 1.0
    assert doc["origin_m"] == [0.0, 0.0]
    assert doc["grid"] == ["#####", "#...#", "#.#.#", "#####"]
    assert doc["goals"] == [{"id": "a", "cell": [1, 1]}, {"id": "b", "cell": [3, 2]}]
    assert "wrote" in res.stdout and "5x4 cells" in res.stdout
    assert doc["model"] == {"profile": RECOMMENDED_PROFILE}  # the measured best, visibly
    assert f"model profile {RECOMMENDED_PROFILE!r}" in res.stdout


def test_import_ros_map_snaps_goal_and_warns(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    goals = write_goals(tmp_path / "g.csv", "desk,10.8,-4.9\n")  # in the occupied cell (1, 0)
    res = cli(
        "import", write_ros_map(tmp_path), "--goals", goals, "--cell-size", "0.5",
        "--name", "lab", "-o", out,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "warning: goal 'desk' at (10.800, -4.900) m lies in blocked cell (1, 0)" in res.stderr
    assert "moved 0.50 m to free cell (0, 0)" in res.stderr
    lay = load_layout(out).layout
    assert (lay.name, lay.cell_size_m, lay.origin_m) == ("lab", 0.5, (10.0, -5.0))
    assert format_grid(lay.free) == [".#"]
    assert lay.goals[0].cell == (0, 0)


def test_import_errors_exit_2_with_the_file_named(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    src = write_map(tmp_path / "w.map")
    off = write_goals(tmp_path / "off.csv", "a,1.5,1.5\nfar,-0.5,1.0\n")
    res = cli("import", src, "--goals", off, "-o", out)
    assert res.returncode == 2
    assert "off.csv:3: goal 'far'" in res.stderr and "off the map" in res.stderr
    bad = write_goals(tmp_path / "bad.csv", "a,x,1\n")
    res = cli("import", src, "--goals", bad, "-o", out)
    assert res.returncode == 2
    assert "bad.csv:2: column 'x_m' is not a number" in res.stderr
    res = cli("import", tmp_path / "nothing.yaml", "--goals", bad, "-o", out)
    assert res.returncode == 2
    assert "nothing.yaml: cannot read map yaml" in res.stderr
    ros = write_ros_map(tmp_path)
    res = cli("import", ros, "--goals", off, "--cell-size", "0.3", "-o", out)
    assert res.returncode == 2
    assert "map.yaml: cell size 0.3 m is not a whole multiple" in res.stderr
    assert not out.exists()


def test_import_requires_goals_and_output(tmp_path: Path) -> None:
    res = cli("import", write_map(tmp_path / "w.map"))
    assert res.returncode == 2
    assert "--goals" in res.stderr


def test_generate_default_is_the_movingai_like_preset(tmp_path: Path) -> None:
    out = tmp_path / "gen.json"
    res = cli("generate", "-o", out)
    assert res.returncode == 0, res.stderr
    lay = load_layout(out).layout
    ref = movingai_like_warehouse(n_goals=10, seed=0)
    assert lay.fingerprint() == ref.fingerprint()
    assert lay.name == "warehouse-10-20-10-2-1"
    assert load_layout(out).profile == RECOMMENDED_PROFILE
    res = cli("generate", "--profile", "paper", "-o", out)
    assert res.returncode == 0 and json.loads(out.read_text())["model"] == {"profile": "paper"}
    res = cli("generate", "--goals", "0", "-o", out)
    assert res.returncode == 2
    assert "n_goals must be between 1 and" in res.stderr
