"""The gateway's own response models (the zenoh payloads it passes on are those of
``shared/wire.py``). Every model has an example, shown in the OpenAPI document."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.keys import ID_PATTERN
from shared.layout_file import LayoutDoc
from shared.wire import EXAMPLES, IntentEstimate, PolicyStatus, ServiceStats

_PROBS = {"G1": 0.02, "G2": 0.9, "G3": 0.03, "unknown": 0.04, "irrational": 0.01}


def _config(example: dict[str, Any]) -> ConfigDict:
    return ConfigDict(frozen=True, json_schema_extra={"examples": [example]})


class ErrorBody(BaseModel):
    """Every error the gateway answers: a machine-readable ``code`` and a ``message``."""

    model_config = _config({"code": "unknown_worker", "message": "no estimate of worker 'w9'"})
    code: str
    message: str


class Health(BaseModel):
    """``GET /healthz``: the process is up."""

    model_config = _config({"status": "ok"})
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    """``GET /readyz``: ready only when every check passes; ``reason`` names the first failed."""

    model_config = _config(
        {
            "ready": False,
            "reason": "the tables of layout 'paper-20x20' are building (vision 40 %)",
            "checks": {"zenoh": True, "policy_cache": True, "tables": False},
            "active_layout": "paper-20x20",
        }
    )
    ready: bool
    reason: str = ""
    checks: dict[str, bool]
    active_layout: str | None = None


WORKER_EXAMPLE: dict[str, Any] = {
    "worker_id": "w1",
    "layout_id": "paper-20x20",
    "seq": 12,
    "step": 12,
    "t_s": 1718000003.5,
    "detected_t_s": 1718000004.0,
    "cell": [5, 5],
    "heading": 0,
    "action": "right",
    "most_likely": "G2",
    "probabilities": _PROBS,
    "stale": False,
    "age_s": 0.4,
}


class WorkerSummary(BaseModel):
    """One worker in ``GET /api/v1/workers``: its newest estimate, in short."""

    model_config = _config(WORKER_EXAMPLE)
    worker_id: str
    layout_id: str
    seq: int
    step: int
    t_s: float
    detected_t_s: float
    cell: tuple[int, int]
    heading: int
    action: str
    most_likely: str
    probabilities: dict[str, float]
    stale: bool = Field(description="no estimate for the gateway's stale_after_s")
    age_s: float = Field(description="seconds since the gateway received the estimate")


class WorkerPage(BaseModel):
    """A page of workers, ordered by id; ``next`` is the cursor of the following page."""

    model_config = _config({"workers": [WORKER_EXAMPLE], "next": None})
    workers: list[WorkerSummary]
    next: str | None = None


class WorkerHistory(BaseModel):
    """The last estimates of one worker, oldest first (as the tracker published them)."""

    model_config = _config({"worker_id": "w1", "estimates": [EXAMPLES["IntentEstimate"]]})
    worker_id: str
    estimates: list[IntentEstimate]


class LayoutEntry(BaseModel):
    """A layout the policy cache announced, with its last build status."""

    model_config = _config(
        {
            "layout_id": "paper-20x20",
            "active": True,
            "status": {"schema_version": 1, "layout_id": "paper-20x20", "state": "ready",
                       "phase": "done", "progress": 1.0, "key": "3f0c", "cached": True,
                       "nbytes": 62189, "build_s": 0.004, "message": ""},
        }
    )  # fmt: skip
    layout_id: str
    active: bool
    status: PolicyStatus | None = None


class LayoutList(BaseModel):
    """``GET /api/v1/layouts``."""

    model_config = _config(
        {"active": "paper-20x20", "layouts": [{"layout_id": "paper-20x20", "active": True,
                                               "status": EXAMPLES["PolicyStatus"]}]}
    )  # fmt: skip
    active: str | None
    layouts: list[LayoutEntry]


class LayoutEvent(BaseModel):
    """Data of the SSE ``layout`` event: the active layout changed, or a build status arrived
    (``layout_id`` is the layout the status is about; ``status`` its last one)."""

    model_config = _config({"active": "paper-20x20", "layout_id": "paper-20x20", "status": None})
    active: str | None
    layout_id: str
    status: PolicyStatus | None = None


class Registered(BaseModel):
    """``POST /api/v1/layouts``: the request was sent to the policy cache, which answered with
    the layout's status (``null`` when it did not answer in time)."""

    model_config = _config(
        {"layout_id": "aisle-3", "status": {"schema_version": 1, "layout_id": "aisle-3",
         "state": "building", "phase": "", "progress": 0.0, "key": "9a1e", "cached": None,
         "nbytes": None, "build_s": None, "message": ""}}
    )  # fmt: skip
    layout_id: str
    status: PolicyStatus | None


class LayoutDocument(LayoutDoc):
    """A registered layout document (``docs/layout.schema.json``), as the policy cache holds
    it."""

    model_config = ConfigDict(
        extra="ignore",
        frozen=True,
        json_schema_extra={"examples": [{
            "name": "aisle-3", "cell_size_m": 1.0, "origin_m": [0.0, 0.0],
            "grid": ["....", ".##.", "...."],
            "goals": [{"id": "north", "cell": [1, 2]}, {"id": "south", "cell": [2, 0]}],
            "model": {"gamma": 0.999, "eps_r": 3.0, "fov_deg": 120},
        }]},
    )  # fmt: skip


class LayoutRegistration(LayoutDoc):
    """Body of ``POST /api/v1/layouts``: a layout document (``docs/layout.schema.json``)
    whose ``name`` is its id unless the request names another."""

    name: str = Field(min_length=1, max_length=128, pattern=ID_PATTERN)


class ActiveRequest(BaseModel):
    """Body of ``PUT /api/v1/layouts/active``."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", json_schema_extra={"examples": [{"layout_id": "paper-20x20"}]}
    )
    layout_id: str = Field(min_length=1, max_length=128, pattern=ID_PATTERN)


class ServiceInstance(BaseModel):
    """A live service instance (from its liveliness token) and its last stats."""

    model_config = _config(
        {"service": "tracker", "instance": "host-4242", "stats_age_s": 1.2,
         "stats": {"schema_version": 1, "service": "tracker", "instance": "host-4242",
                   "counters": {"poses_received": 76, "intents_published": 70}}}
    )  # fmt: skip
    service: str
    instance: str
    stats: ServiceStats | None = None
    stats_age_s: float | None = None


class ServiceList(BaseModel):
    """``GET /api/v1/services``."""

    model_config = _config(
        {"services": [{"service": "tracker", "instance": "host-4242", "stats_age_s": 1.2,
                       "stats": EXAMPLES["ServiceStats"]}]}
    )  # fmt: skip
    services: list[ServiceInstance]
