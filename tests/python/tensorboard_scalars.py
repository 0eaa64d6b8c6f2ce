"""Lists the scalars TensorBoard itself finds under a folder (an independent checker of wsc's event files).

usage: tensorboard_scalars.py LOGDIR
Prints one JSON object: {run: {tag: [[step, value], ...]}}, runs named as TensorBoard names them (the
folders under LOGDIR that hold event files).
"""

import json
import sys

from tensorboard.backend.event_processing.event_multiplexer import EventMultiplexer


def main() -> int:
    multiplexer = EventMultiplexer()
    multiplexer.AddRunsFromDirectory(sys.argv[1])
    multiplexer.Reload()
    out = {}
    for run, tags in multiplexer.Runs().items():
        out[run] = {
            tag: [[e.step, e.value] for e in multiplexer.Scalars(run, tag)]
            for tag in tags.get("scalars", [])
        }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
