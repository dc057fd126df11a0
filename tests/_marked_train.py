"""`python -m uavjax.train` with markers on stdout, so a test can send a signal at a known moment.

Prints "epoch N" after each metrics line, and "begin checkpoint N" / "begin pool N" (then pauses
MARK_PAUSE_S, default 0.3 s) before the N-th checkpoint write and the N-th pool publication.
"""

import os
import sys
import time

from uavjax import train
from uavjax.training import checkpoint

PAUSE_S = float(os.environ.get("MARK_PAUSE_S", "0.3"))


def marked(name, function):
    """function, announcing each call (numbered) and pausing before it runs."""
    calls = [0]

    def wrapper(*args, **kwargs):
        calls[0] += 1
        print(f"begin {name} {calls[0]}", flush=True)
        time.sleep(PAUSE_S)
        return function(*args, **kwargs)

    return wrapper


def main() -> int:
    checkpoint.save_state = marked("checkpoint", checkpoint.save_state)
    checkpoint.save_pool = marked("pool", checkpoint.save_pool)
    write = train.MetricsLog.write

    def write_and_mark(self, record):
        write(self, record)
        print(f"epoch {record['epoch']}", flush=True)

    train.MetricsLog.write = write_and_mark
    return train.main(sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())
