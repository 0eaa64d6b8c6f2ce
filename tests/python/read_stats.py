"""Reads one wsc stats record with the official Python zenoh client (an independent checker).

usage: read_stats.py ENDPOINT RUN ROLE [TIMEOUT_S]
Prints the first JSON stats record published by a process of ROLE on wsc/RUN/stats/ROLE/*.
"""

import json
import sys
import time

import zenoh


def main() -> int:
    endpoint, run, role = sys.argv[1:4]
    timeout = float(sys.argv[4]) if len(sys.argv) > 4 else 20.0
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        subscriber = session.declare_subscriber(f"wsc/{run}/stats/{role}/*")
        deadline = time.time() + timeout
        while time.time() < deadline:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.05)
                continue
            record = json.loads(sample.payload.to_bytes())
            print(json.dumps({"key": str(sample.key_expr), "record": record}))
            return 0
    print(f"no stats on wsc/{run}/stats/{role}/* within {timeout} s", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
