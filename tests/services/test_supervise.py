"""``up``'s restart decisions and its children's supervision, with an injected clock."""

from __future__ import annotations

import doctest
from collections.abc import Sequence
from typing import Any

import pytest

from services.cli import supervise
from services.cli.children import Children
from services.cli.supervise import (
    ChildState,
    RestartPolicy,
    backoff_s,
    due,
    exited,
    gave_up,
    started,
)

POLICY = RestartPolicy()


def test_doctests() -> None:
    assert doctest.testmod(supervise).failed == 0


def test_backoff_doubles_from_half_a_second_up_to_ten() -> None:
    assert [backoff_s(k, POLICY) for k in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0]
    assert backoff_s(0, POLICY) == 0.5


def test_quick_exits_back_off_and_give_up_at_the_fifth() -> None:
    state, now, delays = started(None, 0.0), 0.0, []
    for k in range(1, 6):
        now += 1.0  # each run lasts 1 s: a start-up failure
        state = exited(state, now, POLICY)
        assert state.quick_exits == k
        if k < 5:
            assert not gave_up(state, POLICY)
            assert state.restart_at_s is not None
            delays.append(state.restart_at_s - now)
            assert not due(state, state.restart_at_s - 0.01) and due(state, state.restart_at_s)
            now = state.restart_at_s
            state = started(state, now)
            assert state.restart_at_s is None and state.restarts == k
    assert gave_up(state, POLICY)
    assert delays == [0.5, 1.0, 2.0, 4.0]


def test_a_child_that_ran_a_while_starts_the_count_again() -> None:
    state = ChildState(started_s=100.0, restarts=3, quick_exits=4)
    state = exited(state, 100.0 + POLICY.healthy_after_s, POLICY)
    assert state.quick_exits == 0 and not gave_up(state, POLICY)
    assert state.restart_at_s == 110.0 + POLICY.initial_backoff_s
    assert state.last_run_s == POLICY.healthy_after_s


def test_a_running_child_is_never_due() -> None:
    assert not due(started(None, 0.0), 1e9)


@pytest.mark.parametrize(
    "kwargs",
    [{"initial_backoff_s": 0.0}, {"initial_backoff_s": 20.0}, {"max_quick_exits": 0}],
)
def test_policy_checks_its_fields(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        RestartPolicy(**kwargs)


class FakeProc:
    """A process whose exit the test decides."""

    def __init__(self, pid: int) -> None:
        self.pid, self.code = pid, None

    def poll(self) -> int | None:
        return self.code


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def fake_children(clock: Clock) -> tuple[Children, list[FakeProc]]:
    procs: list[FakeProc] = []

    def start(cmd: Sequence[str]) -> Any:
        procs.append(FakeProc(1000 + len(procs)))
        return procs[-1]

    children = Children({"a": ["a"], "b": ["b"]}, POLICY, clock, start)
    children.start_all()
    return children, procs


def test_children_restart_the_dead_one_after_the_backoff(
    capsys: pytest.CaptureFixture[str],
) -> None:
    clock = Clock()
    children, procs = fake_children(clock)
    assert [p.pid for p in procs] == [1000, 1001]
    clock.t = 30.0
    procs[0].code = -9
    assert children.check() is None
    assert len(procs) == 2  # waits for the back-off
    assert "a exited (exit -9 after 30.0 s); restarting in 0.5 s" in capsys.readouterr().err
    clock.t = 30.5
    assert children.check() is None
    assert len(procs) == 3 and children.procs["a"] is procs[2]
    assert children.procs["b"] is procs[1]  # the other one kept running
    assert "restarted a pid 1002 (exit -9, restart 1)" in capsys.readouterr().out
    assert children.restarts() == {"a": 1, "b": 0}


def test_children_give_up_on_one_that_cannot_start() -> None:
    clock = Clock()
    children, _ = fake_children(clock)
    message = None
    for _ in range(50):
        children.procs["b"].code = 1  # type: ignore[attr-defined]
        clock.t += 0.5
        message = children.check()
        if message is not None:
            break
    assert message is not None
    assert message.startswith("aislesight up: b exited 5 times in a row within 10 s")
    assert message.endswith("(last exit 1); stopping")
    assert children.restarts()["b"] == 4 and children.restarts()["a"] == 0
