"""The renderers' worker pools: no fork of the caller, a dead worker is an error.

That pooled workers give the same tables as in-process rendering is tested beside each renderer
(test_explore, test_queries, test_record).
"""

import os
import tempfile
import threading
from pathlib import Path

import pytest

from simview.errors import SimViewError
from simview.observe.workers import ordered_map

#: Held by a thread of the parent in the tests below; a forked child inherits it held.
_LOCK = threading.Lock()


def _double_under_lock(x: int) -> int:
    if not _LOCK.acquire(timeout=2):
        raise RuntimeError("the lock stayed held: this worker was forked from a threaded process")
    _LOCK.release()
    return 2 * x


def _no_setup() -> None:
    pass


def test_workers_do_not_inherit_a_lock_another_thread_holds():
    """What hung a Ray worker's query pool: fork while another thread holds a lock."""
    held, release = threading.Event(), threading.Event()

    def hold() -> None:
        with _LOCK:
            held.set()
            release.wait()

    t = threading.Thread(target=hold)
    t.start()
    held.wait()
    try:
        run = dict(workers=2, initializer=_no_setup, initargs=())
        assert list(ordered_map(_double_under_lock, range(6), **run)) == [0, 2, 4, 6, 8, 10]
        # the hazard itself: forked here, the workers find the lock held
        with pytest.raises(RuntimeError, match="stayed held"):
            list(ordered_map(_double_under_lock, range(2), method="fork", **run))
    finally:
        release.set()
        t.join()


@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_a_dead_worker_is_one_error_not_a_hang(method):
    with pytest.raises(SimViewError, match="worker process died.*--workers 1"):
        list(ordered_map(os._exit, [3, 3], workers=2, initializer=_no_setup, initargs=(),
                         method=method))  # fmt: skip


def _square(x: int) -> int:
    return x * x


def test_results_come_in_order_and_on_finished_fires_before_they_are_all_taken():
    done = threading.Event()
    calls = []

    def finished() -> None:
        calls.append(1)
        done.set()

    run = dict(workers=2, initializer=_no_setup, initargs=(), chunksize=3)
    it = ordered_map(_square, range(10), on_finished=finished, **run)
    assert next(it) == 0
    assert done.wait(30)  # every task ran while nine results were still to be taken
    assert list(it) == [x * x for x in range(1, 10)]
    assert calls == [1]
    assert list(ordered_map(_square, [], on_finished=finished, **run)) == []
    assert calls == [1, 1]


def _niceness(_: int) -> int:
    return os.nice(0)


def test_explore_workers_take_the_added_nice_value_and_the_caller_keeps_its_own():
    from simview.observe.explore import ExploreConfig, _init_worker
    from simview.scene.generate import generate_home

    scene = generate_home(0)
    before = os.nice(0)
    with tempfile.TemporaryDirectory() as tmp:
        run = dict(workers=2, initializer=_init_worker)
        cfg = ExploreConfig()
        args = (scene, cfg, Path(tmp), False, 3)
        got = list(ordered_map(_niceness, range(4), initargs=args, **run))
    assert got == [min(before + 3, 19)] * 4
    assert os.nice(0) == before


def test_workers_end_when_their_caller_is_killed():
    import signal
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.observe._orphan_caller"],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2
    finally:
        proc.send_signal(signal.SIGKILL)  # no clean-up in the caller
        proc.wait(10)

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    deadline = time.monotonic() + 20
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [p for p in pids if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their killed caller"
