"""Session set-up shared by every test."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

# property tests draw new examples on every run; with AISLESIGHT_HYPOTHESIS=ci (set by .ci/run)
# they draw the same ones every time, so a landing run is reproducible
settings.register_profile("ci", derandomize=True)
if os.environ.get("AISLESIGHT_HYPOTHESIS") == "ci":
    settings.load_profile("ci")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the numba kernels once, before any test starts a service process.

    The kernels are cached on disk (``cache=True``); on a fresh checkout every process that
    builds tables would otherwise compile them at the same time (several seconds of CPU each),
    starving the processes whose timing the integration tests measure.
    """
    from shared.core.params import ModelParams
    from shared.fast.build import build_policy_fast
    from tests.helpers import layout_from_rows

    layout = layout_from_rows(["....", ".#..", "...."], {"a": (3, 2), "b": (0, 0)})
    build_policy_fast(layout, ModelParams())
