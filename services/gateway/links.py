"""OpenAPI links between the gateway's routes: how a value one answer holds (a worker id, a
layout id) is used in the next request. Clients and stateful API testers (schemathesis) follow
them to walk the API as a client would: list, then read one, register, then activate."""

from __future__ import annotations

from typing import Any

GET_WORKER = "get_worker_api_v1_workers__worker_id__get"
GET_HISTORY = "get_history_api_v1_workers__worker_id__history_get"
GET_LAYOUT = "get_layout_api_v1_layouts__layout_id__get"
GET_STATUS = "get_status_api_v1_layouts__layout_id__status_get"
PUT_ACTIVE = "put_active_api_v1_layouts_active_put"
"""The ``operationId``s FastAPI gives the routes (function name, path and method)."""


def _link(operation: str, description: str, **parameters: str) -> dict[str, Any]:
    return {"operationId": operation, "parameters": parameters, "description": description}


def _to_layout(pointer: str) -> dict[str, Any]:
    """Links to everything about the layout whose id is at ``pointer`` in the answer."""
    value = f"$response.body#{pointer}"
    return {
        "GetLayout": _link(GET_LAYOUT, "the layout's document", layout_id=value),
        "GetLayoutStatus": _link(GET_STATUS, "the layout's build status", layout_id=value),
    }


def _to_worker(pointer: str) -> dict[str, Any]:
    value = f"$response.body#{pointer}"
    return {
        "GetWorker": _link(GET_WORKER, "the worker's latest estimate", worker_id=value),
        "GetHistory": _link(GET_HISTORY, "the worker's recent estimates", worker_id=value),
    }


def links(status: int, found: dict[str, Any]) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` entry that adds ``found`` links to ``status``."""
    return {status: {"links": found}}


WORKERS = links(200, _to_worker("/workers/0/worker_id"))
WORKER = links(200, {**_to_worker("/worker_id"), **_to_layout("/layout_id")})
LAYOUTS = links(200, _to_layout("/layouts/0/layout_id"))
ACTIVE = links(200, _to_layout("/layout_id"))
REGISTERED = links(
    202,
    {
        **_to_layout("/layout_id"),
        "ActivateLayout": {
            "operationId": PUT_ACTIVE,
            "requestBody": {"layout_id": "$response.body#/layout_id"},
            "description": "activate the layout just registered",
        },
    },
)
"""The links of each route's answer."""
