"""The canonical layout JSON file: a pydantic model, its JSON schema, load and save."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from shared.core.layout import Goal, Layout, format_grid, parse_grid
from shared.core.params import HmmParams, ModelParams, TrackingParams


class LayoutFileError(ValueError):
    """A layout file could not be read; the message names the file and the problem."""


class HmmSection(BaseModel):
    """Optional HMM constants (defaults: the paper's)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    goal_stay: float = 0.8
    goal_to_unknown: float = 0.2
    unknown_stay: float = 0.65
    unknown_to_goals: float = 0.3
    unknown_to_irrational: float = 0.05
    irrational_stay: float = 0.9
    irrational_to_unknown: float = 0.1
    window: int = 3
    phi_threshold: float = 0.5
    unknown_emission_rational: float = 0.55
    unknown_emission_irrational: float = 0.1
    # extensions (off = the paper; see docs/model.md, "Extensions")
    goal_switch: float = 0.0
    observation_gain: float = 1.0
    emission_power: float = 1.0
    stay_holds_belief: bool = False
    inference: Literal["viterbi", "forward", "planning"] = "viterbi"
    # inference = "planning" only (docs/model.md, "Bayesian inverse planning")
    rationality: float = 1.0
    turn_rationality: float = 0.2
    course_rationality: float = 2.0
    goal_hazard: float = 0.02
    prior_unknown: float = 0.1
    prior_irrational: float = 0.05


class TrackingSection(BaseModel):
    """Optional pose-to-action rules."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    stay_after_s: float = 1.0
    max_stays_per_gap: int = 10
    cell_hysteresis: float = 0.2
    heading_hysteresis_deg: float = 5.0
    max_speed_mps: float = 3.0
    min_motion_m: float = 0.2


PROFILES: dict[str, dict[str, Any]] = {
    "paper": {},
    "open-floor": {
        "connectivity": 8,
        "hmm": {"window": 8, "phi_threshold": 0.6},
        "tracking": {"heading_hysteresis_deg": 20.0, "min_motion_m": 0.8},
    },
    "planning": {
        "connectivity": 8,
        "hmm": {
            "inference": "planning",
            "stay_holds_belief": True,
            "rationality": 1.0,
            "turn_rationality": 0.2,
            "course_rationality": 2.0,
            "goal_hazard": 0.02,
        },
        "tracking": {"heading_hysteresis_deg": 20.0, "min_motion_m": 0.8},
    },
}
"""Named model profiles: the values each sets in the ``model`` section (every other value is
the project's default). ``paper``: the paper's model; ``open-floor``: 8-connected moves, a
calmer heading and a longer ``phi`` window; ``planning``: Bayesian inverse planning on the same
tables (``docs/model.md``)."""
RECOMMENDED_PROFILE = "planning"
"""The profile ``layout import`` and ``layout generate`` write: the one that measured best on
real walking data (THÖR, ``docs/evaluation.md``)."""
ProfileName = Literal["paper", "open-floor", "planning"]


class ModelSection(BaseModel):
    """Optional model parameters; every field defaults to the project's default, or to the
    named ``profile``'s value; a key given explicitly overrides the profile's."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    profile: ProfileName | None = Field(
        default=None,
        description="A named set of values (paper, open-floor, planning; docs/model.md, "
        "Profiles); keys given beside it override its values. Absent: the paper's model.",
    )
    fov_deg: float = 120.0
    vision_range_m: float | None = None
    slip_eps: float = 0.1
    gamma: float = 0.999
    eps_r: float = 3.0
    eta: float = 0.01
    max_iterations: int = 100_000
    connectivity: Literal[4, 8] = Field(
        default=4,
        description="Moves of the MDP and of the pose-to-action rules: 4 (the paper) or 8 "
        "(also the four diagonal moves; see docs/model.md, Extensions).",
    )
    hmm: HmmSection = HmmSection()
    tracking: TrackingSection = TrackingSection()


class GoalDoc(BaseModel):
    """One goal: an id and its ``(x, y)`` cell (x from the west, y from the south)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    id: str = Field(min_length=1)
    cell: tuple[int, int]


class LayoutDoc(BaseModel):
    """A warehouse layout file (first grid line = northern-most row; ``.`` free, ``#`` rack)."""

    model_config = ConfigDict(extra="ignore", frozen=True)
    name: str
    cell_size_m: float = Field(default=1.0, gt=0)
    origin_m: tuple[float, float] = (0.0, 0.0)
    grid: list[str] = Field(min_length=1)
    goals: list[GoalDoc] = Field(min_length=1)
    model: ModelSection | None = None


@dataclass(frozen=True, eq=False)
class LoadedLayout:
    """A layout with the parameters its file sets (or the defaults)."""

    layout: Layout
    model: ModelParams
    hmm: HmmParams
    tracking: TrackingParams
    profile: str | None = None


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def resolve_profile(section: ModelSection | None) -> ModelSection:
    """The section with its profile's values filled in (explicit keys win)."""
    if section is None or section.profile is None:
        return section or ModelSection()
    explicit = section.model_dump(exclude_unset=True, exclude={"profile"})
    return ModelSection.model_validate(
        {**_merge(PROFILES[section.profile], explicit), "profile": section.profile}
    )


def _params(section: ModelSection | None) -> tuple[ModelParams, HmmParams, TrackingParams]:
    sec = resolve_profile(section)
    mdp = sec.model_dump(exclude={"hmm", "tracking", "profile"})
    return (
        ModelParams(**mdp),
        HmmParams(**sec.hmm.model_dump()),
        TrackingParams(**sec.tracking.model_dump()),
    )


def layout_from_doc(doc: LayoutDoc) -> LoadedLayout:
    """Build the core records from a parsed document (raises ``ValueError``)."""
    layout = Layout(
        name=doc.name,
        free=parse_grid(doc.grid),
        goals=tuple(Goal(g.id, (g.cell[0], g.cell[1])) for g in doc.goals),
        cell_size_m=doc.cell_size_m,
        origin_m=doc.origin_m,
    )
    model, hmm, tracking = _params(doc.model)
    return LoadedLayout(layout, model, hmm, tracking, doc.model.profile if doc.model else None)


def doc_from_layout(layout: Layout, model: ModelSection | None = None) -> LayoutDoc:
    """The file document of a layout."""
    return LayoutDoc(
        name=layout.name,
        cell_size_m=layout.cell_size_m,
        origin_m=layout.origin_m,
        grid=format_grid(layout.free),
        goals=[GoalDoc(id=g.id, cell=g.cell) for g in layout.goals],
        model=model,
    )


def parse_layout_json(text: str, source: str = "<layout>") -> LoadedLayout:
    """Parse layout JSON text; errors name ``source`` and the problem."""
    try:
        raw: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LayoutFileError(f"{source}: not valid JSON: {exc}") from None
    except RecursionError:
        raise LayoutFileError(f"{source}: not valid JSON: nested too deeply") from None
    try:
        doc = LayoutDoc.model_validate(raw)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors()
        )
        raise LayoutFileError(f"{source}: {problems}") from None
    try:
        return layout_from_doc(doc)
    except ValueError as exc:
        raise LayoutFileError(f"{source}: {exc}") from None


def load_layout(path: str | Path) -> LoadedLayout:
    """Read a layout JSON file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LayoutFileError(f"{p}: cannot read layout file: {exc.strerror or exc}") from None
    return parse_layout_json(text, str(p))


def save_layout(layout: Layout, path: str | Path, model: ModelSection | None = None) -> None:
    """Write a layout JSON file (one grid row per line, for readable diffs)."""
    doc = doc_from_layout(layout, model)
    text = doc.model_dump_json(indent=2, exclude_none=True, exclude_unset=True)
    Path(path).write_text(text + "\n", encoding="utf-8")


def layout_json_schema() -> dict[str, Any]:
    """JSON schema of the layout file."""
    return LayoutDoc.model_json_schema()
