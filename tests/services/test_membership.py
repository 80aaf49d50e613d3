from collections import Counter

from services.tracker.membership import Membership, owner, weight


def test_weights_are_stable_across_processes() -> None:
    # pinned values (BLAKE2b-64 of "t1\0w1", "t2\0w1"): every tracker process, on every
    # machine and Python version, must compute the same owner (not Python's salted ``hash``)
    assert weight("t1", "w1") == 16778897810300048139
    assert weight("t2", "w1") == 7535624640991820928
    assert weight("a", "bc") != weight("ab", "c")  # the separator matters


def test_the_owner_is_the_highest_weight() -> None:
    members = ["t1", "t2", "t3"]
    for w in (f"w{i}" for i in range(50)):
        best = max(members, key=lambda m: weight(m, w))
        assert owner(w, members) == best
    assert owner("w", []) is None


def test_workers_spread_evenly_and_only_the_leavers_move() -> None:
    workers = [f"w{i}" for i in range(3000)]
    three = {w: owner(w, ["t1", "t2", "t3"]) for w in workers}
    counts = Counter(three.values())
    assert all(900 < n < 1100 for n in counts.values()), counts
    two = {w: owner(w, ["t1", "t3"]) for w in workers}
    moved = [w for w in workers if two[w] != three[w]]
    assert moved and all(three[w] == "t2" for w in moved)  # only t2's workers move
    assert len(moved) == counts["t2"]


def test_membership_tracks_changes_and_never_drops_itself() -> None:
    m = Membership("me")
    assert m.members == {"me"} and m.owns("anyone")
    assert m.join("other") and not m.join("other")
    assert m.epoch == 1 and m.members == {"me", "other"}
    owned = {w for w in (f"w{i}" for i in range(200)) if m.owns(w)}
    assert 0 < len(owned) < 200
    assert not m.leave("me") and m.members == {"me", "other"}
    assert m.leave("other") and m.epoch == 2
    assert all(m.owns(f"w{i}") for i in range(200))
