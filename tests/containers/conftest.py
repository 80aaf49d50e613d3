"""The target of this package's end-to-end tests (``AISLESIGHT_TEST_TARGET``, default
``local``); with ``containers``, the image is built once per session and everything the tests
created is removed at the end, also when a test or the build fails."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from tests.containers.engine import find_engine
from tests.containers.image import build_image
from tests.containers.target import ContainerTarget, LocalTarget, Target, target_name


@pytest.fixture(scope="session")
def target(
    tmp_path_factory: pytest.TempPathFactory, pytestconfig: pytest.Config
) -> Iterator[Target]:
    name = target_name()
    if name == "local":
        log_dir = tmp_path_factory.mktemp("local-target")
        yield LocalTarget(log_dir)
        return
    work = tmp_path_factory.mktemp("containers")
    engine = find_engine(work / "engine")
    if isinstance(engine, str):
        pytest.skip(f"AISLESIGHT_TEST_TARGET=containers: {engine}")
    try:
        t0 = time.monotonic()
        image, times = build_image(engine, work)
        steps = ", ".join(f"{k} {v:.0f} s" for k, v in times.items())
        say(pytestconfig, f"{engine.name}: {image} in {time.monotonic() - t0:.0f} s ({steps})")
        yield ContainerTarget(engine, image)
    finally:
        left = engine.close()
        assert left == [], f"left behind after the containerised tests: {left}"


def say(config: pytest.Config, line: str) -> None:
    """One line on the terminal, also without ``-s``."""
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    capture = config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():
            reporter.write_line(f"\n{line}")
