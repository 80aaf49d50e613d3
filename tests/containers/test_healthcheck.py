"""Always on: the image's healthcheck reads the service's flags as the services do."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def healthcheck() -> ModuleType:
    spec = importlib.util.spec_from_file_location("healthcheck", ROOT / "docker" / "healthcheck.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_repeated_and_joined_flags_are_all_read() -> None:
    hc = healthcheck()
    argv = ["tracker", "--zenoh-connect", "tcp/a:1", "--instance=t1",
            "--zenoh-connect=tcp/b:2", "--instance", "t2", "--zenoh-connect"]  # fmt: skip
    assert hc.flags(argv, "--zenoh-connect") == ["tcp/a:1", "tcp/b:2"]
    assert hc.flag(argv, "--instance") == "t2"
    assert hc.flag(argv, "--site") is None
