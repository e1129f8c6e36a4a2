"""Where a study's tasks run: this process, a local pool of spawned worker
processes, or a Dask distributed cluster — behind one small interface.

`open_pool(workers, scheduler)` returns a `Pool` with ``submit(fn, *args) ->
concurrent.futures.Future``, ``messages()`` (progress sent by tasks with
`report`) and ``close(cancel)``; `drive` runs chains of tasks on it (each
result may submit follow-up tasks) and calls back in *this* process, so the
driver — not the workers — writes every checkpoint and result file (a study
on a cluster resumes exactly like a local one).

* ``workers == 1`` (`InlinePool`): tasks run in this process at submission.
* ``workers > 1`` (`LocalPool`): a ``ProcessPoolExecutor`` with the *spawn*
  start method (each worker initialises Taichi itself; a worker that dies
  raises ``BrokenProcessPool`` instead of hanging).  One solver thread per
  worker (``TI_TENDON_CPU_THREADS=1`` and the BLAS variables), since the
  workers already fill the cores.  Workers end themselves when the driver is
  gone (SIGKILL, say: they poll their parent every 2 s), so no orphan keeps
  computing; on an exception or Ctrl-C / SIGTERM (`sigterm_as_interrupt`) the
  pool is shut down and its processes terminated by handle.
* ``scheduler="HOST:PORT"`` (`DaskPool`): ``distributed.Client(address)
  .get_executor()`` (Dask is a dependency of ti-tendon).
  Tasks must then be self-contained (they receive the target file's text, not
  its path); `report` is a no-op on cluster workers.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from contextlib import contextmanager

from .errors import UsageError

WORKER_ENV = {"TI_SKIP_VERSION_CHECK": "ON", "OMP_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "TI_TENDON_CPU_THREADS": "1"}

CONNECT_TIMEOUT_S = 20   # a scheduler that does not answer in this time is an input error
_QUEUE = None            # set in local workers: where `report` sends progress
_SINK = None             # set in this process by InlinePool


def report(msg) -> None:
    """Send a progress message from a task to the driver (dropped where there
    is no channel, e.g. on a Dask worker)."""
    if _QUEUE is not None:
        _QUEUE.put(msg)
    elif _SINK is not None:
        _SINK(msg)


def _init_worker(queue) -> None:
    global _QUEUE
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    _QUEUE = queue
    _exit_with_parent()


def _exit_with_parent(poll_s: float = 2.0) -> None:
    """End this worker when the driver process is gone."""
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


class Pool:
    """The interface (see the module docstring)."""

    def submit(self, fn, *args) -> Future:
        raise NotImplementedError

    def messages(self) -> list:
        return []

    def close(self, cancel: bool = False) -> None:
        pass


class InlinePool(Pool):
    """Run each task in this process when it is submitted."""

    def __init__(self, on_message=None):
        self._msgs = []
        self._on = on_message

    def submit(self, fn, *args) -> Future:
        global _SINK
        f = Future()
        prev, _SINK = _SINK, (self._on or self._msgs.append)
        try:
            f.set_result(fn(*args))
        except Exception as exc:            # noqa: BLE001 — re-raised by f.result()
            f.set_exception(exc)
        finally:
            _SINK = prev
        return f

    def messages(self) -> list:
        out, self._msgs = self._msgs, []
        return out


class LocalPool(Pool):
    """Spawned worker processes on this machine."""

    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        self._q = ctx.Queue()
        self._saved = {k: os.environ.get(k) for k in WORKER_ENV}
        os.environ.update(WORKER_ENV)       # inherited by the workers (started on submit)
        self._pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(self._q,))

    def submit(self, fn, *args) -> Future:
        return self._pool.submit(fn, *args)

    def messages(self) -> list:
        import queue as _queue

        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except _queue.Empty:
                return out

    def close(self, cancel: bool = False) -> None:
        try:
            if cancel:
                procs = list((getattr(self._pool, "_processes", None) or {}).values())
                self._pool.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    if p.is_alive():
                        p.terminate()       # our own workers, by handle
            else:
                self._pool.shutdown(wait=True)
        finally:
            for k, v in self._saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


class DaskPool(Pool):
    """A Dask distributed cluster (``distributed.Client(address).get_executor()``)."""

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise UsageError("--scheduler needs Dask: pip install 'dask[distributed]'") \
                from None
        try:
            self._client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"--scheduler {address}: cannot connect ({exc})") from None
        self._ex = self._client.get_executor(pure=False)

    def submit(self, fn, *args) -> Future:
        return self._ex.submit(fn, *args)

    def close(self, cancel: bool = False) -> None:
        try:
            self._ex.shutdown(wait=not cancel)
        finally:
            self._client.close()


def open_pool(workers: int = 1, scheduler: str | None = None, on_message=None) -> Pool:
    """The pool for ``workers`` local processes or a Dask ``scheduler`` address."""
    if scheduler:
        return DaskPool(scheduler)
    if workers <= 1:
        return InlinePool(on_message)
    return LocalPool(workers)


def drive(pool: Pool, initial, on_result, on_message=None, poll_s: float = 0.5) -> None:
    """Run tasks on ``pool`` until none is left.

    ``initial``: (key, fn, args) to submit; ``on_result(key, result)`` is called
    in this process as each finishes and returns further (key, fn, args) to
    submit.  ``on_message(msg)`` receives the tasks' `report` messages.  The
    first task that raises ends the run (the rest are cancelled) and the
    exception is re-raised here; so is Ctrl-C (and SIGTERM inside
    `sigterm_as_interrupt`)."""
    pending = {}

    def submit(items):
        for key, fn, args in items:
            pending[pool.submit(fn, *args)] = key

    try:
        submit(initial)
        while pending:
            done, _ = wait(list(pending), timeout=poll_s, return_when=FIRST_COMPLETED)
            for msg in pool.messages():
                if on_message is not None:
                    on_message(msg)
            for f in done:
                key = pending.pop(f)
                submit(on_result(key, f.result()))      # re-raises a task's exception
        for msg in pool.messages():
            if on_message is not None:
                on_message(msg)
    except BaseException:
        pool.close(cancel=True)
        raise
    else:
        pool.close()


@contextmanager
def sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread while inside (so the
    pool's cleanup runs); nothing changes off the main thread."""
    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if in_main else None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
