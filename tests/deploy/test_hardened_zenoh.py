"""The hardened zenoh configuration, for real on loopback: the shipped router and client files
(``deploy/zenoh/*-hardened.json5``) with a throwaway CA, a TLS listener with mutual
authentication, user/password authentication and the access-control list.

Only the paths (certificates, users file) and the listen port are replaced; the rules are the
shipped ones."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from tests.deploy.pki import Authority, Issued
from tests.integration.support import free_port

ROOT = Path(__file__).resolve().parents[2]
ZENOH_DIR = ROOT / "deploy" / "zenoh"
ROLES = ("pose-source", "tracker", "policy-cache", "gateway", "reader")
SETTLE_S = 0.5


@dataclass
class Site:
    endpoint: str
    ca: Authority
    client: Issued
    passwords: dict[str, str]
    folder: Path

    def config(
        self, user: str | None, password: str | None = None, client: Issued | None = None
    ) -> zenoh.Config:
        """The shipped client file, pointed at this site; ``user=None``: no credentials."""
        conf = zenoh.Config.from_file(str(ZENOH_DIR / "client-hardened.json5"))
        issued = client or self.client
        tls = {
            "root_ca_certificate": str(self.ca.cert),
            "connect_certificate": str(issued.cert),
            "connect_private_key": str(issued.key),
        }
        for key, value in tls.items():
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
        conf.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        conf.insert_json5("connect/timeout_ms", "3000")
        if user is None:
            conf.insert_json5("transport/auth/usrpwd", json.dumps({}))
        else:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            pw = self.passwords[user] if password is None else password
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(pw))
        return conf

    def open(self, user: str, **kwargs: object) -> zenoh.Session:
        return zenoh.open(self.config(user, **kwargs))  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    folder = tmp_path_factory.mktemp("hardened")
    ca = Authority(folder / "tls")
    server = ca.issue("router", server=True, names=("localhost", "127.0.0.1"))
    client = ca.issue("aislesight-service", server=False)
    passwords = {role: f"pw-{role}-{i}" for i, role in enumerate(ROLES)}
    users = folder / "zenoh-users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router-hardened.json5"))
    port = free_port()
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for key, value in {
        "root_ca_certificate": ca.cert,
        "listen_certificate": server.cert,
        "listen_private_key": server.key,
        "connect_certificate": server.cert,
        "connect_private_key": server.key,
    }.items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(value)))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    router = zenoh.open(conf)
    try:
        yield Site(f"tls/localhost:{port}", ca, client, passwords, folder)
    finally:
        router.close()  # type: ignore[no-untyped-call]


class Inbox:
    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.keys: list[str] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def wait_for(self, key: str, timeout_s: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if key in self.keys:
                    return True
            time.sleep(0.02)
        return False


def replies(session: zenoh.Session, key: str) -> list[str]:
    """The ok replies other sessions give to ``get key`` (never this session's own)."""
    got = []
    for reply in session.get(key, timeout=2.0, allowed_destination=zenoh.Locality.REMOTE):
        if reply.ok is not None:
            got.append(reply.ok.payload.to_bytes().decode())
    return got


def test_a_client_with_the_sites_certificate_and_its_password_gets_through(site: Site) -> None:
    with site.open("reader") as reader, site.open("tracker") as tracker:
        inbox = Inbox(reader, "aislesight/workers/*/intent")
        time.sleep(SETTLE_S)
        tracker.put("aislesight/workers/w1/intent", b"{}")
        tracker.put("site/dc-1/aislesight/workers/w1/intent", b"{}")
        assert inbox.wait_for("aislesight/workers/w1/intent")


@pytest.mark.parametrize(
    "case", ["wrong password", "unknown user", "no credentials", "no certificate", "other CA"]
)
def test_a_client_without_the_right_credentials_is_refused(site: Site, case: str) -> None:
    if case == "wrong password":
        conf = site.config("tracker", password="guess")
    elif case == "unknown user":
        conf = site.config("tracker", password="x")
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps("intruder"))
    elif case == "no credentials":
        conf = site.config(None)
    elif case == "no certificate":
        conf = site.config("tracker")
        conf.insert_json5("transport/link/tls/connect_certificate", "null")
        conf.insert_json5("transport/link/tls/connect_private_key", "null")
    else:
        rogue = Authority(site.folder / "rogue", name="rogue CA")
        conf = site.config("tracker", client=rogue.issue("intruder", server=False))
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()


def test_a_pose_source_may_put_poses_but_an_intent_it_publishes_is_denied(site: Site) -> None:
    with site.open("reader") as reader, site.open("pose-source") as source:
        intents = Inbox(reader, "aislesight/workers/*/intent")
        poses = Inbox(reader, "aislesight/workers/*/pose")
        time.sleep(SETTLE_S)
        source.put("aislesight/workers/forged/intent", b"{}")
        source.put("aislesight/workers/w2/pose", b"{}")
        assert poses.wait_for("aislesight/workers/w2/pose")
        assert not intents.wait_for("aislesight/workers/forged/intent", timeout_s=1.0)


def test_a_pose_source_may_not_read(site: Site) -> None:
    with site.open("tracker") as tracker, site.open("pose-source") as source:
        spy = Inbox(source, "aislesight/**")
        time.sleep(SETTLE_S)
        tracker.put("aislesight/workers/w3/intent", b"{}")
        assert not spy.wait_for("aislesight/workers/w3/intent", timeout_s=1.0)


def test_only_the_policy_cache_answers_policy_queries(site: Site) -> None:
    with (
        site.open("policy-cache") as cache,
        site.open("tracker") as tracker,
        site.open("reader") as reader,
    ):
        key = "aislesight/policy/paper-20x20"
        cache.declare_queryable(key, lambda q: q.reply(key, b"cache"))
        tracker.declare_queryable(key, lambda q: q.reply(key, b"impostor"))
        # the declarations reach the router at their own pace (a loaded machine): wait for the
        # cache's answer, then the answers are exactly the cache's, whoever asks
        deadline = time.monotonic() + 10.0
        while not replies(reader, key) and time.monotonic() < deadline:
            time.sleep(SETTLE_S)
        assert replies(reader, key) == ["cache"]
        assert replies(tracker, key) == ["cache"]


def test_a_tracker_may_not_announce_layouts(site: Site) -> None:
    with site.open("reader") as reader, site.open("tracker") as tracker:
        inbox = Inbox(reader, "aislesight/layouts/**")
        time.sleep(SETTLE_S)
        tracker.put("aislesight/layouts/active", b"{}")
        assert not inbox.wait_for("aislesight/layouts/active", timeout_s=1.0)
        with site.open("policy-cache") as cache:
            time.sleep(SETTLE_S)
            cache.put("aislesight/layouts/active", b"{}")
            assert inbox.wait_for("aislesight/layouts/active")


@pytest.mark.parametrize(
    ("role", "key", "allowed"),
    [
        ("tracker", "aislesight/layouts/evil", False),  # a tracker cannot register layouts
        ("tracker", "site/dc-1/aislesight/layouts/evil", False),
        ("tracker", "aislesight/policy/evil/status", False),
        ("pose-source", "aislesight/layouts/evil", False),
        ("pose-source", "aislesight/workers/w4/rejected", False),
        ("pose-source", "aislesight/rejected", False),
        ("pose-source", "aislesight/services/tracker/t1/stats", False),
        ("pose-source", "aislesight/pinned/p/workers/w4/intent", False),
        ("reader", "aislesight/workers/w4/pose", False),
        ("gateway", "aislesight/layouts/evil", True),  # the role that may: the check can fail
        ("tracker", "aislesight/workers/w4/rejected", True),
    ],
)
def test_each_role_puts_only_what_its_rules_allow(
    site: Site, role: str, key: str, allowed: bool
) -> None:
    with site.open("reader") as reader, site.open(role) as sender:
        inbox = Inbox(
            reader, "site/*/aislesight/**" if key.startswith("site/") else "aislesight/**"
        )
        time.sleep(SETTLE_S)
        sender.put(key, b"{}")
        assert inbox.wait_for(key, timeout_s=5.0 if allowed else 1.0) is allowed
