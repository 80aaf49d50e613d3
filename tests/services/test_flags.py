import argparse
from pathlib import Path

import pytest

from services.flags import (
    CACHE_DIR_ENV,
    CONNECT_ENV,
    DEFAULT_CONNECT,
    SITE_ENV,
    add_client_flags,
    cache_dir,
    connect_endpoints,
    key_space,
)


def test_a_flag_wins_over_the_environment_which_wins_over_the_default() -> None:
    env = {CONNECT_ENV: "tcp/a:1,,tcp/b:2", SITE_ENV: "dc-1", CACHE_DIR_ENV: "/env/cache"}
    assert connect_endpoints(["tcp/f:3"], env) == ("tcp/f:3",)
    assert connect_endpoints(None, env) == ("tcp/a:1", "tcp/b:2")
    assert connect_endpoints(None, {}) == (DEFAULT_CONNECT,)
    assert key_space("dc-2", env).root == "site/dc-2/aislesight"
    assert key_space(None, env).root == "site/dc-1/aislesight"
    assert key_space(None, {}).root == "aislesight"
    assert cache_dir(Path("/flag"), env) == Path("/flag")
    assert cache_dir(None, env) == Path("/env/cache")
    assert cache_dir(None, {"XDG_CACHE_HOME": "/x"}) == Path("/x/aislesight/policies")


def test_every_client_service_takes_the_same_flags() -> None:
    p = argparse.ArgumentParser()
    add_client_flags(p)
    args = p.parse_args(["--zenoh-connect", "tcp/a:1", "--zenoh-connect", "tcp/b:2", "--site", "s"])
    assert (args.zenoh_connect, args.site, args.zenoh_config) == (["tcp/a:1", "tcp/b:2"], "s", None)
    with pytest.raises(ValueError):
        key_space("a/b", {})
