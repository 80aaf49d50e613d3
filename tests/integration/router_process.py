"""A bare zenoh router in its own process: ``python tests/integration/router_process.py EP``.

Runs until SIGTERM/SIGINT, then closes its session. Run with the repository on ``PYTHONPATH``
(``child_env`` does that).
"""

import json
import sys

import zenoh

from services.process import stop_on_signals


def main() -> int:
    # not a handler that sets the event itself: it runs on the main thread, which may hold the
    # event's lock inside ``stop.wait()``, and would deadlock (the process never stops)
    stop = stop_on_signals()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    try:
        print("router ready", flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
