import pytest

from shared.keys import DEFAULT_ROOT, KeySpace, check_id, pool_name, root_for, valid_id

K = KeySpace()


def test_every_key_under_the_default_root() -> None:
    assert K.root == DEFAULT_ROOT == "aislesight"
    assert K.worker_pose("w1") == "aislesight/workers/w1/pose"
    assert K.worker_intent("w1") == "aislesight/workers/w1/intent"
    assert K.worker_rejected("w1") == "aislesight/workers/w1/rejected"
    assert K.all_poses() == "aislesight/workers/*/pose"
    assert K.all_intents() == "aislesight/workers/*/intent"
    assert K.all_rejected() == "aislesight/workers/*/rejected"
    assert K.layout("aisle-3") == "aislesight/layouts/aisle-3"
    assert K.layouts_active() == "aislesight/layouts/active"
    assert K.all_layouts() == "aislesight/layouts/*"
    assert K.policy("aisle-3") == "aislesight/policy/aisle-3"
    assert K.policy_status("aisle-3") == "aislesight/policy/aisle-3/status"
    assert K.all_policies() == "aislesight/policy/*"
    assert K.all_policy_status() == "aislesight/policy/*/status"
    assert K.service("tracker", "host-12") == "aislesight/services/tracker/host-12"
    assert K.service_stats("tracker", "host-12") == "aislesight/services/tracker/host-12/stats"
    assert K.all_services() == "aislesight/services/*/*"
    assert K.all_services("tracker") == "aislesight/services/tracker/*"


def test_site_prefix() -> None:
    site = KeySpace(root_for("dc-3"))
    assert site.root == "site/dc-3/aislesight"
    assert site.worker_pose("w1") == "site/dc-3/aislesight/workers/w1/pose"
    assert site.worker_of("site/dc-3/aislesight/workers/w1/pose", "pose") == "w1"
    assert site.worker_of("aislesight/workers/w1/pose", "pose") is None
    assert root_for(None) == "aislesight"
    with pytest.raises(ValueError, match="site"):
        root_for("a/b")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "w$1", "a?b", "a#b", "x" * 129, "a b"])
def test_ids_that_are_not_one_chunk_are_refused(bad: str) -> None:
    assert not valid_id(bad)
    with pytest.raises(ValueError, match="worker id"):
        K.worker_pose(bad)
    with pytest.raises(ValueError):
        K.policy(bad)


def test_active_is_reserved_and_good_ids_pass() -> None:
    with pytest.raises(ValueError, match="reserved"):
        K.layout("active")
    for good in ("w1", "paper-20x20", "G_1.a:b@c+d=e~f", "x" * 128):
        assert check_id(good) == good


def test_parsing_is_the_inverse_of_building() -> None:
    for w in ("w1", "sim-7", "a.b"):
        assert K.worker_of(K.worker_pose(w), "pose") == w
        assert K.worker_of(K.worker_intent(w), "intent") == w
        assert K.worker_of(K.worker_pose(w), "intent") is None
    assert K.layout_of(K.layout("aisle-3")) == "aisle-3"
    assert K.layout_of(K.layouts_active()) == "active"
    assert K.policy_of(K.policy("aisle-3")) == "aisle-3"
    assert K.policy_of(K.policy_status("aisle-3")) is None
    assert K.policy_status_of(K.policy_status("aisle-3")) == "aisle-3"
    assert K.policy_status_of(K.policy("aisle-3")) is None
    assert K.worker_of("aislesight/workers/a/b/pose", "pose") is None
    assert K.worker_of("aislesight/workers/*/pose", "pose") is None
    assert K.layout_of("aislesight/layouts") is None


def test_bad_roots_are_refused() -> None:
    for bad in ("", "a//b", "a/*", "/a"):
        with pytest.raises(ValueError, match="root"):
            KeySpace(bad)


def test_a_pinned_pool_publishes_in_a_namespace_of_its_own() -> None:
    """One key, one seq stream: what trackers pinned to a layout publish names the layout;
    poses and alive tokens are everyone's."""
    assert K.worker_intent("w1", "L") == "aislesight/pinned/L/workers/w1/intent"
    assert K.worker_rejected("w1", "L") == "aislesight/pinned/L/workers/w1/rejected"
    assert K.worker_expired("w1", "L") == "aislesight/pinned/L/workers/w1/expired"
    assert K.worker_handover("w1", "L") == "aislesight/pinned/L/workers/w1/handover"
    assert K.worker_tracked("w1", "i", "L") == "aislesight/pinned/L/workers/w1/tracked/i"
    assert K.all_intents("L") == "aislesight/pinned/L/workers/*/intent"
    assert K.all_tracked("L") == "aislesight/pinned/L/workers/*/tracked/*"
    assert K.all_expired("L") == "aislesight/pinned/L/workers/*/expired"
    assert K.all_handovers("L") == "aislesight/pinned/L/workers/*/handover"
    assert K.all_rejected("L") == "aislesight/pinned/L/workers/*/rejected"
    assert K.rejected() == "aislesight/rejected"
    assert K.rejected("L") == "aislesight/pinned/L/rejected"
    assert K.pinned_tracker("L", "i") == "aislesight/pinned/L/trackers/i"
    assert K.all_pinned_trackers() == "aislesight/pinned/*/trackers/*"
    assert K.pinned_tracker_of(K.pinned_tracker("L", "i")) == ("L", "i")
    assert K.pinned_tracker_of(K.tracker_member("layout-L", "i")) is None
    assert K.worker_of(K.worker_intent("w1", "L"), "intent", "L") == "w1"
    assert K.worker_of(K.worker_intent("w1", "L"), "intent") is None
    assert K.worker_of(K.worker_intent("w1"), "intent", "L") is None
    assert K.tracked_of(K.worker_tracked("w1", "i", "L"), "L") == ("w1", "i")
    assert K.tracked_of(K.worker_tracked("w1", "i", "L")) is None
    assert K.tracked_of(K.worker_tracked("w1", "i")) == ("w1", "i")
    with pytest.raises(ValueError, match="reserved"):
        K.worker_intent("w1", "active")
    assert K.layout_requests() == "aislesight/layouts/**"


def test_the_pool_name_rule() -> None:
    assert pool_name(None) == "active"
    assert pool_name("aisle-7") == "layout-aisle-7"
    with pytest.raises(ValueError):
        pool_name("a/b")


def test_an_id_may_not_start_with_at_since_no_wildcard_would_match_it() -> None:
    import zenoh

    from shared.keys import check_id, valid_id

    assert not zenoh.KeyExpr("a/*/b").intersects(zenoh.KeyExpr("a/@x/b"))  # the reason
    assert not valid_id("@x") and valid_id("x@y") and valid_id("x@")
    with pytest.raises(ValueError, match="not starting with @"):
        check_id("@w1", "worker id")


def test_service_stats_and_service_tokens_are_spelled_and_parsed_here() -> None:
    keys = KeySpace(root_for("dc-1"))
    assert keys.all_service_stats() == "site/dc-1/aislesight/services/*/*/stats"
    assert keys.service_of(keys.service("tracker", "t-1")) == ("tracker", "t-1")
    assert keys.service_of(keys.service_stats("tracker", "t-1")) is None
    assert keys.service_of("aislesight/services/tracker/t-1") is None  # another root
