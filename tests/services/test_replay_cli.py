"""``aislesight replay`` as a real process, on layouts written in the test."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from shared.core.layout import Goal, Layout, parse_grid
from shared.layout_file import save_layout

ROWS = ["........", ".##..##.", "........", ".##..##.", "........"]


@pytest.fixture
def layout_file(tmp_path: Path) -> Path:
    lay = Layout("cli", parse_grid(ROWS), (Goal("north", (3, 4)), Goal("south", (7, 0))))
    path = tmp_path / "layout.json"
    save_layout(lay, path)
    return path


def write_csv(path: Path, rows: list[str], header: str = "t_s,x_m,y_m,heading_rad") -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def replay(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "replay", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


WALK = ["0.0,0.5,2.5,0.0", "1.0,1.5,2.5,0.0", "2.0,2.5,2.5,0.0", "3.0,3.5,2.5,", "4.0,3.5,2.5,"]


def test_one_json_object_per_step(layout_file: Path, tmp_path: Path) -> None:
    traj = write_csv(tmp_path / "t.csv", WALK)
    res = replay("--layout", str(layout_file), "--trajectory", str(traj))
    assert res.returncode == 0, res.stderr
    lines = [json.loads(x) for x in res.stdout.splitlines()]
    assert [x["action"] for x in lines] == ["right", "right", "right", "stay"]
    first = lines[0]
    required = {
        "step",
        "t_s",
        "cell",
        "heading",
        "next_cell",
        "next_heading",
        "action",
        "observation",
        "consistent",
        "probabilities",
        "most_likely",
    }
    assert required <= set(first)
    assert first["cell"] == [0, 2] and first["next_cell"] == [1, 2] and first["t_s"] == 0.0
    assert set(first["observation"]) == {"north", "south"}
    assert set(first["probabilities"]) == {"north", "south", "unknown", "irrational"}
    assert "worker" not in first
    assert [x["step"] for x in lines] == [1, 2, 3, 4]


def test_worker_column_tracks_each_worker_independently(layout_file: Path, tmp_path: Path) -> None:
    mixed = []
    for a, b in zip(
        WALK, ["0.0,7.5,4.5,4.71", "1.0,7.5,3.5,4.71", "2.0,7.5,2.5,4.71"], strict=False
    ):
        mixed += [f"amy,{a}", f"bob,{b}"]
    mixed += [f"amy,{r}" for r in WALK[3:]]
    traj = write_csv(tmp_path / "m.csv", mixed, "worker,t_s,x_m,y_m,heading_rad")
    res = replay("--layout", str(layout_file), "--trajectory", str(traj))
    assert res.returncode == 0, res.stderr
    lines = [json.loads(x) for x in res.stdout.splitlines()]
    amy = [x for x in lines if x["worker"] == "amy"]
    solo = replay(
        "--layout", str(layout_file), "--trajectory", str(write_csv(tmp_path / "a.csv", WALK))
    )
    assert [{k: v for k, v in x.items() if k != "worker"} for x in amy] == [
        json.loads(x) for x in solo.stdout.splitlines()
    ]
    assert [x["action"] for x in lines if x["worker"] == "bob"] == ["down", "down"]


def test_table_and_plot(layout_file: Path, tmp_path: Path) -> None:
    traj = write_csv(tmp_path / "t.csv", WALK)
    png = tmp_path / "plot.png"
    res = replay(
        "--layout",
        str(layout_file),
        "--trajectory",
        str(traj),
        "--format",
        "table",
        "--plot",
        str(png),
    )
    assert res.returncode == 0, res.stderr
    assert "P(north)" in res.stdout.splitlines()[0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("rows", "needle"),
    [
        (["0.0,0.5,2.5,0.0", "1.0,abc,2.5,0.0"], ":3: column 'x_m' is not a number"),
        (["0.0,0.5,2.5,0.0", "1.0,,2.5,0.0"], ":3: column 'x_m' is empty"),
        (
            ["0.0,0.5,2.5,0.0", "1.0,40.5,2.5,0.0"],
            ":3: worker 'worker': pose (40.500, 2.500) m is off",
        ),
        (
            ["0.0,0.5,2.5,0.0", "1.0,1.5,3.5,0.0"],
            ":3: worker 'worker': pose (1.500, 3.500) m is inside a rack",
        ),
        (["0.0,0.5,2.5,0.0", "0.0,0.5,2.5,0.0"], ":3: worker 'worker': t_s 0.0 is not after"),
    ],
)
def test_bad_rows_fail_naming_file_and_line(
    layout_file: Path, tmp_path: Path, rows: list[str], needle: str
) -> None:
    traj = write_csv(tmp_path / "bad.csv", rows)
    res = replay("--layout", str(layout_file), "--trajectory", str(traj))
    assert res.returncode != 0
    assert f"{traj}{needle}" in res.stderr


def test_skip_invalid_reports_and_continues(layout_file: Path, tmp_path: Path) -> None:
    traj = write_csv(tmp_path / "t.csv", [WALK[0], "0.5,40.0,2.5,0.0", *WALK[1:]])
    res = replay("--layout", str(layout_file), "--trajectory", str(traj), "--skip-invalid")
    assert res.returncode == 0
    assert f"{traj}:3:" in res.stderr and "off the map" in res.stderr
    assert len(res.stdout.splitlines()) == 4


def test_missing_files_and_bad_layout(layout_file: Path, tmp_path: Path) -> None:
    traj = write_csv(tmp_path / "t.csv", WALK)
    res = replay("--layout", str(tmp_path / "nope.json"), "--trajectory", str(traj))
    assert res.returncode == 2 and "nope.json: cannot read layout file" in res.stderr
    res = replay("--layout", str(layout_file), "--trajectory", str(tmp_path / "nope.csv"))
    assert res.returncode == 2 and "nope.csv: cannot read trajectory file" in res.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x", "grid": ["..", "#."], "goals": [{"id": "a", "cell": [0, 0]}]}')
    res = replay("--layout", str(bad), "--trajectory", str(traj))
    assert res.returncode == 2 and "goal 'a' cell (0, 0) is blocked" in res.stderr
    header = write_csv(tmp_path / "h.csv", WALK, "time,x,y")
    res = replay("--layout", str(layout_file), "--trajectory", str(header))
    assert res.returncode == 2 and "h.csv:1: header lacks column(s) t_s, x_m, y_m" in res.stderr


def test_tables_built_once_for_many_workers(
    layout_file: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import shared.fast.build as build_mod
    from services.cli.main import main

    calls = []
    real = build_mod.build_policy_fast

    def counting(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        return real(*args, **kwargs)

    # replay imports the builder when it runs (numba is not imported at start-up)
    monkeypatch.setattr(build_mod, "build_policy_fast", counting)
    rows = [f"w{i},{r}" for r in WALK for i in range(5)]
    traj = write_csv(tmp_path / "many.csv", rows, "worker,t_s,x_m,y_m,heading_rad")
    assert main(["replay", "--layout", str(layout_file), "--trajectory", str(traj)]) == 0
    assert len(calls) == 1
    assert len(capsys.readouterr().out.splitlines()) == 5 * 4


def test_the_services_run_from_the_one_entry_point(capsys: pytest.CaptureFixture[str]) -> None:
    from services.cli.main import main

    for name, prog in (("tracker", "services.tracker"), ("policy-cache", "services.policy_cache")):
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert prog in out and "--zenoh-connect" in out
