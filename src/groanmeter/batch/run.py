"""Run a :class:`~groanmeter.batch.job.BatchJob` on an executor into a store.

The parent process hashes every recording, skips those whose part file
(same content, same settings) already exists, hands the rest to the
executor, writes each successful result to its part file as it arrives and
rebuilds ``campaign.h5`` at checkpoints and at the end (``store.py``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from groanmeter.batch.executors import Executor
from groanmeter.batch.job import BatchJob, TaskOutcome, run_task
from groanmeter.batch.store import CampaignStore, StoreEntry

log = logging.getLogger("groanmeter.batch")

#: Seconds between rebuilds of campaign.h5 during a long run, so partial
#: results can be looked at; parts are written per recording regardless.
CHECKPOINT_S = 60.0

#: A checkpoint waits at least this many times the duration of the last
#: rebuild, so rebuilding a large store never takes more than ~1/10 of the run
#: (rebuild times: docs/design/batch.md).
CHECKPOINT_COST_FACTOR = 10.0


@dataclass
class BatchRun:
    """What a run did.

    Attributes
    ----------
    store_path : Path
    entries : list of StoreEntry
        Every recording in campaign order with its status.
    n_skipped : int
        Recordings already done with the same settings (not rerun).
    outcomes : list of TaskOutcome
        The recordings analysed in this run, in completion order.
    stopped_early : bool
        ``fail_fast`` stopped the run at a failure.
    elapsed_s : float
    """

    store_path: Path
    entries: list[StoreEntry]
    n_skipped: int = 0
    outcomes: list[TaskOutcome] = field(default_factory=list)
    stopped_early: bool = False
    elapsed_s: float = 0.0

    @property
    def failed(self) -> list[StoreEntry]:
        return [e for e in self.entries if e.status == "failed"]

    @property
    def pending(self) -> list[StoreEntry]:
        return [e for e in self.entries if e.status == "pending"]


def run_batch(
    job: BatchJob,
    store_path: str | Path,
    executor: Executor,
    *,
    fail_fast: bool = False,
    on_outcome: Callable[[TaskOutcome], None] | None = None,
    on_skipped: Callable[[int], None] | None = None,
    checkpoint_s: float = CHECKPOINT_S,
) -> BatchRun:
    """Analyse every recording of ``job`` not already in the store.

    Parameters
    ----------
    job : BatchJob
    store_path : path of the campaign store (``campaign.h5``)
    executor : Executor
        Used as given; the caller owns (and closes) it.
    fail_fast : bool
        Stop at the first failed recording; recordings not yet analysed are
        listed as ``pending``. Default: keep going (every recording is tried).
    on_outcome : callable, optional
        Called in the parent for each analysed recording, for progress.
    on_skipped : callable, optional
        Called once with the number of recordings not analysed because done
        already or unreadable, before the analysis starts.
    checkpoint_s : float
        Rebuild the store at most this often during the run, s (and never
        more often than :data:`CHECKPOINT_COST_FACTOR` times the last rebuild's
        duration).
    """
    started = time.perf_counter()
    store = CampaignStore(store_path)
    stale = store.remove_stale_temporaries()
    if stale:
        log.info("removed %d temporary files of an interrupted run", len(stale))
    tasks = job.tasks()
    settings, settings_hash = job.settings.to_dict(), job.settings_hash
    status: dict[int, StoreEntry] = {}
    todo = []
    for index, task in enumerate(tasks):
        if task.error:
            status[index] = StoreEntry(task.path, task.key, "", "failed", task.error)
        elif store.is_done(task.key):
            status[index] = StoreEntry(task.path, task.key, task.content_hash, "ok")
        else:
            todo.append(index)
    run = BatchRun(store_path=store.path, entries=[])
    run.n_skipped = sum(e.status == "ok" for e in status.values())
    log.info(
        "%d recordings: %d already done, %d to analyse on %s",
        len(tasks),
        run.n_skipped,
        len(todo),
        executor.description,
    )
    by_path = {tasks[i].path: i for i in todo}
    if on_skipped is not None:
        on_skipped(len(status))

    def entries() -> list[StoreEntry]:
        return [
            status.get(i) or StoreEntry(t.path, t.key, t.content_hash, "pending")
            for i, t in enumerate(tasks)
        ]

    last_checkpoint, rebuild_s = time.monotonic(), 0.0
    try:
        for outcome in executor.map_unordered(run_task, [tasks[i] for i in todo]):
            index = by_path[outcome.path]
            if outcome.ok:
                store.write_part(outcome)
                status[index] = StoreEntry(outcome.path, outcome.key, outcome.content_hash, "ok")
            else:
                log.warning("%s", outcome.error)
                status[index] = StoreEntry(
                    outcome.path, outcome.key, outcome.content_hash, "failed", outcome.error
                )
            run.outcomes.append(outcome)
            if on_outcome is not None:
                on_outcome(outcome)
            if not outcome.ok and fail_fast:
                run.stopped_early = True
                break
            if time.monotonic() - last_checkpoint >= max(
                checkpoint_s, CHECKPOINT_COST_FACTOR * rebuild_s
            ):
                rebuild_started = time.monotonic()
                store.write(entries(), settings=settings, settings_hash=settings_hash)
                last_checkpoint = time.monotonic()
                rebuild_s = last_checkpoint - rebuild_started
    finally:
        # also when a worker died or the user pressed Ctrl-C: keep what is done
        run.entries = entries()
        store.write(run.entries, settings=settings, settings_hash=settings_hash)
    run.elapsed_s = time.perf_counter() - started
    return run
