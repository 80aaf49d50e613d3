from services.tracker.membership import Membership
from services.tracker.ownership import Moves, members_changed


def test_nothing_moves_while_this_tracker_owns_everything() -> None:
    owns_all = Membership("solo").owns
    assert members_changed(owns_all, ["a"], ["h"], ["e"], ["e"]) == Moves(acquire=("e",))


def test_a_joining_tracker_takes_its_share_and_a_leaving_one_gives_it_back() -> None:
    here, there = Membership("t1"), Membership("t2")
    for m in (here, there):
        m.join("t1")
        m.join("t2")
    workers = [f"w{i}" for i in range(200)]
    mine = [w for w in workers if here.owns(w)]
    theirs = [w for w in workers if not here.owns(w)]
    assert mine and theirs and all(there.owns(w) for w in theirs)
    # t1 tracked every worker alone, then t2 joined: t1 hands t2's share over
    joined = members_changed(here.owns, workers, [], [], [])
    assert joined == Moves(release=tuple(theirs))
    # held poses and take-overs follow the same owner
    moved = members_changed(here.owns, mine, theirs[:3], theirs[3:6] + mine[:2], theirs[6:8])
    assert moved.unhold == tuple(theirs[:3])
    assert moved.acquire == tuple(mine[:2])
    assert moved.unacquire == tuple(theirs[6:8])
    # t2 left again: t1 takes every worker it buffered back
    here.leave("t2")
    assert members_changed(here.owns, mine, [], theirs, []) == Moves(acquire=tuple(theirs))
