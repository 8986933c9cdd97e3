"""Where a batch runs: the same tasks serially, in local processes or on Dask.

Every executor has one method, :meth:`Executor.map_unordered`, that runs a
function over items and yields the results as they complete; the parent
process consumes them and is the store's only writer. Leaving the ``with``
block early (``--fail-fast``, Ctrl-C) cancels what has not started.

The Dask executor connects to an existing ``distributed`` scheduler
(``tcp://host:port``); its workers must see the recordings under the same
paths and have groanmeter installed. ``dask[distributed]`` is imported only
here, lazily: ``install groanmeter[dask]``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

from groanmeter.errors import GroanmeterError

T = TypeVar("T")
R = TypeVar("R")

#: Tasks kept queued per local worker process beyond the one it is running, so
#: a worker never idles while the parent writes results, yet a fail-fast stop
#: or a kill leaves little work started for nothing.
QUEUED_PER_WORKER = 2


class Executor:
    """Runs ``fn`` over items; subclasses implement :meth:`map_unordered`."""

    #: Worker count, for progress messages.
    n_workers: int = 1

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Yield ``fn(item)`` for every item, in completion order."""
        raise NotImplementedError

    def close(self) -> None:
        """Cancel work not yet started and release the workers."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def description(self) -> str:
        return type(self).__name__


class SerialExecutor(Executor):
    """In this process, one item after another (debugging, tiny campaigns)."""

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        for item in items:
            yield fn(item)

    @property
    def description(self) -> str:
        return "serial"


class ProcessExecutor(Executor):
    """Local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`).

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
        self._pending: set[Future] = set()
        self._items: dict[Future, object] = {}

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        self._pool = self._pool or ProcessPoolExecutor(
            max_workers=self.n_workers, initializer=self._initializer
        )
        queue = iter(items)
        limit = self.n_workers * (1 + QUEUED_PER_WORKER)

        def refill() -> None:
            while len(self._pending) < limit:
                try:
                    item = next(queue)
                except StopIteration:
                    return
                future = self._pool.submit(fn, item)
                self._items[future] = item
                self._pending.add(future)

        refill()
        while self._pending:
            done, self._pending = wait(self._pending, return_when=FIRST_COMPLETED)
            for future in done:
                try:
                    result = future.result()
                except BrokenProcessPool:
                    raise GroanmeterError(
                        _died(self._items[future], len(self._pending) + 1)
                    ) from None
                del self._items[future]
                yield result
            refill()

    def close(self) -> None:
        for future in self._pending:
            future.cancel()
        self._pending = set()
        self._items = {}
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    @property
    def description(self) -> str:
        return f"{self.n_workers} local process{'es' if self.n_workers > 1 else ''}"


class DaskExecutor(Executor):
    """Tasks on an existing Dask ``distributed`` cluster.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    """

    def __init__(self, address: str):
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
        self._futures: list = []

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        from distributed import as_completed

        items = list(items)
        if not items:
            return
        self._futures = self._client.map(fn, items, pure=False)
        item_of = dict(zip((f.key for f in self._futures), items, strict=True))
        for future in as_completed(self._futures, loop=self._client.loop):
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - tasks catch their own errors: a worker died
                pending = sum(not f.done() for f in self._futures) + 1
                raise GroanmeterError(
                    f"{_died(item_of[future.key], pending)} ({type(exc).__name__})"
                ) from None
            yield result
        self._futures = []

    def close(self) -> None:
        if self._futures:
            self._client.cancel(self._futures)
            self._futures = []
        self._client.close()

    @property
    def description(self) -> str:
        return f"Dask cluster {self.address} ({self.n_workers} worker threads)"


def _died(item: object, n_in_flight: int) -> str:
    what = getattr(item, "path", None) or repr(item)[:200]
    return (
        f"a worker process died (killed, out of memory or crashed) with {n_in_flight} "
        f"task(s) unfinished, among them {what}; finished results are kept, rerun to resume"
    )


def make_executor(jobs: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor for ``--jobs N`` / ``--scheduler ADDRESS``.

    ``scheduler`` wins; ``jobs`` = 1 runs serially in this process; ``jobs``
    None means one local process per CPU.
    """
    if scheduler:
        return DaskExecutor(scheduler)
    n_workers = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if n_workers < 1:
        raise GroanmeterError(f"jobs={n_workers} must be >= 1")
    return SerialExecutor() if n_workers == 1 else ProcessExecutor(n_workers)
