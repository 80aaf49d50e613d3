"""The child processes of ``aislesight up``: started, watched, restarted after an exit (the
decisions are :mod:`services.cli.supervise`'s), stopped.

Children are fresh Python interpreters started with :class:`subprocess.Popen` (``close_fds``,
no ``preexec_fn``): the new process runs no code of this one before it execs, so restarting a
child while this process holds a zenoh session is safe (a plain ``fork`` would not be).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence

from services.cli.supervise import ChildState, RestartPolicy, due, exited, gave_up, started

STOP_TIMEOUT_S = 15.0
PREFIX = "aislesight up:"


def spawn(cmd: Sequence[str]) -> subprocess.Popen[bytes]:
    """Start one child process (fork+exec / posix_spawn: nothing of this process runs there)."""
    return subprocess.Popen(list(cmd), close_fds=True)


class Children:
    """The children of ``up`` by name, restarted when they exit.

    Args:
        commands: The command line of every child, by name.
        policy: When to restart, and when to give up.
        clock: Monotonic seconds (injected in tests).
        start: Starts one process (injected in tests).
    """

    def __init__(
        self,
        commands: Mapping[str, Sequence[str]],
        policy: RestartPolicy | None = None,
        clock: Callable[[], float] = time.monotonic,
        start: Callable[[Sequence[str]], subprocess.Popen[bytes]] = spawn,
    ) -> None:
        self.commands = dict(commands)
        self.policy = policy or RestartPolicy()
        self.clock, self.start = clock, start
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.states: dict[str, ChildState] = {}
        self.exit_codes: dict[str, int] = {}

    def start_all(self) -> None:
        """Start every child once."""
        for name, cmd in self.commands.items():
            self.procs[name] = self.start(cmd)
            self.states[name] = started(None, self.clock())

    def restarts(self) -> dict[str, int]:
        """How many times each child was restarted."""
        return {name: state.restarts for name, state in self.states.items()}

    def check(self) -> str | None:
        """Notice exits, restart the children whose delay is over; a message when a child
        cannot start (the stack must stop), else ``None``."""
        for name, proc in self.procs.items():
            state = self.states[name]
            if state.restart_at_s is not None:
                continue
            code = proc.poll()
            if code is None:
                continue
            state = self.states[name] = exited(state, self.clock(), self.policy)
            self.exit_codes[name] = code
            if gave_up(state, self.policy):
                return (
                    f"{PREFIX} {name} exited {state.quick_exits} times in a row within "
                    f"{self.policy.healthy_after_s:g} s of starting (last exit {code}); stopping"
                )
            delay = (state.restart_at_s or 0.0) - self.clock()
            print(
                f"{PREFIX} {name} exited (exit {code} after {state.last_run_s:.1f} s); "
                f"restarting in {max(delay, 0.0):.1f} s",
                file=sys.stderr,
                flush=True,
            )
        for name, state in self.states.items():
            if due(state, self.clock()):
                self.procs[name] = self.start(self.commands[name])
                self.states[name] = state = started(state, self.clock())
                pid = self.procs[name].pid
                code = self.exit_codes[name]
                print(f"restarted {name} pid {pid} (exit {code}, restart {state.restarts})")
                sys.stdout.flush()
        return None

    def stop(self) -> None:
        """SIGTERM every child, wait, then SIGKILL whatever is left (no orphan survives)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name, proc in self.procs.items():
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                print(f"{PREFIX} {name} did not stop; killing it", file=sys.stderr)
                proc.kill()
                proc.wait()
