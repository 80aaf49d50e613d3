"""Model profiles of the layout file's ``model`` section."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.evaluation.harness import Settings, apply_overrides
from shared.layout_file import PROFILES, LayoutFileError, load_layout, parse_layout_json

ROOT = Path(__file__).resolve().parents[2]
BASE = {"name": "t", "grid": ["...", "..."], "goals": [{"id": "a", "cell": [2, 1]}]}


def _load(model: object) -> object:
    return parse_layout_json(json.dumps({**BASE, "model": model}))


def test_no_profile_and_paper_are_the_papers_model() -> None:
    for loaded in (parse_layout_json(json.dumps(BASE)), _load({"profile": "paper"})):
        assert loaded.model == ModelParams()  # type: ignore[attr-defined]
        assert loaded.hmm == HmmParams()  # type: ignore[attr-defined]
        assert loaded.tracking == TrackingParams()  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_each_profile_sets_its_values(name: str) -> None:
    loaded = _load({"profile": name})
    assert loaded.profile == name  # type: ignore[attr-defined]
    values = PROFILES[name]
    assert loaded.model.connectivity == values.get("connectivity", 4)  # type: ignore[attr-defined]
    for key, value in values.items():
        if key not in ("hmm", "tracking"):
            assert getattr(loaded.model, key) == value  # type: ignore[attr-defined]
    for key, value in values.get("hmm", {}).items():
        assert getattr(loaded.hmm, key) == value  # type: ignore[attr-defined]
    for key, value in values.get("tracking", {}).items():
        assert getattr(loaded.tracking, key) == value  # type: ignore[attr-defined]
    # the evaluation's profile=NAME gives the same parameters
    s = apply_overrides(Settings(), {"profile": name})
    assert (s.model, s.hmm, s.tracking) == (
        loaded.model,  # type: ignore[attr-defined]
        loaded.hmm,  # type: ignore[attr-defined]
        loaded.tracking,  # type: ignore[attr-defined]
    )


def test_explicit_keys_override_the_profile() -> None:
    loaded = _load(
        {"profile": "planning", "connectivity": 4, "hmm": {"rationality": 3.0}, "gamma": 0.99}
    )
    assert loaded.model.connectivity == 4 and loaded.model.gamma == 0.99  # type: ignore[attr-defined]
    assert loaded.hmm.rationality == 3.0  # type: ignore[attr-defined]
    assert loaded.hmm.inference == "planning"  # type: ignore[attr-defined]  # kept
    assert loaded.tracking.min_motion_m == 0.8  # type: ignore[attr-defined]  # kept
    s = apply_overrides(Settings(), {"profile": "planning", "rationality": "3"})
    assert s.hmm.rationality == 3.0 and s.hmm.inference == "planning"


def test_unknown_profile_is_refused() -> None:
    with pytest.raises(LayoutFileError, match="profile"):
        _load({"profile": "fast"})
    with pytest.raises(ValueError, match="unknown profile"):
        apply_overrides(Settings(), {"profile": "fast"})


def test_the_paper_example_pins_the_paper_profile() -> None:
    doc = json.loads((ROOT / "examples" / "paper" / "layout.json").read_text())
    assert doc["model"] == {"profile": "paper"}
    assert load_layout(ROOT / "examples" / "paper" / "layout.json").hmm == HmmParams()
