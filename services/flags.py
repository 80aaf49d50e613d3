"""The flags and environment variables every service shares, spelled once.

``--zenoh-connect`` (``AISLESIGHT_ZENOH_CONNECT``, comma-separated), ``--zenoh-config``
(``ZENOH_CONFIG``), ``--site`` (``AISLESIGHT_SITE``) and the policy cache directory
(``--cache-dir``, ``AISLESIGHT_CACHE_DIR``): each service adds the flags it takes with the
``add_*`` functions and reads their values, with the environment as fallback, with the others.
A flag always wins over the environment, the environment over the default.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NoReturn

from services.session import DEFAULT_ENDPOINT, ZENOH_CONFIG_ENV, zenoh_config_path
from shared.keys import KeySpace, root_for

CONNECT_ENV = "AISLESIGHT_ZENOH_CONNECT"
SITE_ENV = "AISLESIGHT_SITE"
CACHE_DIR_ENV = "AISLESIGHT_CACHE_DIR"
DEFAULT_CONNECT = DEFAULT_ENDPOINT
"""Where a service connects when neither the flag nor the environment names a router."""
DEFAULT_LISTEN = DEFAULT_ENDPOINT
"""Where ``aislesight up`` and ``aislesight router`` listen by default."""
ZENOH_CONFIG_HELP = (
    f"zenoh configuration file (JSON5; env {ZENOH_CONFIG_ENV}): TLS, credentials and other "
    "transport settings; what it sets wins over the other zenoh flags"
)


def refuse(p: argparse.ArgumentParser, message: object) -> NoReturn:
    """Exit with status 2 after one line, ``PROG: error: MESSAGE``: for a flag's value (a file,
    a number out of range) refused after parsing, where argparse's ``error`` would print the
    whole usage before it."""
    p.exit(2, f"{p.prog}: error: {' '.join(str(message).split())}\n")


def add_zenoh_connect(p: argparse.ArgumentParser) -> None:
    """``--zenoh-connect ENDPOINT`` (repeatable); read it with :func:`connect_endpoints`."""
    p.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint, repeatable (env {CONNECT_ENV}, comma-separated; "
        f"default {DEFAULT_CONNECT})",
    )


def add_zenoh_config(p: argparse.ArgumentParser, help_text: str = ZENOH_CONFIG_HELP) -> None:
    """``--zenoh-config FILE``; read it with :func:`zenoh_config`."""
    p.add_argument("--zenoh-config", metavar="FILE", help=help_text)


def add_site(p: argparse.ArgumentParser) -> None:
    """``--site NAME``; read it with :func:`key_space`."""
    p.add_argument("--site", help="site name: keys live under site/<name>/aislesight")


def add_client_flags(p: argparse.ArgumentParser) -> None:
    """What every client service takes: ``--zenoh-connect``, ``--zenoh-config``, ``--site``."""
    add_zenoh_connect(p)
    add_zenoh_config(p)
    add_site(p)


def connect_endpoints(flag: Sequence[str] | None, env: Mapping[str, str]) -> tuple[str, ...]:
    """The router endpoints: the flags, else ``$AISLESIGHT_ZENOH_CONNECT``, else the default.

    >>> connect_endpoints(None, {CONNECT_ENV: "tcp/a:1,tcp/b:2"})
    ('tcp/a:1', 'tcp/b:2')
    """
    if flag:
        return tuple(flag)
    return tuple(e for e in env.get(CONNECT_ENV, DEFAULT_CONNECT).split(",") if e)


def key_space(site: str | None, env: Mapping[str, str]) -> KeySpace:
    """The key space of ``--site``, else ``$AISLESIGHT_SITE``, else the default root.

    Raises:
        ValueError: the site name is not a valid key chunk.
    """
    return KeySpace(root_for(site or env.get(SITE_ENV) or None))


def zenoh_config(flag: Path | str | None, env: Mapping[str, str]) -> Path | None:
    """The zenoh configuration file of ``--zenoh-config``, else ``$ZENOH_CONFIG``
    (:func:`services.session.zenoh_config_path`).

    Raises:
        ValueError: the file does not exist or zenoh does not accept it.
    """
    return zenoh_config_path(flag, env)


def cache_dir(flag: Path | None, env: Mapping[str, str]) -> Path:
    """The policy cache directory: ``--cache-dir``, else ``$AISLESIGHT_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/aislesight/policies`` (``~/.cache`` without ``XDG_CACHE_HOME``)."""
    if flag is not None:
        return Path(flag)
    if env.get(CACHE_DIR_ENV):
        return Path(env[CACHE_DIR_ENV])
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aislesight" / "policies"
