"""Build the project's image offline, the way a site without a registry would.

1. A base image: ``debootstrap --variant=minbase`` of Debian 12 with ``python3`` and
   ``python3-venv``, imported into the engine (no registry is needed, or reachable here).
2. A wheelhouse on the host: the project and every dependency at the versions of the running
   environment (``pip freeze`` as constraints), so the containers compute with the same numpy
   and numba as ``replay`` in the test process.
3. ``docker/Dockerfile`` built from a copy of the sources (only what ``.dockerignore`` lets
   through), ``--build-arg BASE=<the base image>``: its ``pip`` then reads no index.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import time
from pathlib import Path

from tests.containers.engine import Engine

ROOT = Path(__file__).resolve().parents[2]
CONTEXT = ("pyproject.toml", "README.md", "shared", "services", "examples/paper/layout.json",
           "docker/Dockerfile", "docker/healthcheck.py", "deploy/zenoh")  # fmt: skip
"""What the image is built from (``.dockerignore`` sends the same)."""
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", "data")
MIRROR = "http://deb.debian.org/debian"


def apt_mirror() -> str:
    """The Debian mirror apt already uses (a ``.../debian`` URI of its sources), else
    deb.debian.org."""
    sources = [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]
    for path in sources:
        if not path.is_file():
            continue
        for line in path.read_text(errors="replace").splitlines():
            uris = [w for w in line.split() if w.startswith(("http://", "https://"))]
            if uris and uris[0].rstrip("/").endswith("/debian"):
                return uris[0]
    return MIRROR


def base_image(engine: Engine, work: Path, tag: str) -> None:
    """``tag``: Debian 12 (minbase) with python3 and python3-venv, made by debootstrap."""
    if shutil.which("debootstrap") is None:
        raise RuntimeError("debootstrap is missing (apt-get install debootstrap)")
    rootfs = work / "rootfs"
    subprocess.run(
        ["debootstrap", "--variant=minbase", "--include=python3,python3-venv", "bookworm",
         str(rootfs), apt_mirror()],
        check=True, capture_output=True, timeout=600,
    )  # fmt: skip
    archive = work / "rootfs.tar"
    with tarfile.open(archive, "w") as tar:
        tar.add(rootfs, arcname=".")
    shutil.rmtree(rootfs)
    engine("import", str(archive), tag, timeout_s=300)
    engine.images.append(tag)
    archive.unlink()


def wheelhouse(context: Path, into: Path) -> None:
    """Wheels of every dependency (plus setuptools and wheel) into ``into``, pinned to the
    versions installed here; the project's own wheel is left out (the image builds it)."""
    pins = into.parent / "constraints.txt"
    frozen = subprocess.run(
        [sys.executable, "-m", "pip", "freeze", "--exclude-editable"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    pins.write_text("\n".join(ln for ln in frozen.splitlines() if "==" in ln) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--disable-pip-version-check",
         "--constraint", str(pins), "--wheel-dir", str(into), str(context), "setuptools",
         "wheel"],
        check=True, capture_output=True, timeout=900,
    )  # fmt: skip
    for own in into.glob("aislesight-*.whl"):
        own.unlink()


def build_context(work: Path) -> Path:
    """A copy of what the image is built from, with the wheelhouse in ``docker/wheelhouse``."""
    context = work / "context"
    for name in CONTEXT:
        source, target = ROOT / name, context / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if source.is_dir():
            shutil.copytree(source, target, ignore=SKIP)
        else:
            shutil.copy2(source, target)
    (context / ".dockerignore").write_text((ROOT / ".dockerignore").read_text())
    wheelhouse(context, context / "docker" / "wheelhouse")
    return context


def build_image(engine: Engine, work: Path) -> tuple[str, dict[str, float]]:
    """Build the image; its tag and the seconds each step took."""
    times: dict[str, float] = {}
    base = f"localhost/aislesight-test-base:{engine.run_id}"
    tag = f"localhost/aislesight-test:{engine.run_id}"
    t0 = time.monotonic()
    base_image(engine, work, base)
    times["base"] = time.monotonic() - t0
    t0 = time.monotonic()
    context = build_context(work)
    times["wheelhouse"] = time.monotonic() - t0
    t0 = time.monotonic()
    engine.images.append(tag)
    fmt = ["--format", "docker"] if engine.name == "podman" else []
    engine(
        "build", *fmt, *engine.pull_flags(), "--label", engine.label, "--build-arg",
        f"BASE={base}", "-f", str(context / "docker" / "Dockerfile"), "-t", tag, str(context),
        timeout_s=900,
    )  # fmt: skip
    times["build"] = time.monotonic() - t0
    shutil.rmtree(context)
    return tag, times
