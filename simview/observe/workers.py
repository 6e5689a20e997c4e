"""Worker processes for the renderers: safe to start from any process; a lost worker is an error.

The explorer, the query renderer and the frame recorder each render in a pool of processes,
every one with its own :class:`~simview.render.raycast.Renderer` built by an initializer.
:func:`ordered_map` is that pool, with two guarantees ``multiprocessing.Pool`` does not give:

- **No fork of the caller.** ``fork`` copies only the calling thread; a lock another thread
  held stays locked in the child. Nearly every process here has threads (OpenBLAS's pool from
  the numpy import on, a Ray worker's gRPC threads, torch's OpenMP pool, the pipeline's
  registration thread), and a Ray worker's forked query pool waited forever once in CI
  (ray-project/ray#28328). The workers start from a fork server instead, a fresh process that
  has imported the renderers and nothing else; the initializer's arguments are pickled to
  them (a furnished home is about 30 MB and 20 ms).
- **A worker that dies is one clear error,** not an ``imap`` that waits for a result no process
  will send (``concurrent.futures`` reports a broken pool; ``multiprocessing.Pool`` replaces the
  worker and loses its task).

And a worker never outlives its caller: killed (``kill``, a CI timeout, out of memory), the caller
cannot shut the pool down, and the workers — children of the fork server, not of the caller —
would wait on the task queue for ever, each holding its renderer. Every worker watches the
caller's process (a pidfd where Linux has one, else a poll every second) and exits when it is
gone.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import select
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from simview.errors import SimViewError

__all__ = ["ordered_map", "start_method"]

T = TypeVar("T")
R = TypeVar("R")

#: Imported once by the fork server, so that its workers start with them loaded.
_PRELOAD = ["simview.observe.explore", "simview.observe.queries", "simview.observe.record"]


def start_method() -> str:
    """``forkserver`` where there is one (Linux, macOS), else ``spawn``."""
    return "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


def _context(method: str) -> Any:
    ctx = mp.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(_PRELOAD)  # a no-op once the server runs
    return ctx


def _exit_with(caller: int) -> None:
    """Block until process ``caller`` has ended, then end this one (a daemon thread's body)."""
    try:
        fd = os.pidfd_open(caller)
    except (AttributeError, OSError):  # not Linux >= 5.3: poll
        fd = None
    if fd is not None:
        select.select([fd], [], [])  # readable once the process has exited
    else:
        while True:
            time.sleep(1.0)
            try:
                os.kill(caller, 0)
            except ProcessLookupError:
                break
            except PermissionError:  # alive, another user's (cannot happen for our caller)
                continue
    os._exit(1)


def _start_worker(caller: int, initializer: Callable[..., None], initargs: tuple[Any, ...]) -> None:
    """A worker's first call: watch the caller (:func:`_exit_with`), then the initializer."""
    threading.Thread(target=_exit_with, args=(caller,), daemon=True, name="exit-with").start()
    initializer(*initargs)


def _run_chunk(fn: Callable[[T], R], chunk: list[T]) -> list[R]:
    return [fn(t) for t in chunk]


def ordered_map(
    fn: Callable[[T], R],
    tasks: Iterable[T],
    *,
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple[Any, ...],
    chunksize: int = 1,
    method: str | None = None,
    on_finished: Callable[[], None] | None = None,
) -> Iterator[R]:
    """``fn`` over ``tasks`` in ``workers`` processes, results in task order as they come.

    Args:
        fn: a module-level function (it is sent to the workers by name).
        tasks: its arguments, one a call.
        workers: processes.
        initializer: sets a worker up (builds its renderer), called once in each.
        initargs: its arguments (pickled to the workers unless they fork).
        chunksize: tasks sent to a worker at a time.
        method: the start method (default: :func:`start_method`).
        on_finished: called once (from a thread of the pool) when the workers have finished
            every task, which can be well before the caller has taken every result.

    Raises:
        SimViewError: a worker died (killed, out of memory, crashed) or its initializer failed.
        Exception: whatever ``fn`` raised, as it was.

    Closing the iterator early cancels the tasks not yet started and waits for the running ones.
    """
    ctx = _context(method or start_method())
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_start_worker,
        initargs=(os.getpid(), initializer, initargs),
    )
    try:
        items = list(tasks)
        step = max(1, chunksize)
        futures = [
            pool.submit(_run_chunk, fn, items[i : i + step]) for i in range(0, len(items), step)
        ]
        if on_finished is not None:
            _when_all_done(futures, on_finished)
        for fut in futures:
            yield from fut.result()
    except BrokenProcessPool as e:
        raise SimViewError(
            f"a worker process died ({e}); rerun with --workers 1 to see the error in-process"
        ) from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _when_all_done(futures: list[Future[Any]], callback: Callable[[], None]) -> None:
    """Call ``callback`` once every future is done (finished, failed or cancelled)."""
    left = [len(futures)]
    lock = threading.Lock()

    def one_done(_: Future[Any]) -> None:
        with lock:
            left[0] -= 1
            last = left[0] == 0
        if last:
            callback()

    if not futures:
        callback()
    for f in futures:
        f.add_done_callback(one_done)
