"""Settings of the gateway: flags > environment (``AISLESIGHT_GATEWAY_*``, plus the variables
every service reads) > an optional JSON or TOML file > defaults. Nothing is read at import.

API keys are secrets: they come from the environment, the settings file or a keys file
(``--api-keys-file``: one ``<role> <key>`` per line, role ``read`` or ``write``, ``#``
comments), are held as ``SecretStr`` and never logged or shown.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import AliasChoices, Field, SecretStr, ValidationError, field_validator
from pydantic_settings import (
    BaseSettings,
    JsonConfigSettingsSource,
    NoDecode,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from services.flags import CONNECT_ENV, DEFAULT_CONNECT, SITE_ENV
from services.session import ZENOH_CONFIG_ENV, zenoh_config_path
from shared.keys import KeySpace, check_id, root_for

CommaList = Annotated[tuple[str, ...], NoDecode]


def _split(value: Any) -> Any:
    if isinstance(value, str):
        return tuple(v.strip() for v in value.split(",") if v.strip())
    return value


class GatewaySettings(BaseSettings):
    """Everything the gateway needs (see ``docs/gateway.md`` for each setting)."""

    model_config = SettingsConfigDict(
        env_prefix="AISLESIGHT_GATEWAY_", extra="forbid", frozen=True, populate_by_name=True
    )

    http_host: str = "127.0.0.1"
    http_port: int = Field(default=8000, ge=0, le=65535)
    zenoh_connect: CommaList = Field(
        default=(DEFAULT_CONNECT,),
        validation_alias=AliasChoices("zenoh_connect", CONNECT_ENV),
        min_length=1,
    )
    zenoh_config: Path | None = Field(
        default=None, validation_alias=AliasChoices("zenoh_config", ZENOH_CONFIG_ENV)
    )
    """A zenoh configuration file, the base of the session's config (what it sets wins)."""
    site: str | None = Field(default=None, validation_alias=AliasChoices("site", SITE_ENV))
    instance: str | None = None
    stale_after_s: float = Field(default=10.0, gt=0)
    history: int = Field(default=64, ge=1, le=10_000)
    """Estimates kept per worker (``/history``, SSE catch-up)."""
    max_workers: int = Field(default=100_000, ge=1)
    forget_after_s: float = Field(default=600.0, gt=0)
    """A worker with no estimate for this long is forgotten (expired ones at once)."""
    sse_buffer: int = Field(default=32_768, ge=16)
    """Events kept for SSE clients; a client further behind than this is dropped."""
    sse_flush_s: float = Field(default=0.02, ge=0)
    """Each SSE client is sent at most one write per this interval (what arrived meanwhile
    goes in that write): 100 clients cost 100 writes per interval, whatever the rate."""
    sse_ping_s: float = Field(default=15.0, gt=0)
    sse_write_timeout_s: float = Field(default=10.0, gt=0)
    """A write to an SSE client that does not complete within this drops the client (it has
    stopped reading) and aborts its connection."""
    sse_retry_ms: int = Field(default=2000, ge=0)
    max_body_bytes: int = Field(default=4 * 1024 * 1024, ge=1024)
    request_timeout_s: float = Field(default=5.0, gt=0)
    stats_period_s: float = Field(default=5.0, gt=0)
    read_requires_key: bool = False
    write_api_keys: Annotated[tuple[SecretStr, ...], NoDecode] = ()
    read_api_keys: Annotated[tuple[SecretStr, ...], NoDecode] = ()
    api_keys_file: Path | None = None
    cors_origins: CommaList = ()
    graceful_shutdown_s: float = Field(default=3.0, ge=0)
    parent_pid: int | None = None
    config_file: Path | None = None

    _split_lists = field_validator(
        "zenoh_connect", "cors_origins", "write_api_keys", "read_api_keys", mode="before"
    )(_split)

    @field_validator("zenoh_config")
    @classmethod
    def _zenoh_config(cls, value: Path | None) -> Path | None:
        return zenoh_config_path(value, {})

    @field_validator("site", "instance")
    @classmethod
    def _valid_id(cls, value: str | None) -> str | None:
        return None if value is None else check_id(value, "id")

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        """Flags (init), then the environment, then the settings file."""
        return (
            init_settings,
            env_settings,
            JsonConfigSettingsSource(settings_cls),
            TomlConfigSettingsSource(settings_cls),
        )

    @property
    def keys(self) -> KeySpace:
        """The key space (root, optional site)."""
        return KeySpace(root_for(self.site))

    def api_keys(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(read_keys, write_keys)`` as plain strings (the keys file's included).

        Raises:
            ValueError: a keys file line that is not ``read KEY`` or ``write KEY``.
        """
        read = [k.get_secret_value() for k in self.read_api_keys]
        write = [k.get_secret_value() for k in self.write_api_keys]
        if self.api_keys_file is not None:
            lines = read_text_file(self.api_keys_file, "API keys file").splitlines()
            if not any(line.split("#", 1)[0].strip() for line in lines):
                raise ValueError(
                    f"{self.api_keys_file}: no keys (one 'read KEY' or 'write KEY' a line)"
                )
            for n, line in enumerate(lines, 1):
                parts = line.split("#", 1)[0].split()
                if not parts:
                    continue
                if len(parts) != 2 or parts[0] not in ("read", "write"):
                    raise ValueError(
                        f"{self.api_keys_file}:{n}: expected 'read KEY' or 'write KEY'"
                    )
                (read if parts[0] == "read" else write).append(parts[1])
        return tuple(k for k in read if k), tuple(k for k in write if k)


def read_text_file(path: Path, what: str) -> str:
    """A UTF-8 text file's contents.

    Raises:
        ValueError: it cannot be read, or is not UTF-8 (the message names the file and line).
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ValueError(f"{path}:{line}: {what} is not UTF-8 text") from None


def check_settings_file(path: Path, kind: str) -> None:
    """Raise ``ValueError`` naming the file and line unless it is a JSON object or a TOML
    table (``kind``: ``json_file`` or ``toml_file``)."""
    text = read_text_file(path, "settings file")
    if kind == "toml_file":
        try:
            tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        return
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise ValueError(f"{path}: not valid JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}:1: settings must be a JSON object, got {type(doc).__name__}")


def with_config_file(path: Path | None) -> type[GatewaySettings]:
    """The settings class reading ``path`` (JSON or TOML, by suffix) below the environment."""
    if path is None:
        return GatewaySettings
    kind = "toml_file" if path.suffix.lower() == ".toml" else "json_file"
    if not path.is_file():
        raise ValueError(f"settings file {path} does not exist")
    check_settings_file(path, kind)

    config: dict[str, Any] = {**GatewaySettings.model_config, kind: path}

    class FileSettings(GatewaySettings):
        model_config = SettingsConfigDict(**config)  # type: ignore[typeddict-item]

    return FileSettings


FLAGS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("--http-host", {"help": "address to listen on (default 127.0.0.1)"}),
    ("--http-port", {"type": int, "help": "port to listen on (default 8000)"}),
    (
        "--zenoh-connect",
        {
            "action": "append",
            "metavar": "ENDPOINT",
            "help": f"router endpoint, repeatable (env {CONNECT_ENV}; default {DEFAULT_CONNECT})",
        },
    ),
    (
        "--zenoh-config",
        {
            "type": Path,
            "metavar": "FILE",
            "help": f"zenoh configuration file (JSON5; env {ZENOH_CONFIG_ENV}): TLS, "
            "credentials; what it sets wins over --zenoh-connect",
        },
    ),
    ("--site", {"help": "site name: keys live under site/<name>/aislesight"}),
    ("--instance", {"help": "instance id (default <host>-<pid>)"}),
    ("--stale-after-s", {"type": float, "help": "a worker is stale after this long (10)"}),
    ("--history", {"type": int, "help": "estimates kept per worker (64)"}),
    ("--api-keys-file", {"type": Path, "help": "API keys, one 'read|write KEY' per line"}),
    ("--read-requires-key", {"action": "store_true", "help": "reads need an API key too"}),
    ("--cors-origins", {"help": "comma-separated origins allowed by CORS (default: CORS off)"}),
    ("--stats-period-s", {"type": float}),
    ("--parent-pid", {"type": int, "help": "exit when this process is gone"}),
    ("--config", {"type": Path, "dest": "config_file", "help": "settings file (JSON or TOML)"}),
)


def parser() -> argparse.ArgumentParser:
    """The flags of ``python -m services.gateway`` (each also a setting: see docs)."""
    p = argparse.ArgumentParser(
        prog="python -m services.gateway",
        description="REST, live events, metrics and a dashboard over the zenoh contract.",
        argument_default=argparse.SUPPRESS,
    )
    for flag, options in FLAGS:
        p.add_argument(flag, **options)
    return p


def load_settings(argv: Sequence[str] | None = None) -> GatewaySettings:
    """Settings from flags, then the process environment, then the settings file, then
    defaults. Exits with status 2 and one line naming the setting when a value is invalid."""
    p = parser()
    flags = dict(vars(p.parse_args(argv)))
    if "zenoh_connect" in flags:
        flags["zenoh_connect"] = tuple(flags["zenoh_connect"])
    config = flags.get("config_file") or os.environ.get("AISLESIGHT_GATEWAY_CONFIG_FILE")
    try:
        settings = with_config_file(None if config is None else Path(config))(**flags)
        settings.api_keys()
    except (ValidationError, ValueError, OSError) as exc:
        print(f"{p.prog}: error: {_one_line(exc)}", file=sys.stderr)
        raise SystemExit(2) from None
    return settings


def _one_line(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        return "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'settings'}: {e['msg']}" for e in exc.errors()
        )
    return " ".join(str(exc).split())
