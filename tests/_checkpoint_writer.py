"""Saves checkpoints 1, 2, 3, ... of a large payload in a loop, announcing each; the crash-safety test kills it."""

import sys

import numpy as np

from uavjax.training import checkpoint as ckpt


def payload(step: int, megabytes: int) -> dict:
    """A checkpoint whose every value says which step wrote it."""
    count = megabytes * 2**20 // 4 // 4
    return {f"part{i}": np.full(count, step, np.float32) for i in range(4)}


def main() -> None:
    directory, megabytes = sys.argv[1], int(sys.argv[2])
    for step in range(1, 100):
        print(f"saving {step}", flush=True)
        ckpt.save_state(directory, step, payload(step, megabytes), max_to_keep=2)
        print(f"saved {step}", flush=True)


if __name__ == "__main__":
    main()
