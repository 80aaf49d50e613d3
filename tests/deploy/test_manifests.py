"""Always on: the image definition, the compose stack, the Kubernetes manifests and the zenoh
configurations are consistent with the code and with their schemas."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from services.cli.main import build_parser
from services.cli.service_cmd import SERVICES

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"
OVERLAYS = sorted(p for p in (ROOT / "deploy" / "overlays").iterdir() if p.is_dir())
ZENOH_FILES = sorted((ROOT / "deploy").rglob("*.json5"))
ZENOH_VERSION = importlib.metadata.version("eclipse-zenoh")


def compose() -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return doc


def commands() -> set[str]:
    """The sub-commands of the ``aislesight`` entry point."""
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return set(action.choices or ())  # type: ignore[arg-type]


def check_command(argv: list[str]) -> None:
    """``aislesight ARGV`` names a sub-command whose flags parse."""
    name, *rest = argv
    assert name in commands(), f"aislesight has no command {name!r}"
    if name == "tracker":
        from services.tracker.settings import parser
    elif name == "policy-cache":
        from services.policy_cache.settings import parser
    elif name == "gateway":
        from services.gateway.settings import parser
    else:
        build_parser().parse_args(argv)
        return
    parser().parse_args(rest)


def test_the_dockerfile_is_multi_stage_non_root_and_runs_aislesight() -> None:
    text = DOCKERFILE.read_text()
    assert re.search(r"^ARG BASE=python:3\.\d+-slim$", text, re.M)
    assert len(re.findall(r"^FROM \$\{BASE\} AS \w+$", text, re.M)) == 2
    assert "pip wheel" in text and "--no-index --find-links" in text
    assert re.search(r"^USER aislesight$", text, re.M)
    assert re.search(r"^HEALTHCHECK ", text, re.M)
    assert re.search(r'^ENTRYPOINT \["aislesight"\]$', text, re.M)
    assert "NUMBA_CACHE_DIR=" in text
    assert (ROOT / "docker" / "healthcheck.py").is_file()
    ignored = (ROOT / ".dockerignore").read_text().splitlines()
    assert ignored[0:1] == ["*"] or "*" in ignored  # only what the image needs is sent


def test_the_compose_file_parses_and_every_command_exists_in_the_image() -> None:
    doc = compose()
    services = doc["services"]
    assert {"zenoh-router", "policy-cache", "gateway", "simulator"} <= set(services)
    assert sum(name.startswith("tracker") for name in services) >= 2
    assert services["simulator"]["profiles"] == ["demo"]
    for name, service in services.items():
        if name == "zenoh-router":
            continue
        assert service["image"].startswith("aislesight")
        check_command(service["command"])
        assert service.get("init") is True, f"{name}: run under an init"
    assert services["gateway"]["ports"] == ["8000:8000"]
    assert "policies" in doc["volumes"]


def test_the_router_image_is_pinned_to_the_zenoh_we_depend_on() -> None:
    router = compose()["services"]["zenoh-router"]
    assert router["image"] == f"eclipse/zenoh:{ZENOH_VERSION}"
    assert router["command"][0] == "-c"
    config = router["command"][1]
    mount = next(v for v in router["volumes"] if v.split(":")[1] == str(Path(config).parent))
    assert (COMPOSE.parent / mount.split(":")[0] / Path(config).name).is_file()
    images = re.findall(r"image: (eclipse/zenoh:\S+)", (ROOT / "deploy" / "base" / "router.yaml")
                        .read_text())  # fmt: skip
    assert images == [f"eclipse/zenoh:{ZENOH_VERSION}"]


def test_podman_compose_reads_the_compose_file() -> None:
    exe = Path(sys.executable).parent / "podman-compose"
    if not exe.is_file():
        pytest.skip("podman-compose is not installed (pip install -e '.[test]')")
    if shutil.which("podman") is None:
        pytest.skip("podman is not installed: podman-compose asks `podman version` first")
    out = subprocess.run(
        [str(exe), "-f", str(COMPOSE), "--profile", "demo", "config"],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout  # fmt: skip
    assert set(yaml.safe_load(out)["services"]) == set(compose()["services"])


@pytest.mark.parametrize("path", ZENOH_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_zenoh_configuration_is_accepted_by_zenoh(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    mode = conf.get_json("mode")
    assert mode in ('"router"', '"client"'), f"{path}: mode {mode}"
    assert conf.get_json("scouting/multicast/enabled") == "false"


EXPECTED = (
    ("StatefulSet", "zenoh"),
    ("StatefulSet", "policy"),
    ("Deployment", "tracker"),
    ("Deployment", "gateway"),
    ("PodDisruptionBudget", "tracker"),
    ("NetworkPolicy", "default-deny"),
)


def kustomize(overlay: Path) -> list[dict[str, Any]]:
    kubectl = shutil.which("kubectl")
    standalone = shutil.which("kustomize")
    if standalone:
        cmd = [standalone, "build", str(overlay)]
    elif kubectl:
        cmd = [kubectl, "kustomize", str(overlay)]
    else:
        pytest.skip("neither kustomize nor kubectl (for `kubectl kustomize`) is installed")
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True).stdout
    return [d for d in yaml.safe_load_all(out) if d]


@pytest.mark.parametrize("overlay", OVERLAYS, ids=lambda p: p.name)
def test_every_overlay_renders_and_validates_strictly(overlay: Path) -> None:
    from kubernetes_validate import utils

    docs = kustomize(overlay)
    version = utils.latest_version()
    for doc in docs:
        utils.validate(doc, version, strict=True)
    kinds = {(d["kind"], d["metadata"]["name"].rsplit("-", 1)[0]) for d in docs}
    for kind, name in EXPECTED:
        assert any(k == kind and n.startswith(name) for k, n in kinds), (kind, name)
    for doc in docs:
        spec = doc.get("spec", {}).get("template", {}).get("spec")
        if spec is None:
            continue
        assert spec["securityContext"]["runAsNonRoot"] is True
        for c in spec["containers"]:
            assert c["resources"]["requests"] and c["resources"]["limits"], c["name"]
            assert c["securityContext"]["readOnlyRootFilesystem"] is True
            if c["image"].startswith("aislesight"):
                check_command(c["args"])
    tracker = next(
        d for d in docs if d["kind"] == "Deployment" and d["metadata"]["name"] == "tracker"
    )
    assert tracker["spec"]["replicas"] >= 2
    gateway = next(
        d for d in docs if d["kind"] == "Deployment" and d["metadata"]["name"] == "gateway"
    )
    probes = gateway["spec"]["template"]["spec"]["containers"][0]
    assert probes["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert probes["livenessProbe"]["httpGet"]["path"] == "/healthz"


def test_the_hardened_overlay_runs_every_service_over_tls_with_its_own_role() -> None:
    docs = kustomize(ROOT / "deploy" / "overlays" / "hardened")
    router = next(
        d for d in docs if d["kind"] == "StatefulSet" and d["metadata"]["name"] == "zenoh-router"
    )
    assert router["spec"]["replicas"] >= 2
    assert (
        "/etc/zenoh/router-hardened.json5"
        in router["spec"]["template"]["spec"]["containers"][0]["args"]
    )
    for doc in docs:
        if doc["kind"] not in ("Deployment", "StatefulSet") or doc is router:
            continue
        env = {
            e["name"]: e.get("value")
            for e in doc["spec"]["template"]["spec"]["containers"][0]["env"]
        }
        assert env["AISLESIGHT_ZENOH_CONNECT"].startswith("tls/"), doc["metadata"]["name"]
        assert env["ZENOH_CONFIG"] == "/etc/aislesight/zenoh-client/client.json5"
    secrets = {d["metadata"]["name"].rsplit("-", 1)[0] for d in docs if d["kind"] == "Secret"}
    assert {"zenoh-client-tracker", "zenoh-client-policy-cache", "zenoh-client-gateway"} <= secrets
    secrets_dir = ROOT / "deploy" / "overlays" / "hardened" / "secrets"
    for role in ("tracker", "policy-cache", "gateway"):
        conf = zenoh.Config.from_file(str(secrets_dir / f"{role}.json5"))
        assert conf.get_json("transport/auth/usrpwd/user") == f'"{role}"'


def test_every_service_has_a_command() -> None:
    assert set(SERVICES) | {"simulate", "router"} <= commands()
