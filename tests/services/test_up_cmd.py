"""``aislesight up``'s flags and the command lines of its children."""

from __future__ import annotations

import argparse
import doctest
from pathlib import Path

import pytest

from services.cli import up_cmd
from services.cli.main import build_parser


def parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["up", *argv])


def test_doctests() -> None:
    assert doctest.testmod(up_cmd).failed == 0


def test_the_gateway_flags_default_to_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    args = parse()
    assert (args.http_host, args.http_port, args.no_gateway) == ("127.0.0.1", 8000, False)
    assert args.status_period_s == 5.0
    monkeypatch.setenv("AISLESIGHT_GATEWAY_HTTP_HOST", "0.0.0.0")
    monkeypatch.setenv("AISLESIGHT_GATEWAY_HTTP_PORT", "9001")
    args = parse()
    assert (args.http_host, args.http_port) == ("0.0.0.0", 9001)
    args = parse("--http-port", "9002")
    assert args.http_port == 9002


def test_children_get_the_common_flags_and_the_gateway_its_own() -> None:
    args = parse("--trackers", "2", "--site", "dc-3", "--http-port", "8123",
                 "--zenoh-listen", "tcp/0.0.0.0:7000")  # fmt: skip
    commands = up_cmd.child_commands(args, Path("cache"), parent_pid=42)
    assert list(commands) == ["policy_cache", "tracker-1", "tracker-2", "gateway", "simulator"]
    common = ["--zenoh-connect", "tcp/127.0.0.1:7000", "--parent-pid", "42", "--site", "dc-3"]
    for cmd in commands.values():
        assert cmd[-len(common) :] == common
    gateway = commands["gateway"]
    assert gateway[1:3] == ["-m", "services.gateway"]
    assert gateway[3:7] == ["--http-host", "127.0.0.1", "--http-port", "8123"]
    without = up_cmd.child_commands(parse("--no-gateway", "--no-demo"), Path("c"), 1)
    assert list(without) == ["policy_cache", "tracker"]


@pytest.mark.parametrize(
    "argv", [("--trackers", "0"), ("--status-period-s", "-1"), ("--http-port", "0")]
)
def test_bad_flags_exit_with_status_2(argv: tuple[str, ...]) -> None:
    assert up_cmd.run(parse(*argv)) == 2
