"""What a campaign batch does, described apart from where it runs (DESIGN.md, batch).

A :class:`BatchJob` is the list of recordings, the :class:`AnalysisSettings`
and the per-recording analysis function. It expands into picklable
:class:`RecordingTask` objects; an executor (``executors.py``) runs
:func:`run_task` on each, serially, in local processes or on a Dask cluster,
and the parent process alone writes the outcomes to the store
(``store.py``).

A task's ``key`` is the SHA-256 of the recording's bytes (plus its JSON
sidecar) combined with the hash of the settings (and the analysis function's
name and :data:`SCHEMA_VERSION`), so a rerun skips exactly the recordings
already analysed the same way.

The settings and the result of one recording's analysis live in
``settings.py``, which the default analysis (``analysis.py``) imports too.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import resource
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from groanmeter.batch.settings import (
    AnalysisSettings,
    AnalyzeFunction,
    RecordingResult,
)
from groanmeter.errors import GroanmeterError, failure_line
from groanmeter.io.readers import open_recording, reader_suffixes

#: Bumped whenever the stored result layout or the default analysis changes meaning.
SCHEMA_VERSION = 1

#: ``ru_maxrss`` unit on Linux (kibibytes); macOS reports bytes.
_MAXRSS_BYTES = 1 if sys.platform == "darwin" else 1024

#: Suffixes that describe a recording rather than being one.
_SIDECAR_SUFFIXES = (".json",)


def function_name(function: Callable) -> str:
    """``module:qualname`` of a function, part of the settings hash."""
    return f"{function.__module__}:{function.__qualname__}"


def settings_hash(settings: AnalysisSettings, analyze: Callable) -> str:
    """SHA-256 (hex) of the settings, the analysis function's name and the schema."""
    payload = {
        "settings": settings.to_dict(),
        "analyze": function_name(analyze),
        "schema": SCHEMA_VERSION,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def sidecars(path: Path) -> list[Path]:
    """Files that describe ``path`` and so belong to its content hash (the JSON sidecar)."""
    return [s for s in (path.with_suffix(x) for x in _SIDECAR_SUFFIXES) if s.is_file()]


def content_hash(path: str | Path) -> str:
    """SHA-256 (hex) of the file's bytes followed by its sidecars' bytes.

    Raises
    ------
    GroanmeterError
        The file cannot be read.
    """
    path = Path(path)
    digest = hashlib.sha256()
    try:
        for part in [path, *sidecars(path)]:
            with open(part, "rb") as fh:
                digest.update(hashlib.file_digest(fh, "sha256").digest())
    except OSError as exc:
        raise GroanmeterError(f"{path}: unreadable ({exc.strerror or exc})") from None
    return digest.hexdigest()


@dataclass(frozen=True)
class RecordingTask:
    """One recording to analyse: everything a worker needs, nothing it must look up.

    Attributes
    ----------
    path : str
    content_hash : str
        SHA-256 of file + sidecar, or "" when the file could not be read
        (``error`` then says why and the task fails without running).
    settings : AnalysisSettings
    analyze : AnalyzeFunction
    settings_hash : str
    error : str
        Set when the task is known to fail before it runs.
    """

    path: str
    content_hash: str
    settings: AnalysisSettings
    analyze: AnalyzeFunction
    settings_hash: str
    error: str = ""

    @property
    def key(self) -> str:
        """Resume key: content hash and settings hash (hex prefixes, file-name safe)."""
        return f"{self.content_hash[:32]}-{self.settings_hash[:32]}"


@dataclass
class TaskOutcome:
    """What came back from a worker for one task.

    Attributes
    ----------
    path, key, content_hash, settings_hash : str
    ok : bool
    error : str
        One line, ``""`` when ``ok``.
    result : RecordingResult or None
    elapsed_s : float
        Wall time of the analysis on the worker, s (not stored: results must
        not depend on timing).
    cpu_s : float
        CPU time of the worker process during the analysis, s.
    worker_pid : int
    worker_peak_rss_bytes : int
        Peak resident memory of the worker process so far, bytes.
    """

    path: str
    key: str
    content_hash: str
    settings_hash: str
    ok: bool
    error: str = ""
    result: RecordingResult | None = None
    elapsed_s: float = 0.0
    cpu_s: float = 0.0
    worker_pid: int = 0
    worker_peak_rss_bytes: int = 0


def run_task(task: RecordingTask) -> TaskOutcome:
    """Open and analyse one recording; never raises for a bad file.

    Any exception from reading or analysing the recording becomes the
    outcome's one-line ``error`` (a bad file must not stop the campaign);
    the message names the file.
    """
    started, started_cpu = time.perf_counter(), time.process_time()
    outcome = TaskOutcome(
        path=task.path,
        key=task.key,
        content_hash=task.content_hash,
        settings_hash=task.settings_hash,
        ok=False,
        error=task.error,
        worker_pid=os.getpid(),
    )
    if not task.error:
        try:
            with open_recording(task.path) as recording:
                outcome.result = task.analyze(recording, task.settings)
            outcome.ok = True
        except Exception as exc:  # noqa: BLE001 - isolate every bad file, see docstring
            message = failure_line(exc)
            outcome.error = message if task.path in message else f"{task.path}: {message}"
    outcome.elapsed_s = time.perf_counter() - started
    outcome.cpu_s = time.process_time() - started_cpu
    outcome.worker_peak_rss_bytes = (
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * _MAXRSS_BYTES
    )
    return outcome


#: Root attribute ``format`` of the batch's own HDF5 files (store and parts).
_OWN_FORMAT_PREFIX = "groanmeter-campaign"


def _is_own_output(path: Path) -> bool:
    """A campaign store or result part (of any run), not a recording."""
    if any(part.lower().endswith((".h5.parts", ".hdf5.parts")) for part in path.parent.parts):
        return True
    if path.suffix.lower() not in (".h5", ".hdf5"):
        return False
    try:
        with h5py.File(path, "r") as fh:
            value = fh.attrs.get("format", "")
    except OSError:
        return False  # unreadable: let the reader report it as a failed recording
    value = value.decode() if isinstance(value, bytes) else str(value)
    return value.startswith(_OWN_FORMAT_PREFIX)


def _is_hidden(path: Path) -> bool:
    return any(part.startswith(".") for part in path.parts if part not in (".", ".."))


def discover(inputs: Iterable[str | Path], *, exclude: Iterable[str | Path] = ()) -> list[Path]:
    """Recordings named by files, folders (recursively, by known suffix) and globs.

    Sidecars (``.json``), hidden files, anything under ``exclude`` and any
    campaign store or parts directory (of this or another run) are skipped.
    An explicitly named file is kept whatever its suffix, so an unknown
    format is reported as a failed recording rather than silently dropped. The result is sorted and
    free of duplicates, so recording order is reproducible.

    Raises
    ------
    GroanmeterError
        An input is neither a file, a folder nor a glob that matches anything.
    """
    suffixes = set(reader_suffixes())
    excluded = [Path(p).resolve() for p in exclude]

    def keep(path: Path) -> bool:
        resolved = path.resolve()
        return not any(resolved == e or e in resolved.parents for e in excluded)

    found: set[Path] = set()
    for item in inputs:
        item = Path(item)
        if item.is_file():
            if keep(item):
                found.add(item)
            continue
        if item.is_dir():
            candidates = [p for p in item.rglob("*") if p.is_file()]
            relative = item
        else:
            matches = glob.glob(str(item), recursive=True)
            if not matches:
                raise GroanmeterError(f"{item}: no such file or folder, and no file matches it")
            candidates = [Path(m) for m in matches if Path(m).is_file()]
            relative = None
        for path in candidates:
            rel = path.relative_to(relative) if relative is not None else Path(path.name)
            if (
                path.suffix.lower() in suffixes
                and path.suffix.lower() not in _SIDECAR_SUFFIXES
                and not _is_hidden(rel)
                and keep(path)
                and not _is_own_output(path)
            ):
                found.add(path)
    return sorted(found)


@dataclass
class BatchJob:
    """A campaign: recordings, settings and the per-recording analysis.

    Attributes
    ----------
    paths : list of Path
        Recordings in campaign order (the order of the history chart).
    settings : AnalysisSettings
    analyze : AnalyzeFunction
        Default :func:`groanmeter.batch.analysis.analyze_recording`; tests
        and users may inject their own (it must be picklable by reference
        for process and Dask executors).
    """

    paths: list[Path]
    settings: AnalysisSettings = field(default_factory=AnalysisSettings)
    analyze: AnalyzeFunction | None = None

    def __post_init__(self) -> None:
        if self.analyze is None:
            from groanmeter.batch.analysis import analyze_recording

            self.analyze = analyze_recording

    @property
    def settings_hash(self) -> str:
        return settings_hash(self.settings, self.analyze)

    def tasks(self) -> list[RecordingTask]:
        """One task per recording, with its content hash (computed here, in the parent)."""
        digest = self.settings_hash
        tasks = []
        for path in self.paths:
            try:
                chash, error = content_hash(path), ""
            except GroanmeterError as exc:
                chash, error = "", str(exc)
            tasks.append(
                RecordingTask(str(path), chash, self.settings, self.analyze, digest, error)
            )
        return tasks
