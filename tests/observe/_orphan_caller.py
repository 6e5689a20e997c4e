"""Run by test_workers: start a pool whose tasks outlast this process, print the workers' pids."""

import os
import sys
import time

from simview.observe.workers import ordered_map


def _no_setup() -> None:
    pass


def _pid_then_wait(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


if __name__ == "__main__":
    sys.path.insert(0, os.getcwd())
    it = ordered_map(
        _pid_then_wait, [0.5, 0.5, 120, 120, 120], workers=2, initializer=_no_setup, initargs=()
    )
    print(next(it), next(it), flush=True)
    time.sleep(600)
