"""The canonical layout JSON file: a pydantic model, its JSON schema, load and save.

The ``model`` section's fields (types, defaults, descriptions) are generated from the
parameter records of :mod:`shared.core.params`; only ``profile`` is the file's own.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_type_hints

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from shared.core.layout import Goal, Layout, format_grid, parse_grid
from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.docstrings import attribute_docs


class LayoutFileError(ValueError):
    """A layout file could not be read; the message names the file and the problem."""


def param_fields(record: type[Any]) -> dict[str, Any]:
    """The pydantic fields of a parameter record (:mod:`shared.core.params`) that a layout file
    may set: the record's type (a ``Literal`` of its ``choices`` metadata), its default and
    its docstring's entry as description, in field order (``file=False`` fields left out)."""
    hints, docs = get_type_hints(record), attribute_docs(record)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(record):
        if f.metadata.get("file", True):
            choices = f.metadata.get("choices")
            kind = Literal[choices] if choices else hints[f.name]
            out[f.name] = (kind, Field(default=f.default, description=docs.get(f.name)))
    return out


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


if TYPE_CHECKING:
    _HmmFields = _Section
    _TrackingFields = _Section
    _ModelFields = _Section
else:
    _HmmFields = create_model("_HmmFields", __base__=_Section, **param_fields(HmmParams))
    _TrackingFields = create_model(
        "_TrackingFields", __base__=_Section, **param_fields(TrackingParams)
    )
    _ModelFields = create_model("_ModelFields", __base__=_Section, **param_fields(ModelParams))


class HmmSection(_HmmFields):
    """Optional HMM constants (defaults: the paper's): the fields of ``HmmParams``."""


class TrackingSection(_TrackingFields):
    """Optional pose-to-action rules: the fields of ``TrackingParams``."""


PROFILES: dict[str, dict[str, Any]] = {
    "paper": {},
    "open-floor": {
        "connectivity": 8,
        "hmm": {"window": 8, "phi_threshold": 0.6},
        "tracking": {"heading_hysteresis_deg": 20.0, "min_motion_m": 0.8},
    },
    "planning": {
        "connectivity": 8,
        "eps_r": 6.0,
        "hmm": {
            "inference": "planning",
            "stay_holds_belief": True,
            "rationality": 0.3,
            "turn_rationality": 0.1,
            "course_rationality": 2.0,
            "lapse": 0.2,
            "course_keeping": 0.5,
            "course_gate": "distance",
            "goal_hazard": 0.01,
        },
        "tracking": {"heading_hysteresis_deg": 20.0, "min_motion_m": 0.8},
    },
}
"""Named model profiles: the values each sets in the ``model`` section (every other value is
the project's default). ``paper``: the paper's model; ``open-floor``: 8-connected moves, a
calmer heading and a longer ``phi`` window; ``planning``: Bayesian inverse planning on the same
tables (``docs/model.md``)."""
RECOMMENDED_PROFILE = "planning"
"""The profile ``layout import`` and ``layout generate`` write: the one that measured best
(``docs/evaluation.md``: ahead of ``open-floor`` on THÖR over the four checkpoints and on the
generated suites)."""
ProfileName = Literal["paper", "open-floor", "planning"]


class ModelSection(_ModelFields):
    """Optional model parameters; every field defaults to the project's default, or to the
    named ``profile``'s value; a key given explicitly overrides the profile's. Besides
    ``profile``, ``hmm`` and ``tracking``: the fields of ``ModelParams``."""

    profile: ProfileName | None = Field(
        default=None,
        description="A named set of values (paper, open-floor, planning; docs/model.md, "
        "Profiles); keys given beside it override its values. Absent: the paper's model.",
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


def integral(value: Any) -> Any:
    """``value`` (decoded JSON) with every integral float made an int, as JSON Schema counts
    them (``1.0`` is an integer); nothing else changes.

    >>> integral({"cell": [1.0, 2], "m": 1.5, "ok": True})
    {'cell': [1, 2], 'm': 1.5, 'ok': True}
    """
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, list):
        return [integral(v) for v in value]
    if isinstance(value, dict):
        return {k: integral(v) for k, v in value.items()}
    return value


def parse_layout_doc(text: str, source: str = "<layout>") -> LayoutDoc:
    """Parse layout JSON text into its document, as strictly as ``docs/layout.schema.json``
    reads it: no value is coerced (``"1"`` and ``true`` are no numbers, ``1.5`` is no
    integer), an integral number is an integer (``1.0``). Errors name ``source``, each field
    (``goals.0.cell.0``) and the problem."""
    try:
        raw: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LayoutFileError(f"{source}: not valid JSON: {exc}") from None
    except RecursionError:
        raise LayoutFileError(f"{source}: not valid JSON: nested too deeply") from None
    try:
        return LayoutDoc.model_validate_json(json.dumps(integral(raw)), strict=True)
    except RecursionError:
        raise LayoutFileError(f"{source}: not valid JSON: nested too deeply") from None
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors()
        )
        raise LayoutFileError(f"{source}: {problems}") from None


def parse_layout_json(text: str, source: str = "<layout>") -> LoadedLayout:
    """Parse layout JSON text (:func:`parse_layout_doc`, then the layout's own rules: grid
    characters, goals on free cells, parameter ranges); errors name ``source`` and the
    problem."""
    doc = parse_layout_doc(text, source)
    try:
        return layout_from_doc(doc)
    except ValueError as exc:
        raise LayoutFileError(f"{source}: {exc}") from None


def load_layout(path: str | Path) -> LoadedLayout:
    """Read a layout JSON file."""
    p = Path(path)
    return parse_layout_json(read_layout_text(p), str(p))


def read_layout_text(path: str | Path) -> str:
    """A layout file's text; errors name the file (and the line of a byte that is not UTF-8)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LayoutFileError(f"{p}: cannot read layout file: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise LayoutFileError(
            f"{p}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None
    return text


def save_layout(layout: Layout, path: str | Path, model: ModelSection | None = None) -> None:
    """Write a layout JSON file (one grid row per line, for readable diffs)."""
    doc = doc_from_layout(layout, model)
    text = doc.model_dump_json(indent=2, exclude_none=True, exclude_unset=True)
    Path(path).write_text(text + "\n", encoding="utf-8")


def layout_json_schema() -> dict[str, Any]:
    """JSON schema of the layout file."""
    return LayoutDoc.model_json_schema()
