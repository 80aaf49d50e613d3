"""Where the stack under test runs: ``local`` (real processes, as the other integration tests)
or ``containers`` (the project's image, one container per service, host networking).

``AISLESIGHT_TEST_TARGET`` picks it (default ``local``). Both speak the same language: start a
service by its ``aislesight`` command line, read its log, stop it with SIGTERM, kill it with
SIGKILL. Paths given to a service go through :meth:`Target.path`, which mounts them into the
container at the same place.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from tests.containers.engine import Engine, wait_exit
from tests.integration.support import TIMEOUT_S, Proc

TARGETS = ("local", "containers")


def target_name() -> str:
    """The target ``AISLESIGHT_TEST_TARGET`` names (``local`` when unset)."""
    name = os.environ.get("AISLESIGHT_TEST_TARGET", "local") or "local"
    if name not in TARGETS:
        raise ValueError(f"AISLESIGHT_TEST_TARGET={name!r}: expected one of {TARGETS}")
    return name


class Service(Protocol):
    name: str

    def log(self) -> str: ...

    def stop(self, timeout_s: float = TIMEOUT_S) -> int: ...

    def kill(self) -> None: ...


class Target(Protocol):
    name: str

    def path(self, host: Path, *, writable: bool = False) -> str: ...

    def start(self, name: str, argv: list[str]) -> Service: ...


@dataclass
class LocalService:
    name: str
    proc: Proc

    def log(self) -> str:
        return self.proc.log()

    def stop(self, timeout_s: float = TIMEOUT_S) -> int:
        return self.proc.stop(timeout_s)

    def kill(self) -> None:
        self.proc.popen.kill()
        self.proc.popen.wait()


@dataclass
class LocalTarget:
    """Every service a child process of the test (``python -m services.cli ARGV``)."""

    log_dir: Path
    name: str = "local"

    def path(self, host: Path, *, writable: bool = False) -> str:
        return str(host)

    def start(self, name: str, argv: list[str]) -> Service:
        return LocalService(name, Proc(name, [sys.executable, "-m", "services.cli", *argv],
                                       self.log_dir))  # fmt: skip


@dataclass
class ContainerService:
    name: str
    container: str
    engine: Engine

    def log(self) -> str:
        out = self.engine("logs", self.container, check=False)
        return out.stdout + out.stderr

    def stop(self, timeout_s: float = TIMEOUT_S) -> int:
        """SIGTERM (``engine stop``), then the container's exit code; fails past the timeout."""
        self.engine("stop", "-t", str(int(timeout_s)), self.container, timeout_s=timeout_s + 30)
        code = wait_exit(self.engine, self.container, 10)
        if code is None:
            raise AssertionError(f"{self.name} did not stop on SIGTERM:\n{self.log()}")
        return code

    def kill(self) -> None:
        self.engine("kill", "--signal", "KILL", self.container)
        if wait_exit(self.engine, self.container, 10) is None:
            raise AssertionError(f"{self.name} survived SIGKILL")


@dataclass
class ContainerTarget:
    """Every service a container of ``image`` on the host's network, started with ``--init``."""

    engine: Engine
    image: str
    name: str = "containers"
    mounts: dict[str, str] = field(default_factory=dict)

    def path(self, host: Path, *, writable: bool = False) -> str:
        """``host``, mounted at the same path (readable, or writable, for the image's user)."""
        read, write = (0o555, 0o777) if host.is_dir() else (0o444, 0o666)
        host.chmod(host.stat().st_mode | (write if writable else read))
        self.mounts[str(host)] = "rw" if writable else "ro"
        return str(host)

    def start(self, name: str, argv: list[str]) -> Service:
        container = f"aislesight-test-{self.engine.run_id}-{name}-{time.monotonic_ns()}"
        used = {p: mode for p, mode in self.mounts.items() if p in argv}
        volumes = [f"--volume={p}:{p}:{mode}" for p, mode in used.items()]
        self.engine(
            "run", "--detach", "--name", container, "--label", self.engine.label, "--init",
            "--network", "host", "--env", "AISLESIGHT_LOG_LEVEL=INFO", *volumes,
            *self.engine.pull_flags(), self.image, *argv,
        )  # fmt: skip
        return ContainerService(name, container, self.engine)
