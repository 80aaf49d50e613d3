"""``--zenoh-config FILE`` / ``ZENOH_CONFIG``: every service reads a zenoh configuration file,
and what the file sets wins over the service's own zenoh settings."""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path

import pytest
import zenoh

from services.cli.main import main as cli_main
from services.gateway.settings import load_settings as gateway_settings
from services.policy_cache.settings import load_settings as cache_settings
from services.session import client_config, open_session, router_config, zenoh_config_path
from services.simulator.app import add_arguments, settings_from_args
from services.tracker.settings import load_settings as tracker_settings
from tests.integration.support import free_port


def get(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


@pytest.fixture(autouse=True)
def no_zenoh_config(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("ZENOH_CONFIG", "AISLESIGHT_ZENOH_CONNECT", "AISLESIGHT_GATEWAY_CONFIG_FILE"):
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def tls_file(tmp_path: Path) -> Path:
    """A client file that sets endpoints, a lease and TLS, but not the mode or scouting."""
    path = tmp_path / "client.json5"
    path.write_text(
        "// a comment: JSON5\n"
        "{connect: {endpoints: ['tls/router.site:7447']},\n"
        " transport: {link: {tx: {lease: 4000}, tls: {root_ca_certificate: '/etc/ca.pem'}}}}\n"
    )
    return path


def test_without_a_file_the_services_settings_apply() -> None:
    conf = client_config(["tcp/10.0.0.1:7447"], lease_ms=2000, timestamping=True)
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "connect/timeout_ms") == 1000
    assert get(conf, "transport/link/tx/lease") == 2000
    assert get(conf, "timestamping/enabled") is True


def test_what_the_file_sets_wins_and_the_rest_is_filled_in(tls_file: Path) -> None:
    conf = client_config(["tcp/10.0.0.1:7447"], 2000, True, config_file=tls_file)
    assert get(conf, "connect/endpoints") == ["tls/router.site:7447"]
    assert get(conf, "transport/link/tx/lease") == 4000
    assert get(conf, "transport/link/tls/root_ca_certificate") == "/etc/ca.pem"
    # not in the file: the service's own settings
    assert get(conf, "mode") == "client"
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "timestamping/enabled") is True


def test_a_file_without_endpoints_takes_the_services_endpoints(tmp_path: Path) -> None:
    path = tmp_path / "auth.json5"
    path.write_text('{transport: {auth: {usrpwd: {user: "tracker", password: "pw"}}}}')
    conf = client_config(["tcp/10.0.0.2:7447"], config_file=path)
    assert get(conf, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert get(conf, "transport/auth/usrpwd/user") == "tracker"
    assert get(conf, "transport/link/tx/lease") == 10000  # zenoh's own default


def test_router_config_takes_the_files_listeners(tmp_path: Path) -> None:
    path = tmp_path / "router.json5"
    path.write_text('{listen: {endpoints: ["tcp/127.0.0.1:9"]}}')
    conf = router_config("tcp/0.0.0.0:7447", config_file=path)
    assert get(conf, "mode") == "router"
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:9"]
    assert get(router_config("tcp/0.0.0.0:7447"), "listen/endpoints") == ["tcp/0.0.0.0:7447"]


def test_the_flag_wins_over_the_environment(tmp_path: Path, tls_file: Path) -> None:
    other = tmp_path / "other.json5"
    other.write_text("{}")
    env = {"ZENOH_CONFIG": str(other)}
    assert zenoh_config_path(tls_file, env) == tls_file
    assert zenoh_config_path(None, env) == other
    assert zenoh_config_path(None, {}) is None
    assert zenoh_config_path(None, {"ZENOH_CONFIG": ""}) is None


def test_a_missing_or_invalid_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        zenoh_config_path(tmp_path / "nope.json5", {})
    bad = tmp_path / "bad.json5"
    bad.write_text('{mode: "sideways"}')
    with pytest.raises(ValueError, match=r"bad\.json5"):
        zenoh_config_path(bad, {})


def test_every_service_reads_the_flag_and_the_environment(
    tls_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    flag = ["--zenoh-config", str(tls_file)]
    assert tracker_settings(flag, {}).zenoh_config == tls_file
    assert cache_settings(flag, {}).zenoh_config == tls_file
    assert gateway_settings(flag).zenoh_config == tls_file
    env = {"ZENOH_CONFIG": str(tls_file)}
    assert tracker_settings([], env).zenoh_config == tls_file
    assert cache_settings([], env).zenoh_config == tls_file
    assert tracker_settings([], {}).zenoh_config is None
    p = argparse.ArgumentParser()
    add_arguments(p)
    assert settings_from_args(p.parse_args(flag), {}).zenoh_config == tls_file
    assert settings_from_args(p.parse_args([]), env).zenoh_config == tls_file
    monkeypatch.setenv("ZENOH_CONFIG", str(tls_file))
    assert gateway_settings([]).zenoh_config == tls_file


def test_a_bad_file_stops_a_service_with_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = ["--zenoh-config", str(tmp_path / "missing.json5")]
    for load in (lambda: tracker_settings(missing, {}), lambda: cache_settings(missing, {})):
        with pytest.raises(SystemExit) as exc:
            load()
        assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        gateway_settings(missing)
    assert exc.value.code == 2
    assert "missing.json5 does not exist" in capsys.readouterr().err
    assert cli_main(["router", *missing]) == 2


def test_a_session_reaches_the_router_the_file_names(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path = tmp_path / "client.json5"
    path.write_text(json.dumps({"connect": {"endpoints": [endpoint]}}))
    router = zenoh.open(router_config(endpoint))
    try:
        # the service's own endpoint is wrong: the file's wins
        session = open_session(["tcp/127.0.0.1:1"], threading.Event(), config_file=path)
        assert session is not None
        try:
            assert list(session.info.routers_zid()) == [router.info.zid()]
        finally:
            session.close()  # type: ignore[no-untyped-call]
    finally:
        router.close()  # type: ignore[no-untyped-call]
