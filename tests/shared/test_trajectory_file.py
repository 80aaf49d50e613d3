from pathlib import Path

import pytest

from shared.trajectory_file import TrajectoryFileError, read_trajectory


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
