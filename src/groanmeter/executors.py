"""Where repeated work runs: serially, in local worker processes or on a Dask cluster.

One abstraction serves every parallel command (batch, sweep, diagnose). An
executor runs a picklable, module-level function over items and hands the
results back to the parent process, which alone writes outputs:

- :meth:`Executor.map` yields the results in the order of the items;
- :meth:`Executor.map_unordered` yields them as they complete.

Both take ``chunksize`` (items per task, to amortize the per-task cost of
tiny items) and ``progress`` (called in the parent with ``(n_done, n_total)``
after every finished item). Executors are context managers; leaving the
``with`` block, normally or by an exception, releases the workers.

Stopping: on Ctrl-C (``KeyboardInterrupt``), ``SIGTERM`` (the CLI turns it
into ``SystemExit``) or any other exception while tasks are in flight, the
``with`` block cancels the queued tasks and terminates the busy worker
processes (SIGTERM, then SIGKILL after :data:`KILL_AFTER_S`), so the command
stops within about a second instead of waiting for the submitted work.
Workers ignore SIGINT, so a Ctrl-C in a terminal (sent to the whole process
group) reaches only the parent, which then stops them. Outputs written
through :func:`groanmeter.io.atomic.atomic_path` are then never left
half-written.

Use (diagnose's candidate fits, for example)::

    from groanmeter.executors import make_executor

    with make_executor(jobs, n_tasks=len(searches)) as executor:
        outcomes = list(executor.map(run_search, searches))

``make_executor(1)`` (or ``n_tasks`` 1) runs in this process, without
pickling; otherwise ``run_search`` and every search must be picklable
(a module-level function, plain data). Local workers are forked where the
platform allows, so they inherit the parent's imports, registered effects and
compiled numba kernels: call :func:`groanmeter.sim.fast.load_kernels` in the
parent before the first ``map`` (diagnose's baseline fit does it anyway), and
no worker compiles them again.

The Dask executor connects to an existing ``distributed`` scheduler
(``tcp://host:port``); its workers must see the same files and have
groanmeter installed. ``dask[distributed]`` is imported only here, lazily:
``install groanmeter[dask]``.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

from groanmeter.errors import GroanmeterError

T = TypeVar("T")
R = TypeVar("R")

#: ``progress(n_done, n_total)``; ``n_total`` is None when the items have no length.
Progress = Callable[[int, int | None], None]

#: Tasks kept queued per local worker process beyond the one it is running, so
#: a worker never idles while the parent consumes results, yet a stop leaves
#: little work started for nothing.
QUEUED_PER_WORKER = 2

#: Seconds a terminated worker gets to exit before it is killed.
KILL_AFTER_S = 0.5


class Executor:
    """Runs a function over items; subclasses implement :meth:`_chunks`.

    Attributes
    ----------
    n_workers : int
        Worker count, for progress messages and chunk sizes.
    """

    n_workers: int = 1
    #: Set when the ``with`` block is left by an exception: workers are stopped, not awaited.
    _aborted: bool = False

    def simulation_map(self) -> Callable[[Callable[[T], R], Sequence[T]], Iterator[R]]:
        """An ordered ``map(fn, items)`` for many short simulations (a fit's scans and
        Jacobians, a bank): four items per task when there are more than 64."""
        return lambda fn, items: self.map(fn, items, chunksize=4 if len(items) > 64 else 1)

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int = 1,
        progress: Progress | None = None,
    ) -> Iterator[R]:
        """Yield ``fn(item)`` for every item, in the order of ``items``.

        Parameters
        ----------
        fn : callable
            A module-level function (picklable by reference for process and
            Dask executors); it runs in a worker.
        items : iterable
            Its arguments, one per call; consumed lazily, a few per worker
            ahead of the results.
        chunksize : int
            Items sent to a worker per task (>= 1).
        progress : callable(n_done, n_total), optional
            Called in this process after each finished item (in completion
            order); ``n_total`` is ``len(items)`` or None.

        Raises
        ------
        GroanmeterError
            A worker process died (killed, out of memory, crashed). An
            exception raised by ``fn`` itself propagates unchanged.
        """
        return self._run(fn, items, chunksize, progress, ordered=True)

    def map_unordered(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int = 1,
        progress: Progress | None = None,
    ) -> Iterator[R]:
        """Yield ``fn(item)`` for every item, in completion order (as :meth:`map` otherwise)."""
        return self._run(fn, items, chunksize, progress, ordered=False)

    def _run(self, fn, items, chunksize, progress, *, ordered: bool) -> Iterator:
        if chunksize < 1 or int(chunksize) != chunksize:
            raise GroanmeterError(f"chunksize={chunksize!r} must be a whole number >= 1")
        total = len(items) if isinstance(items, Sequence) else None
        done = 0
        for results in self._chunks(fn, _chunked(items, int(chunksize)), ordered=ordered):
            for result in results:
                done += 1
                if progress is not None:
                    progress(done, total)
                yield result

    def _chunks(self, fn, chunks: Iterator[list], *, ordered: bool) -> Iterator[list]:
        """Yield ``[fn(item) for item in chunk]`` per chunk (in chunk order if ``ordered``)."""
        raise NotImplementedError

    def close(self) -> None:
        """Cancel work not yet started, stop busy workers and release them."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        self._aborted = exc_type is not None
        self.close()

    @property
    def description(self) -> str:
        return type(self).__name__


class SerialExecutor(Executor):
    """In this process, one item after another (``--jobs 1``, debugging, tiny runs).

    Parameters
    ----------
    initializer : callable, optional
        Run once, in this process, before the first item.
    """

    def __init__(self, *, initializer: Callable[[], None] | None = None):
        self._initializer = initializer

    def _chunks(self, fn, chunks, *, ordered):
        if self._initializer is not None:
            self._initializer()
            self._initializer = None
        for chunk in chunks:
            yield [fn(item) for item in chunk]

    @property
    def description(self) -> str:
        return "serial"


class ProcessExecutor(Executor):
    """Local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`).

    Workers are forked where the platform allows (they inherit this
    process's imports and compiled kernels), ignore SIGINT, and are started
    at the first :meth:`map`.

    Parameters
    ----------
    n_workers : int
        Worker processes (``--jobs N``), >= 1.
    initializer : callable, optional
        Run once in each worker process when it starts.
    """

    def __init__(self, n_workers: int, *, initializer: Callable[[], None] | None = None):
        if n_workers < 1:
            raise GroanmeterError(f"jobs={n_workers} must be >= 1")
        self.n_workers = int(n_workers)
        self._initializer = initializer
        self._pool: ProcessPoolExecutor | None = None
        #: Spawned workers (no fork) start from scratch: their items go pickled, so one
        #: they cannot load fails its task with the reason, not as "a worker died".
        self._pickled = False
        self._pending: set[Future] = set()
        self._chunk_of: dict[Future, list] = {}

    def _start(self) -> ProcessPoolExecutor:
        if self._pool is None:
            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            self._pickled = context.get_start_method() != "fork"
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers,
                mp_context=context,
                initializer=_worker_init,
                initargs=(self._initializer,),
            )
        return self._pool

    def _chunks(self, fn, chunks, *, ordered):
        pool = self._start()
        limit = self.n_workers * (1 + QUEUED_PER_WORKER)
        index_of: dict[Future, int] = {}
        finished: dict[int, list] = {}
        next_submit = next_yield = 0

        def refill() -> None:
            nonlocal next_submit
            while len(self._pending) < limit:
                chunk = next(chunks, None)
                if chunk is None:
                    return
                future = (
                    pool.submit(_apply_pickled, fn, pickle.dumps(chunk))
                    if self._pickled
                    else pool.submit(_apply, fn, chunk)
                )
                self._pending.add(future)
                self._chunk_of[future] = chunk
                index_of[future] = next_submit
                next_submit += 1

        refill()
        while self._pending:
            done, self._pending = wait(self._pending, return_when=FIRST_COMPLETED)
            for future in done:
                try:
                    results = future.result()
                except BrokenProcessPool:
                    item = self._chunk_of[future][0]
                    raise GroanmeterError(_died(item, len(self._pending) + 1)) from None
                del self._chunk_of[future]
                finished[index_of.pop(future)] = results
            if ordered:
                while next_yield in finished:
                    yield finished.pop(next_yield)
                    next_yield += 1
            else:
                for index in sorted(finished):
                    yield finished.pop(index)
            refill()

    def close(self) -> None:
        pool, busy = self._pool, bool(self._pending) or self._aborted
        self._pending, self._chunk_of, self._pool = set(), {}, None
        if pool is None:
            return
        if busy:
            # stopped early (Ctrl-C, SIGTERM, an error, fail-fast): kill the workers; the pool
            # then fails its unfinished futures itself (cancelling them first races with
            # that, and Python 3.11's pool thread dies of InvalidStateError)
            _terminate(pool)
        pool.shutdown(wait=True)

    @property
    def description(self) -> str:
        return f"{self.n_workers} local process{'es' if self.n_workers > 1 else ''}"


class DaskExecutor(Executor):
    """Tasks on an existing Dask ``distributed`` cluster.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    initializer : callable, optional
        Run once on every worker connected now (``Client.run``).
    """

    def __init__(self, address: str, *, initializer: Callable[[], None] | None = None):
        try:
            from distributed import Client
        except ImportError:
            raise GroanmeterError(
                "a Dask scheduler needs dask distributed: install groanmeter[dask]"
            ) from None
        try:
            self._client = Client(address, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise GroanmeterError(f"cannot connect to Dask scheduler {address!r}: {exc}") from None
        self.address = address
        self.n_workers = max(1, sum(self._client.nthreads().values()))
        self._initializer = initializer
        self._futures: list = []

    def _chunks(self, fn, chunks, *, ordered):
        from distributed import as_completed

        chunks = list(chunks)
        if not chunks:
            return
        if self._initializer is not None:
            self._client.run(self._initializer)
            self._initializer = None
        from distributed.protocol.pickle import dumps

        blobs = [dumps(chunk) for chunk in chunks]  # unpickled in the task: _apply_pickled
        self._futures = self._client.map(_apply_pickled, [fn] * len(chunks), blobs, pure=False)
        index_of = {f.key: i for i, f in enumerate(self._futures)}
        finished: dict[int, list] = {}
        next_yield = 0
        for future in as_completed(self._futures, loop=self._client.loop):
            index = index_of[future.key]
            try:
                finished[index] = future.result()
            except TaskLoadError:
                raise
            except Exception as exc:  # noqa: BLE001 - fn's own errors are caught in fn: a worker died
                pending = sum(not f.done() for f in self._futures) + 1
                raise GroanmeterError(
                    f"{_died(chunks[index][0], pending)} ({type(exc).__name__})"
                ) from None
            if ordered:
                while next_yield in finished:
                    yield finished.pop(next_yield)
                    next_yield += 1
            else:
                yield finished.pop(index)
        self._futures = []

    def close(self) -> None:
        if self._futures:
            self._client.cancel(self._futures)
            self._futures = []
        self._client.close()

    @property
    def description(self) -> str:
        return f"Dask cluster {self.address} ({self.n_workers} worker threads)"


def make_executor(
    jobs: int | None = None,
    scheduler: str | None = None,
    *,
    n_tasks: int | None = None,
    initializer: Callable[[], None] | None = None,
) -> Executor:
    """The executor for ``jobs`` worker processes, or a Dask ``scheduler``.

    Parameters
    ----------
    jobs : int, optional
        Local worker processes; None means one per CPU; 1 runs serially in
        this process.
    scheduler : str, optional
        A Dask scheduler address; wins over ``jobs``.
    n_tasks : int, optional
        How many tasks there will be: never start more workers than that
        (one task runs serially).
    initializer : callable, optional
        Run once per worker process (serially: once, in this process).
    """
    if scheduler:
        return DaskExecutor(scheduler, initializer=initializer)
    n_workers = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if n_workers < 1:
        raise GroanmeterError(f"jobs={n_workers} must be >= 1")
    if n_tasks is not None:
        n_workers = max(1, min(n_workers, int(n_tasks)))
    if n_workers == 1:
        return SerialExecutor(initializer=initializer)
    return ProcessExecutor(n_workers, initializer=initializer)


def _chunked(items: Iterable, size: int) -> Iterator[list]:
    chunk: list = []
    for item in items:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _apply(fn: Callable, chunk: list) -> list:
    """Worker side of a task: ``fn`` over one chunk of items."""
    return [fn(item) for item in chunk]


class TaskLoadError(GroanmeterError):
    """A Dask or spawned worker could not unpickle its task's items (an effect file missing
    there)."""


def _apply_pickled(fn: Callable, blob: bytes) -> list:
    """Dask or spawned worker side of a task: its chunk arrives pickled and is unpickled
    here, so a chunk the worker cannot load fails this task with the reason (Dask itself
    would drop the worker's connection and the run would hang; a local pool would report a
    dead worker)."""
    try:
        chunk = pickle.loads(blob)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure, named in the message
        raise TaskLoadError(
            f"a worker cannot load its task ({type(exc).__name__}: {exc}); "
            "workers need groanmeter and the same files at the same paths"
        ) from None
    return _apply(fn, chunk)


def _worker_init(initializer: Callable[[], None] | None) -> None:
    """Each local worker: leave SIGINT to the parent (which stops the workers), die on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if initializer is not None:
        initializer()


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's worker processes now: SIGTERM, then SIGKILL after ``KILL_AFTER_S``."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + KILL_AFTER_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(KILL_AFTER_S)


def _died(item: object, n_in_flight: int) -> str:
    what = getattr(item, "path", None) or repr(item)[:200]
    return (
        f"a worker process died (killed, out of memory or crashed) with {n_in_flight} "
        f"task(s) unfinished, among them {what}; finished results are kept, rerun to resume"
    )
