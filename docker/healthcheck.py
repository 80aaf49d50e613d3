"""The image's HEALTHCHECK: is the service of this container serving?

One image runs every service, so the check finds the container's ``aislesight`` process and
asks what fits it:

- ``gateway``: ``GET /healthz`` on its HTTP port (``--http-port``,
  ``$AISLESIGHT_GATEWAY_HTTP_PORT`` or 8000) answers 200;
- ``tracker``, ``policy-cache``: the service's liveliness token
  (``services/<service>/<instance>``, the instance from ``--instance`` or ``<host>-*``) is
  present on the router, asked with the service's own zenoh settings (``--zenoh-connect``,
  ``--zenoh-config``, ``--site`` or their environment variables);
- anything else (``router``, ``simulate``, ``up``): the process is alive.

Exit status 0 when healthy, 1 otherwise (one line on stdout says why).
"""

from __future__ import annotations

import os
import socket
import sys
import urllib.request
from pathlib import Path

COMMANDS = ("gateway", "tracker", "policy-cache", "simulate", "router", "up")


def service_argv() -> list[str] | None:
    """``[command, *args]`` of the container's aislesight process, if one runs."""
    for proc in sorted(Path("/proc").glob("[0-9]*"), key=lambda p: int(p.name)):
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv if a]
        if state == "Z" or int(proc.name) == os.getpid():
            continue
        for i, word in enumerate(words):
            if Path(word).name == "aislesight" and words[i + 1 : i + 2] in ([c] for c in COMMANDS):
                return words[i + 1 :]
    return None


def flags(argv: list[str], name: str) -> list[str]:
    """Every value of a repeatable ``--name VALUE`` / ``--name=VALUE``, in order."""
    values: list[str] = []
    for i, word in enumerate(argv):
        if word == name and i + 1 < len(argv):
            values.append(argv[i + 1])
        elif word.startswith(name + "="):
            values.append(word.split("=", 1)[1])
    return values


def flag(argv: list[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` (the last one given)."""
    values = flags(argv, name)
    return values[-1] if values else None


def gateway_healthy(argv: list[str]) -> tuple[bool, str]:
    port = flag(argv, "--http-port") or os.environ.get("AISLESIGHT_GATEWAY_HTTP_PORT", "8000")
    url = f"http://127.0.0.1:{port}/healthz"
    try:
        with urllib.request.urlopen(url, timeout=3) as response:
            return response.status == 200, f"{url}: {response.status}"
    except OSError as exc:
        return False, f"{url}: {exc}"


def token_present(argv: list[str]) -> tuple[bool, str]:
    import threading

    from services.session import DEFAULT_ENDPOINT, open_session, zenoh_config_path
    from shared.keys import KeySpace, root_for

    connect = flags(argv, "--zenoh-connect")
    connect = connect or os.environ.get("AISLESIGHT_ZENOH_CONNECT", DEFAULT_ENDPOINT).split(",")
    config = zenoh_config_path(flag(argv, "--zenoh-config"), os.environ)
    site = flag(argv, "--site") or os.environ.get("AISLESIGHT_SITE") or None
    keys = KeySpace(root_for(site))
    instance = flag(argv, "--instance") or f"{socket.gethostname()}-$*"
    key = f"{keys.root}/services/{argv[0]}/{instance}"
    stop = threading.Event()
    threading.Timer(5.0, stop.set).start()
    session = open_session(connect, stop, config_file=config)
    if session is None:
        return False, "no router answered"
    try:
        found = [r for r in session.liveliness().get(key, timeout=3.0) if r.ok is not None]
    finally:
        stop.set()
        session.close()  # type: ignore[no-untyped-call]
    return bool(found), f"{key}: {'present' if found else 'absent'}"


def main() -> int:
    argv = service_argv()
    if argv is None:
        print("no aislesight service runs in this container")
        return 1
    if argv[0] == "gateway":
        ok, why = gateway_healthy(argv)
    elif argv[0] in ("tracker", "policy-cache"):
        ok, why = token_present(argv)
    else:
        ok, why = True, f"{argv[0]} is running"
    print(why)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
