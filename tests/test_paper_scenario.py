"""The paper's simulation (Section 4), replayed through the real command line."""

import io
import json
from collections.abc import Callable, Sequence
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import pytest

from examples.paper.narrative import CLAIMS
from services.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "examples" / "paper" / "layout.json"
TRAJECTORY = ROOT / "examples" / "paper" / "trajectory.csv"


@pytest.fixture(scope="module")
def steps() -> list[dict[str, Any]]:
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["replay", "--layout", str(LAYOUT), "--trajectory", str(TRAJECTORY)])
    assert code == 0
    return [json.loads(line) for line in out.getvalue().splitlines()]


@pytest.mark.parametrize("claim", CLAIMS, ids=lambda c: c.__name__)
def test_paper_claim(
    claim: Callable[[Sequence[dict[str, Any]]], list[str]], steps: list[dict[str, Any]]
) -> None:
    assert claim(steps) == []


def test_committed_scenario_matches_its_generator(tmp_path: Path) -> None:
    from examples.paper import make_scenario

    assert make_scenario.states()[0] == (5, 5, 6)
    lay = make_scenario.paper_layout()
    committed = json.loads(LAYOUT.read_text())
    assert committed["grid"] == ["".join("." if v else "#" for v in row) for row in lay.free[::-1]]
    rows = TRAJECTORY.read_text().splitlines()[1:]
    assert len(rows) == len(make_scenario.states()) == 37
