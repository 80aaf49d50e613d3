"""A container engine for the tests: docker where a daemon answers, else podman (with runc,
cgroupfs and storage of its own, so the machine's configuration and images stay untouched).

Everything the tests create carries the label ``aislesight-test=<run id>``; :meth:`Engine.close`
removes those containers, the images built and podman's storage folder, also after a failure.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

LABEL = "aislesight-test"
CATATONIT = "/usr/libexec/podman/catatonit"


def _answers(argv: list[str], env: dict[str, str] | None = None) -> bool:
    try:
        done = subprocess.run(argv, capture_output=True, timeout=30, env=env)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def podman_conf(folder: Path) -> dict[str, str]:
    """Environment pointing podman at a ``containers.conf`` and storage in ``folder``.

    runc (crun fails on hybrid cgroups), cgroupfs, and ulimits within the hard limits (the
    default open-files ulimit is refused without CAP_SYS_RESOURCE); its state (``tmp_dir``,
    ``graphroot``, ``runroot``) in ``folder`` too, so runs beside each other never meet.
    """
    folder.mkdir(parents=True, exist_ok=True)
    nofile = min(20000, resource.getrlimit(resource.RLIMIT_NOFILE)[1])
    nproc = min(32768, resource.getrlimit(resource.RLIMIT_NPROC)[1])
    conf = folder / "containers.conf"
    conf.write_text(
        "[containers]\n"
        f'default_ulimits = ["nofile={nofile}:{nofile}", "nproc={nproc}:{nproc}"]\n'
        "[engine]\n"
        'runtime = "runc"\n'
        'cgroup_manager = "cgroupfs"\n'
        'events_logger = "file"\n'
        f'tmp_dir = "{folder / "tmp"}"\n'
    )
    storage = folder / "storage.conf"
    storage.write_text(
        "[storage]\n"
        'driver = "overlay"\n'
        f'graphroot = "{folder / "graph"}"\n'
        f'runroot = "{folder / "run"}"\n'
    )
    return {"CONTAINERS_CONF": str(conf), "CONTAINERS_STORAGE_CONF": str(storage)}


@dataclass
class Engine:
    """One engine's command line, with the environment it runs under."""

    name: str
    env: dict[str, str] = field(repr=False)
    folder: Path | None = None
    """podman's storage and configuration (removed by :meth:`close`); ``None`` for docker."""
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex[:10])
    images: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{LABEL}={self.run_id}"

    def __call__(
        self, *args: str, check: bool = True, timeout_s: float = 120, input: bytes | None = None
    ) -> subprocess.CompletedProcess[str]:
        """Run ``<engine> ARGS``; its output as text; raises on failure unless ``check=False``."""
        done = subprocess.run(
            [self.name, *args], capture_output=True, timeout=timeout_s, env=self.env,
            input=input, check=False,
        )  # fmt: skip
        out = subprocess.CompletedProcess(
            done.args, done.returncode, done.stdout.decode(errors="replace"),
            done.stderr.decode(errors="replace"),
        )  # fmt: skip
        if check and out.returncode != 0:
            raise RuntimeError(f"{self.name} {' '.join(args)}: {out.returncode}\n{out.stderr}")
        return out

    def pull_flags(self) -> list[str]:
        """Never reach for a registry: the base image is local."""
        return ["--pull=never"] if self.name == "podman" else []

    def close(self) -> list[str]:
        """Remove this run's containers and images (and podman's storage); what is left."""
        ids = self("ps", "-aq", "--filter", f"label={self.label}", check=False).stdout.split()
        if ids:
            self("rm", "-f", *ids, check=False)
        for image in self.images:
            self("rmi", "-f", image, check=False, timeout_s=300)
        left = self("ps", "-aq", "--filter", f"label={self.label}", check=False).stdout.split()
        left += [i for i in self.images if self("image", "inspect", i, check=False).returncode == 0]
        if self.folder is not None and not left:
            for point in mounts_under(self.folder):  # podman's overlay folder is a mount
                subprocess.run(["umount", point], capture_output=True, check=False)
            shutil.rmtree(self.folder, ignore_errors=True)
            if self.folder.exists():
                left.append(str(self.folder))
        return left


def mounts_under(folder: Path) -> list[str]:
    """Mount points inside ``folder``, the deepest first."""
    try:
        lines = Path("/proc/self/mountinfo").read_text().splitlines()
    except OSError:
        return []
    inside = str(folder.resolve()) + "/"
    points = [ln.split()[4] for ln in lines if ln.split()[4].startswith(inside)]
    return sorted(set(points), key=len, reverse=True)


def find_engine(folder: Path) -> Engine | str:
    """The engine to use, or why there is none: docker if its daemon answers, else podman
    (with runc and catatonit); either needs debootstrap for the base image."""
    env = dict(os.environ)
    if shutil.which("debootstrap") is None:
        return "no debootstrap to make the base image (apt-get install debootstrap)"
    if shutil.which("docker") and _answers(["docker", "info"]):
        return Engine("docker", env)
    if shutil.which("podman") is None:
        return "no container engine: no docker daemon answers, no podman (apt-get install podman)"
    if shutil.which("runc") is None:
        return "podman without runc (apt-get install runc)"
    if not Path(CATATONIT).exists():
        return f"podman without {CATATONIT} for --init (apt-get install catatonit)"
    env.update(podman_conf(folder))
    if not _answers(["podman", "info"], env):
        return "podman is installed but `podman info` fails"
    return Engine("podman", env, folder)


def wait_exit(engine: Engine, name: str, timeout_s: float) -> int | None:
    """The exit code of a stopped container, or ``None`` if it still runs after the timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        out = engine("inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}", name, check=False)
        state, _, code = out.stdout.strip().partition(" ")
        if state in ("exited", "stopped", "dead"):
            return int(code)
        time.sleep(0.1)
    return None
