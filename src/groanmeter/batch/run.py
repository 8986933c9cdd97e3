"""Run a :class:`~groanmeter.batch.job.BatchJob` on an executor into a store.

The parent process hashes every recording, skips those whose part file
(same content, same settings) already exists, hands the rest to the
executor, writes each successful result to its part file as it arrives and
rebuilds ``campaign.h5`` at checkpoints and at the end (``store.py``).

With ``diagnose`` (``batch --diagnose``) a second stage follows on the same
executor: every recording whose analysis found a groan event and that has
no diagnosis of the same settings yet is diagnosed (``diagnosis.py``), each
diagnosis written to its own part file as it arrives, the same way.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from groanmeter.batch.diagnosis import (
    BANK_CHUNKSIZE,
    NO_GROAN_EVENT,
    DiagnoseOutcome,
    DiagnoseSettings,
    DiagnoseTask,
    diagnosis_key,
    has_groan,
    prepare_banks,
    run_diagnosis,
)
from groanmeter.batch.executors import Executor
from groanmeter.batch.job import BatchJob, RecordingTask, TaskOutcome, run_task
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
    diagnoses : list of (DiagnoseOutcome or None), or None
        With ``diagnose``: each recording's diagnosis in campaign order (None
        where its analysis did not succeed); None without.
    n_diagnoses_skipped : int
        Diagnoses found in the store (same content, same diagnosis settings).
    diagnosis_outcomes : list of DiagnoseOutcome
        The diagnoses run now, in completion order.
    banks_built : list of str
        Calibration banks built by this run (once per install).
    diagnose_elapsed_s : float
        Wall time of the diagnosis stage (banks included), s.
    """

    store_path: Path
    entries: list[StoreEntry]
    n_skipped: int = 0
    outcomes: list[TaskOutcome] = field(default_factory=list)
    stopped_early: bool = False
    elapsed_s: float = 0.0
    diagnoses: list[DiagnoseOutcome | None] | None = None
    n_diagnoses_skipped: int = 0
    diagnosis_outcomes: list[DiagnoseOutcome] = field(default_factory=list)
    banks_built: list[str] = field(default_factory=list)
    diagnose_elapsed_s: float = 0.0

    @property
    def failed(self) -> list[StoreEntry]:
        return [e for e in self.entries if e.status == "failed"]

    @property
    def pending(self) -> list[StoreEntry]:
        return [e for e in self.entries if e.status == "pending"]

    @property
    def failed_diagnoses(self) -> list[DiagnoseOutcome]:
        return [d for d in self.diagnoses or [] if d is not None and d.status == "failed"]

    @property
    def pending_diagnoses(self) -> list[DiagnoseOutcome]:
        return [d for d in self.diagnoses or [] if d is not None and d.status == "pending"]


class _Progress:
    """The state of one run: every recording's status and diagnosis, and the checkpoints."""

    def __init__(self, store, tasks, job, diagnose, checkpoint_s):
        self.store, self.tasks, self.checkpoint_s = store, tasks, checkpoint_s
        self.settings, self.settings_hash = job.settings.to_dict(), job.settings_hash
        self.diagnose = diagnose
        self.diagnose_hash = "" if diagnose is None else diagnose.settings_hash
        self.status: dict[int, StoreEntry] = {}
        self.events: dict[int, list[dict]] = {}  # analysis events of this run's recordings
        self.diagnoses: list[DiagnoseOutcome | None] | None = None
        self.last_checkpoint, self.rebuild_s = time.monotonic(), 0.0

    def entries(self) -> list[StoreEntry]:
        return [
            self.status.get(i) or StoreEntry(t.path, t.key, t.content_hash, "pending")
            for i, t in enumerate(self.tasks)
        ]

    def all_diagnoses(self, entries: list[StoreEntry]) -> list[DiagnoseOutcome | None] | None:
        """The diagnoses to store; before the diagnosis stage, every analysed one pending."""
        if self.diagnose is None:
            return None
        if self.diagnoses is not None:
            return self.diagnoses
        return [
            DiagnoseOutcome(
                e.path, diagnosis_key(e.content_hash, self.diagnose_hash), e.content_hash, "pending"
            )
            if e.status == "ok"
            else None
            for e in entries
        ]

    def write(self) -> list[StoreEntry]:
        entries = self.entries()
        self.store.write(
            entries,
            settings=self.settings,
            settings_hash=self.settings_hash,
            diagnoses=self.all_diagnoses(entries),
            diagnose_settings=None if self.diagnose is None else self.diagnose.to_dict(),
            diagnose_settings_hash=self.diagnose_hash,
        )
        return entries

    def checkpoint(self) -> None:
        """Rebuild the store when the last rebuild is long enough ago (module constants)."""
        wait_s = max(self.checkpoint_s, CHECKPOINT_COST_FACTOR * self.rebuild_s)
        if time.monotonic() - self.last_checkpoint >= wait_s:
            started = time.monotonic()
            self.write()
            self.last_checkpoint = time.monotonic()
            self.rebuild_s = self.last_checkpoint - started


def run_batch(
    job: BatchJob,
    store_path: str | Path,
    executor: Executor,
    *,
    fail_fast: bool = False,
    on_outcome: Callable[[TaskOutcome], None] | None = None,
    on_skipped: Callable[[int], None] | None = None,
    checkpoint_s: float = CHECKPOINT_S,
    diagnose: DiagnoseSettings | None = None,
    on_diagnose_start: Callable[[int, int], None] | None = None,
    on_diagnosis: Callable[[DiagnoseOutcome], None] | None = None,
    on_bank: Callable[[str, int, int], None] | None = None,
) -> BatchRun:
    """Analyse every recording of ``job`` not already in the store (and diagnose them).

    Parameters
    ----------
    job : BatchJob
    store_path : path of the campaign store (``campaign.h5``)
    executor : Executor
        Used as given; the caller owns (and closes) it.
    fail_fast : bool
        Stop at the first failed recording (or diagnosis); recordings not yet
        analysed are listed as ``pending``. Default: keep going (every
        recording is tried).
    on_outcome : callable, optional
        Called in the parent for each analysed recording, for progress.
    on_skipped : callable, optional
        Called once with the number of recordings not analysed because done
        already or unreadable, before the analysis starts.
    checkpoint_s : float
        Rebuild the store at most this often during the run, s (and never
        more often than :data:`CHECKPOINT_COST_FACTOR` times the last rebuild's
        duration).
    diagnose : DiagnoseSettings, optional
        Then diagnose every recording with a groan event (module docstring).
        The solver's kernels are loaded here first, before the executor
        starts its workers, so none compiles them again.
    on_diagnose_start : callable(n_with_groan, n_done), optional
        Called once before the diagnoses run: recordings with a groan event,
        and how many of them have their diagnosis already.
    on_diagnosis : callable(DiagnoseOutcome), optional
        Called in the parent for each diagnosis run now.
    on_bank : callable(bank, n_done, n_total), optional
        Progress of a calibration bank's first build.
    """
    started = time.perf_counter()
    if diagnose is not None:
        from groanmeter.sim.fast import load_kernels

        load_kernels()  # before the executor forks its workers
    store = CampaignStore(store_path)
    stale = store.remove_stale_temporaries()
    if stale:
        log.info("removed %d temporary files of an interrupted run", len(stale))
    tasks = job.tasks()
    state = _Progress(store, tasks, job, diagnose, checkpoint_s)
    run = BatchRun(store_path=store.path, entries=[])
    try:
        _analyse(
            state, run, executor, fail_fast=fail_fast, on_outcome=on_outcome, on_skipped=on_skipped
        )
        if diagnose is not None:
            diagnose_started = time.perf_counter()
            _diagnose(
                state,
                run,
                executor,
                fail_fast=fail_fast,
                on_start=on_diagnose_start,
                on_diagnosis=on_diagnosis,
                on_bank=on_bank,
            )
            run.diagnose_elapsed_s = time.perf_counter() - diagnose_started
    finally:
        # also when a worker died or the user pressed Ctrl-C: keep what is done
        run.entries = state.write()
        run.diagnoses = state.all_diagnoses(run.entries)
    run.elapsed_s = time.perf_counter() - started
    return run


def _analyse(
    state: _Progress, run: BatchRun, executor: Executor, *, fail_fast, on_outcome, on_skipped
) -> None:
    """The analysis stage: every recording not in the store yet."""
    tasks, store = state.tasks, state.store
    todo = []
    for index, task in enumerate(tasks):
        if task.error:
            state.status[index] = StoreEntry(task.path, task.key, "", "failed", task.error)
        elif store.is_done(task.key):
            state.status[index] = StoreEntry(task.path, task.key, task.content_hash, "ok")
        else:
            todo.append(index)
    run.n_skipped = sum(e.status == "ok" for e in state.status.values())
    log.info(
        "%d recordings: %d already done, %d to analyse on %s",
        len(tasks),
        run.n_skipped,
        len(todo),
        executor.description,
    )
    by_path = {tasks[i].path: i for i in todo}
    if on_skipped is not None:
        on_skipped(len(state.status))
    for outcome in executor.map_unordered(run_task, [tasks[i] for i in todo]):
        index = by_path[outcome.path]
        if outcome.ok:
            store.write_part(outcome)
            state.events[index] = outcome.result.tables.get("events", [])
            state.status[index] = StoreEntry(outcome.path, outcome.key, outcome.content_hash, "ok")
        else:
            log.warning("%s", outcome.error)
            state.status[index] = StoreEntry(
                outcome.path, outcome.key, outcome.content_hash, "failed", outcome.error
            )
        run.outcomes.append(outcome)
        if on_outcome is not None:
            on_outcome(outcome)
        if not outcome.ok and fail_fast:
            run.stopped_early = True
            break
        state.checkpoint()


def _diagnose(
    state: _Progress,
    run: BatchRun,
    executor: Executor,
    *,
    fail_fast,
    on_start,
    on_diagnosis,
    on_bank,
) -> None:
    """The diagnosis stage: every recording with a groan event not diagnosed yet."""
    settings, digest = state.diagnose, state.diagnose_hash
    diagnoses: list[DiagnoseOutcome | None] = []
    todo: list[int] = []
    n_groan = 0
    for index, entry in enumerate(state.entries()):
        task: RecordingTask = state.tasks[index]
        key = diagnosis_key(task.content_hash, digest)
        if entry.status != "ok":
            diagnoses.append(None)
            continue
        events = state.events.get(index)
        if events is None:
            events = state.store.part_table(task.key, "events")
        if not has_groan(events):
            diagnoses.append(
                DiagnoseOutcome(
                    task.path, key, task.content_hash, "no groan", reason=NO_GROAN_EVENT
                )
            )
            continue
        n_groan += 1
        cached = state.store.read_diagnosis_part(key, task.path)
        if cached is not None:
            diagnoses.append(cached)
        else:
            diagnoses.append(DiagnoseOutcome(task.path, key, task.content_hash, "pending"))
            todo.append(index)
    state.diagnoses = diagnoses
    run.n_diagnoses_skipped = n_groan - len(todo)
    log.info(
        "%d recordings with groan: %d diagnosed already, %d to diagnose",
        n_groan,
        run.n_diagnoses_skipped,
        len(todo) if not run.stopped_early else 0,
    )
    if on_start is not None:
        on_start(n_groan, run.n_diagnoses_skipped)
    if not todo or run.stopped_early:
        return
    run.banks_built = prepare_banks(
        settings,
        lambda fn, items: executor.map(fn, items, chunksize=BANK_CHUNKSIZE),
        progress=on_bank,
    )
    jobs = [
        DiagnoseTask(state.tasks[i].path, state.tasks[i].content_hash, settings, digest)
        for i in todo
    ]
    by_path = {state.tasks[i].path: i for i in todo}
    for outcome in executor.map_unordered(run_diagnosis, jobs):
        index = by_path[outcome.path]
        if outcome.cached:
            state.store.write_diagnosis_part(outcome, settings_hash=digest)
        else:
            log.warning("diagnose: %s", outcome.reason)
        diagnoses[index] = outcome
        run.diagnosis_outcomes.append(outcome)
        if on_diagnosis is not None:
            on_diagnosis(outcome)
        if outcome.status == "failed" and fail_fast:
            run.stopped_early = True
            break
        state.checkpoint()
