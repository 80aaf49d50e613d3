import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LOOP = """
import sys
from services.process import stop_on_signals
stop = stop_on_signals()
print("ready", flush=True)
while not stop.is_set():
    stop.wait(0.0)  # the signal lands inside wait(), holding its lock, most of the time
"""


def test_a_signal_during_stop_wait_always_stops_the_loop() -> None:
    """The handler must not take the event's lock on the main thread (a deadlock when the
    signal arrives inside ``stop.wait()``)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for _ in range(20):
        p = subprocess.Popen(
            [sys.executable, "-c", LOOP], stdout=subprocess.PIPE, env=env, cwd=ROOT
        )
        assert p.stdout is not None and p.stdout.readline() == b"ready\n"
        time.sleep(0.02)
        p.send_signal(signal.SIGTERM)
        try:
            assert p.wait(timeout=5) == 0
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
