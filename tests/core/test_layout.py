import numpy as np
import pytest

from shared.core.layout import Goal, Layout, format_grid, neighbour_table, parse_grid
from tests.helpers import layout_from_rows


def test_first_text_row_is_north() -> None:
    free = parse_grid(["#..", "..."])
    assert free.shape == (2, 3)
    assert not free[1, 0]  # row y=1 (north), column x=0
    assert free[0, 0]


def test_format_grid_round_trip() -> None:
    rows = ["#..#", "....", ".##."]
    assert format_grid(parse_grid(rows)) == rows


def test_parse_grid_rejects_ragged_and_unknown() -> None:
    with pytest.raises(ValueError, match="row 2 has 2 columns"):
        parse_grid(["...", ".."])
    with pytest.raises(ValueError, match="unknown character 'x'"):
        parse_grid(["..x"])


def test_state_indexing_round_trip() -> None:
    lay = layout_from_rows(["..#", "..."], {"a": (0, 0)})
    assert lay.n_cells == 5
    assert lay.n_states == 40
    for s in range(lay.n_states):
        assert lay.state_of(*lay.state_tuple(s)) == s
    assert lay.state_tuple(lay.state_of(1, 1, 5)) == (1, 1, 5)


def test_state_of_rejects_blocked_and_bad_heading() -> None:
    lay = layout_from_rows(["..#", "..."], {"a": (0, 0)})
    with pytest.raises(ValueError, match="not a free cell"):
        lay.state_of(2, 1, 0)
    with pytest.raises(ValueError, match="heading index 8"):
        lay.state_of(0, 0, 8)


@pytest.mark.parametrize(
    ("goals", "match"),
    [
        ((), "at least one goal"),
        ((Goal("a", (0, 0)), Goal("a", (1, 0))), "duplicate goal id"),
        ((Goal("a", (5, 0)),), "off the"),
        ((Goal("a", (2, 1)),), "is blocked"),
        ((Goal("unknown", (0, 0)),), "reserved"),
    ],
)
def test_layout_validation(goals: tuple[Goal, ...], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Layout("x", parse_grid(["..#", "..."]), goals)


def test_no_free_cells_rejected() -> None:
    with pytest.raises(ValueError, match="no free cells"):
        Layout("x", np.zeros((2, 2), bool), (Goal("a", (0, 0)),))


def test_neighbour_table_respects_racks_and_edges() -> None:
    lay = layout_from_rows([".#.", "..."], {"a": (0, 0)})
    nbr = neighbour_table(lay)
    c00 = lay.cell_index[0, 0]
    up, down, left, right = nbr[c00]
    assert lay.state_tuple(up * 8)[:2] == (0, 1)
    assert down == -1 and left == -1
    assert lay.state_tuple(right * 8)[:2] == (1, 0)
    c10 = lay.cell_index[0, 1]
    assert nbr[c10, 0] == -1  # (1, 1) is a rack


def test_grid_is_immutable_copy() -> None:
    free = parse_grid(["..", ".."])
    lay = Layout("x", free, (Goal("a", (0, 0)),))
    free[0, 0] = False
    assert lay.free[0, 0]
    with pytest.raises(ValueError):
        lay.free[0, 0] = False


def test_fingerprint_changes_with_geometry_and_goals() -> None:
    a = layout_from_rows(["...", "..."], {"a": (0, 0)})
    b = layout_from_rows(["..#", "..."], {"a": (0, 0)})
    c = layout_from_rows(["...", "..."], {"a": (1, 0)})
    assert len({a.fingerprint(), b.fingerprint(), c.fingerprint()}) == 3
    assert a.fingerprint() == layout_from_rows(["...", "..."], {"a": (0, 0)}).fingerprint()


def test_a_replaced_layout_derives_its_own_tables() -> None:
    """``dataclasses.replace`` makes a new layout: nothing derived from the old one (cells,
    neighbours, distances, lines of sight) may leak into it."""
    from dataclasses import replace

    from shared.core.planning import distance_fields, move_table
    from shared.core.visibility import los_matrix

    old = layout_from_rows(["....", "....", "...."], {"g": (0, 0)})
    for conn in (4, 8):  # fill every derived table of the old layout first
        distance_fields(old, conn)
        move_table(old, conn)
    los_matrix(old)
    new = replace(old, free=parse_grid(["....", ".##.", "...."]))
    fresh = layout_from_rows(["....", ".##.", "...."], {"g": (0, 0)})
    assert new.n_cells == fresh.n_cells == 10
    assert np.array_equal(new.cell_index, fresh.cell_index)
    assert np.array_equal(neighbour_table(new), neighbour_table(fresh))
    for conn in (4, 8):
        assert np.array_equal(distance_fields(new, conn), distance_fields(fresh, conn))
        assert np.array_equal(move_table(new, conn), move_table(fresh, conn))
    assert np.array_equal(los_matrix(new), los_matrix(fresh))
    assert distance_fields(old, 4).shape == (1, 12)  # the old layout keeps its own
