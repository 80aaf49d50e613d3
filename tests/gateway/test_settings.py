"""Gateway settings: flags > environment > settings file > defaults; API keys are secrets."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.gateway.settings import load_settings


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    names = ("AISLESIGHT_ZENOH_CONNECT", "AISLESIGHT_SITE", "AISLESIGHT_GATEWAY_HTTP_PORT",
             "AISLESIGHT_GATEWAY_CONFIG_FILE", "AISLESIGHT_GATEWAY_WRITE_API_KEYS")  # fmt: skip
    for name in names:
        monkeypatch.delenv(name, raising=False)


def test_defaults() -> None:
    s = load_settings([])
    assert (s.http_host, s.http_port) == ("127.0.0.1", 8000)
    assert s.zenoh_connect == ("tcp/127.0.0.1:7447",)
    assert s.keys.root == "aislesight" and s.cors_origins == ()


def test_flags_beat_the_environment_which_beats_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    conf = tmp_path / "gateway.toml"
    conf.write_text('http_port = 7000\nstale_after_s = 3.5\nsite = "dc-1"\n')
    assert load_settings(["--config", str(conf)]).http_port == 7000
    monkeypatch.setenv("AISLESIGHT_GATEWAY_HTTP_PORT", "7100")
    monkeypatch.setenv("AISLESIGHT_ZENOH_CONNECT", "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447")
    s = load_settings(["--config", str(conf)])
    assert s.http_port == 7100 and s.stale_after_s == 3.5
    assert s.zenoh_connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    assert s.keys.root == "site/dc-1/aislesight"
    s = load_settings(["--config", str(conf), "--http-port", "7200", "--zenoh-connect", "tcp/h:1"])
    assert s.http_port == 7200 and s.zenoh_connect == ("tcp/h:1",)


def test_a_json_settings_file_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    conf = tmp_path / "gateway.json"
    conf.write_text('{"history": 9, "cors_origins": ["http://wms.local"]}')
    monkeypatch.setenv("AISLESIGHT_GATEWAY_CONFIG_FILE", str(conf))
    s = load_settings([])
    assert s.history == 9 and s.cors_origins == ("http://wms.local",)


def test_api_keys_from_a_file_and_the_environment_are_never_shown(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    keys = tmp_path / "keys"
    keys.write_text("# role key\nwrite s3cret-w\nread s3cret-r  # the WMS\n\n")
    monkeypatch.setenv("AISLESIGHT_GATEWAY_WRITE_API_KEYS", "env-w1,env-w2")
    s = load_settings(["--api-keys-file", str(keys)])
    assert s.api_keys() == (("s3cret-r",), ("env-w1", "env-w2", "s3cret-w"))
    shown = repr(s) + str(s) + s.model_dump_json()
    assert "s3cret" not in shown and "env-w1" not in shown


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["--http-port", "70000"], "http_port"),
        (["--site", "a/b"], "not a valid key chunk"),
        (["--stale-after-s", "0"], "stale_after_s"),
        (["--config", "/nonexistent/gateway.toml"], "does not exist"),
    ],
)
def test_a_bad_setting_exits_2_naming_it(
    argv: list[str], problem: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        load_settings(argv)
    assert exc.value.code == 2
    assert problem in capsys.readouterr().err


def test_a_bad_keys_file_line_names_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    keys = tmp_path / "keys"
    keys.write_text("write ok\nadmin nope\n")
    with pytest.raises(SystemExit):
        load_settings(["--api-keys-file", str(keys)])
    assert f"{keys}:2: expected 'read KEY' or 'write KEY'" in capsys.readouterr().err
