"""A bare zenoh router in its own process: ``python tests/integration/router_process.py EP``.

Runs until SIGTERM/SIGINT, then closes its session.
"""

import json
import signal
import sys
import threading

import zenoh


def main() -> int:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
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
