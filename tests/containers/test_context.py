"""Always on: the tests' copy of the build context is what ``.dockerignore`` sends."""

from __future__ import annotations

from tests.containers.image import CONTEXT, ROOT


def test_the_copied_context_is_what_dockerignore_lets_through() -> None:
    lines = (ROOT / ".dockerignore").read_text().splitlines()
    sent = {ln[1:].rstrip("/") for ln in lines if ln.startswith("!")}
    # the wheelhouse is made by the tests; the Dockerfile is read by the engine (-f)
    assert sent - {"docker/wheelhouse"} == set(CONTEXT) - {"docker/Dockerfile"}
