"""Composition root of ``aislesight gateway`` (= ``python -m services.gateway``): settings,
logging, the app, uvicorn; SIGINT/SIGTERM stop it (open SSE streams are closed after
``graceful_shutdown_s``)."""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
from collections.abc import Iterator, Sequence

import uvicorn

from services.gateway.app import create_app
from services.gateway.settings import load_settings
from services.process import configure_logging, stop_on_signals

log = logging.getLogger("aislesight.gateway")
SWITCH_INTERVAL_S = 0.001


class QuietServer(uvicorn.Server):
    """uvicorn without its own signal handling (it re-raises SIGTERM after shutdown, so the
    process would exit by the signal): the services' handlers set ``should_exit`` instead."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Run the gateway until stopped; returns the exit status."""
    settings = load_settings(argv)
    configure_logging()
    # the ingest thread and the event loop share the GIL: hand it over every millisecond
    # (CPython's default is 5 ms), so that a request never waits long behind a batch
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    app = create_app(settings)
    config = uvicorn.Config(
        app,
        host=settings.http_host,
        port=settings.http_port,
        log_config=None,
        access_log=False,
        timeout_graceful_shutdown=max(1, round(settings.graceful_shutdown_s)),
        lifespan="on",
    )
    server = QuietServer(config)
    stop = stop_on_signals()
    ingest = app.state.ctx.ingest

    def watch() -> None:  # SIGINT/SIGTERM, or the parent gone (seen by the ingest thread)
        while not stop.wait(0.2) and not ingest.parent_gone:
            pass
        app.state.close_streams()
        server.should_exit = True

    threading.Thread(target=watch, name="stop-watch", daemon=True).start()
    log.info("dashboard on http://%s:%d/", settings.http_host, settings.http_port)
    server.run()
    return 0 if server.started else 1
