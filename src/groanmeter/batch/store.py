"""The campaign results store: one HDF5 file, never left corrupt by a kill.

Crash safety (``docs/design/batch.md``). HDF5 is not journaled: a process
killed while it writes into an open file can leave the whole file
unreadable. So nothing is ever written into the live store:

1. each finished recording's results go to their own small file
   ``<store>.parts/<key>.h5``, written under a temporary name and renamed
   into place (:func:`groanmeter.io.atomic.atomic_path`), so a part file is
   either complete or absent. Its name is the resume key (content hash +
   settings hash), so a rerun with the same settings finds it and skips the
   recording;
2. the store ``campaign.h5`` itself is rebuilt from the part files into a
   temporary file and renamed over the old one (at checkpoints and at the
   end of a run). A kill at any moment leaves the previous store intact and
   every finished part file in place; the rerun rebuilds the same store.

Only the parent process writes (the executors return results to it), and
only one run at a time: ``groanmeter batch`` holds :meth:`CampaignStore.lock`
while it runs. Reading a store needs no lock (the store only ever changes by
a rename).

Layout of ``campaign.h5``::

    /                      attrs: format, schema_version, settings (JSON),
                           settings_hash, n_recordings, n_ok, n_failed, n_pending
    /recordings/00000      attrs: path, name, key, content_hash, settings_hash,
                           settings (JSON), status ('ok' | 'failed' |
                           'pending'), error, + the
                           analysis' attrs (sample_rate_hz, duration_s, ...)
        events/            a table: one 1-D dataset per column, attr 'columns'
        metrics/           a table
        spectrum/          a table
        <arrays>           e.g. spectrum_band_ms (n_rows, n_bands)
        diagnosis/         only in a ``batch --diagnose`` run, for a recording analysed
                           ok: attrs status ('ok' | 'no groan' | 'failed' | 'pending'),
                           verdict, reason, key, fitted_error, baseline_error
            summary        (status ok) a string: Diagnosis.to_dict() as JSON

A ``batch --diagnose`` run adds the root attrs diagnose_settings (JSON),
diagnose_settings_hash, diagnosis_schema_version and n_diagnosis_<status>.
Its diagnoses are part files too, ``<store>.parts/diagnosis/<key>.h5``
(root attrs format, status, verdict, reason, key, content_hash,
settings_hash, groanmeter_version; dataset ``summary``), keyed by content
hash + diagnosis settings hash (``diagnosis.py``). The additions are
optional groups and attributes: a store written before them reads as a
campaign without diagnoses, and the analysis' ``schema_version`` is
unchanged.

Failed recordings and failed diagnoses are not cached (no part file): a
rerun retries them.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from groanmeter.batch.diagnosis import DIAGNOSIS_SCHEMA_VERSION, STATUSES, DiagnoseOutcome
from groanmeter.batch.job import SCHEMA_VERSION, RecordingResult, TaskOutcome
from groanmeter.errors import GroanmeterError
from groanmeter.io.atomic import atomic_path

STORE_FORMAT = "groanmeter-campaign"
PART_FORMAT = "groanmeter-campaign-part"
DIAGNOSIS_PART_FORMAT = "groanmeter-campaign-diagnosis-part"
#: Group of a recording's diagnosis, in the store and under parts/.
DIAGNOSIS = "diagnosis"
_STR = h5py.string_dtype()
_TABLE = "table"
_NULL = "_null"

#: Descriptors of the store locks this process holds. A forked child (a local
#: worker process) closes its copies: flock belongs to the open file, so a
#: worker orphaned by a killed run would otherwise keep the store locked.
_held_locks: set[int] = set()


def _close_held_locks() -> None:
    for fd in _held_locks:
        os.close(fd)
    _held_locks.clear()


os.register_at_fork(after_in_child=_close_held_locks)


# -- tables -----------------------------------------------------------------------
def _column_array(values: list) -> np.ndarray:
    """A column as the narrowest of bool, int64, float64 or str; None is filled.

    The fill (False, 0, NaN, "") is undone on reading by the column's null
    mask, so None round-trips exactly for every type.
    """
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool | np.bool_) for v in present):
        return np.array([bool(v) for v in _filled(values, False)], dtype=bool)
    if present and all(isinstance(v, str) for v in present):
        return np.array(list(_filled(values, "")), dtype=object)
    if all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in present):
        return np.array(list(_filled(values, 0)), dtype=np.int64)
    try:
        return np.array([float(v) for v in _filled(values, np.nan)], dtype=float)
    except (TypeError, ValueError):
        return np.array([str(v) for v in _filled(values, "")], dtype=object)


def _filled(values: list, fill: object) -> list:
    return [fill if v is None else v for v in values]


def write_table(parent: h5py.Group, name: str, rows: list[dict]) -> h5py.Group:
    """Store ``rows`` (list of dicts) column by column in group ``name``.

    Each column is a 1-D dataset; a column holding None also gets a boolean
    null mask ``_null/<column>``.
    """
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    group = parent.create_group(name)
    group.attrs["kind"] = _TABLE
    group.attrs["columns"] = json.dumps(columns)
    group.attrs["n_rows"] = len(rows)
    for column in columns:
        values = [row.get(column) for row in rows]
        data = _column_array(values)
        if data.dtype == object:
            group.create_dataset(column, data=data, dtype=_STR)
        else:
            group.create_dataset(column, data=data)
        null = np.array([v is None for v in values], dtype=bool)
        if null.any():
            group.create_dataset(f"{_NULL}/{column}", data=null)
    return group


def read_table(group: h5py.Group) -> list[dict]:
    """The rows of a table group, None where the value was None."""
    columns = json.loads(group.attrs["columns"])
    n_rows = int(group.attrs["n_rows"])
    data = {}
    for column in columns:
        ds = group[column]
        if h5py.check_string_dtype(ds.dtype) is not None:
            values = [v.decode() if isinstance(v, bytes) else str(v) for v in ds[()]]
        else:
            values = ds[()].tolist()
        null_path = f"{_NULL}/{column}"
        if null_path in group:
            values = [None if n else v for v, n in zip(values, group[null_path][()], strict=True)]
        data[column] = values
    return [{column: data[column][i] for column in columns} for i in range(n_rows)]


def _write_result(group: h5py.Group, result: RecordingResult) -> None:
    for key, value in result.attrs.items():
        group.attrs[key] = value
    for name, rows in result.tables.items():
        write_table(group, name, rows)
    for name, array in result.arrays.items():
        group.create_dataset(name, data=np.asarray(array))


def _attr(value: object) -> object:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


# -- reading ----------------------------------------------------------------------
@dataclass
class StoredRecording:
    """One recording's entry in a campaign store.

    Attributes
    ----------
    index : int
        Position in campaign order (0-based).
    path : str
    status : str
        ``ok``, ``failed`` or ``pending`` (not run: ``--fail-fast`` stop).
    error : str
    attrs : dict
        Everything stored on the recording's group (path, key, hashes, sample rate...).
    tables : dict of str -> list of dict
    arrays : dict of str -> ndarray
    diagnosis : DiagnoseOutcome or None
        Its diagnosis (``batch --diagnose``), None when the run did not diagnose
        or the analysis did not succeed.
    """

    index: int
    path: str
    status: str
    error: str
    attrs: dict = field(default_factory=dict)
    tables: dict[str, list[dict]] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    diagnosis: DiagnoseOutcome | None = None

    def table(self, name: str) -> list[dict]:
        return self.tables.get(name, [])


@dataclass
class Campaign:
    """A campaign store read back whole (results are small next to the recordings)."""

    path: Path
    attrs: dict
    recordings: list[StoredRecording]

    @property
    def settings(self) -> dict:
        return json.loads(self.attrs.get("settings", "{}"))

    @property
    def ok(self) -> list[StoredRecording]:
        return [r for r in self.recordings if r.status == "ok"]

    @property
    def failed(self) -> list[StoredRecording]:
        return [r for r in self.recordings if r.status == "failed"]

    @property
    def diagnose_settings(self) -> dict | None:
        """The diagnosis settings of the run that wrote the store, None without ``--diagnose``."""
        text = self.attrs.get("diagnose_settings")
        return None if text is None else json.loads(text)


def _read_group(group: h5py.Group, prefix: str = "") -> tuple[dict, dict]:
    tables, arrays = {}, {}
    for name, item in group.items():
        if not prefix and name == DIAGNOSIS:
            continue  # read by _read_diagnosis
        if isinstance(item, h5py.Group):
            if item.attrs.get("kind") == _TABLE:
                tables[prefix + name] = read_table(item)
            else:
                sub_tables, sub_arrays = _read_group(item, prefix + name + "/")
                tables.update(sub_tables)
                arrays.update(sub_arrays)
        else:
            arrays[prefix + name] = item[()]
    return tables, arrays


def _read_diagnosis(group: h5py.Group, path: str) -> DiagnoseOutcome:
    """A diagnosis group of the store or a diagnosis part file (root group)."""
    attrs = {k: _attr(v) for k, v in group.attrs.items()}
    summary = {}
    if "summary" in group:
        text = group["summary"][()]
        summary = json.loads(text.decode() if isinstance(text, bytes) else text)
    return DiagnoseOutcome(
        path=path,
        key=str(attrs.get("key", "")),
        content_hash=str(attrs.get("content_hash", "")),
        status=str(attrs.get("status", "")),
        verdict=str(attrs.get("verdict", "")),
        reason=str(attrs.get("reason", "")),
        summary=summary,
    )


def _write_diagnosis(group: h5py.Group, outcome: DiagnoseOutcome) -> None:
    group.attrs["status"] = outcome.status
    group.attrs["verdict"] = outcome.verdict
    group.attrs["reason"] = outcome.reason
    group.attrs["key"] = outcome.key
    group.attrs["content_hash"] = outcome.content_hash
    for name in ("fitted_error", "baseline_error"):
        value = getattr(outcome, name)
        group.attrs[name] = np.nan if value is None else float(value)
    if outcome.summary:
        text = json.dumps(outcome.summary, sort_keys=True, allow_nan=False)
        group.create_dataset("summary", data=text, dtype=_STR)


def open_campaign(path: str | Path) -> Campaign:
    """Read a campaign store.

    Raises
    ------
    GroanmeterError
        The file is missing, unreadable or not a groanmeter campaign store.
    """
    path = Path(path)
    try:
        fh = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise GroanmeterError(f"{path}: unreadable campaign store ({exc})") from None
    with fh:
        if _attr(fh.attrs.get("format")) != STORE_FORMAT:
            raise GroanmeterError(f"{path}: not a groanmeter campaign store (see groanmeter batch)")
        attrs = {k: _attr(v) for k, v in fh.attrs.items()}
        recordings = []
        group = fh.get("recordings", {})
        for name in sorted(group):
            item = group[name]
            rec_attrs = {k: _attr(v) for k, v in item.attrs.items()}
            tables, arrays = _read_group(item)
            path_text = str(rec_attrs.get("path", ""))
            recordings.append(
                StoredRecording(
                    index=int(name),
                    path=path_text,
                    status=str(rec_attrs.get("status", "")),
                    error=str(rec_attrs.get("error", "")),
                    attrs=rec_attrs,
                    tables=tables,
                    arrays=arrays,
                    diagnosis=(
                        _read_diagnosis(item[DIAGNOSIS], path_text) if DIAGNOSIS in item else None
                    ),
                )
            )
    return Campaign(path=path, attrs=attrs, recordings=recordings)


# -- writing ----------------------------------------------------------------------
@dataclass
class StoreEntry:
    """One recording as the store should list it.

    Attributes
    ----------
    path, key, content_hash : str
    status : str
        ``ok`` (results in the part file ``key``), ``failed`` or ``pending``.
    error : str
    """

    path: str
    key: str
    content_hash: str
    status: str
    error: str = ""


class CampaignStore:
    """The store file and its directory of per-recording part files.

    Parameters
    ----------
    path : path of ``campaign.h5``; parts live in ``campaign.h5.parts/``.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.parts_dir = self.path.with_name(self.path.name + ".parts")
        self.lock_path = self.path.with_name(f".{self.path.name}.lock")

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the store's write lock for the ``with`` block; fail at once if taken.

        An exclusive non-blocking ``flock`` on the hidden file ``.<store>.lock``
        beside the store. The OS releases it when the holder dies, so a killed
        run never blocks the next. The file is left in place: deleting it could
        let two runs lock two different files.

        Raises
        ------
        GroanmeterError
            Another run holds the lock.
        """
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise GroanmeterError(
                f"{self.path}: another groanmeter batch run holds this store; "
                "try again when it has finished"
            ) from None
        _held_locks.add(fd)
        try:
            yield
        finally:
            _held_locks.discard(fd)
            os.close(fd)

    def remove_stale_temporaries(self) -> list[Path]:
        """Delete temporary files a killed run left behind (never read: they are hidden).

        Called when a run starts, under :meth:`lock`: a live run's temporaries
        are not stale.
        """
        stale = list(self.path.parent.glob(f".{self.path.name}.*.part"))
        for folder in (self.parts_dir, self.diagnosis_dir):
            if folder.is_dir():
                stale += list(folder.glob(".*.part"))
        for path in stale:
            path.unlink(missing_ok=True)
        return stale

    def part_path(self, key: str) -> Path:
        return self.parts_dir / f"{key}.h5"

    @property
    def diagnosis_dir(self) -> Path:
        return self.parts_dir / DIAGNOSIS

    def diagnosis_part_path(self, key: str) -> Path:
        return self.diagnosis_dir / f"{key}.h5"

    def part_table(self, key: str, name: str) -> list[dict]:
        """Table ``name`` of the analysis part ``key`` (e.g. its events), [] if it has none."""
        part = self.part_path(key)
        try:
            with h5py.File(part, "r") as fh:
                group = fh["result"].get(name)
                return [] if group is None else read_table(group)
        except (OSError, KeyError) as exc:
            raise GroanmeterError(
                f"{part}: unreadable result part ({exc}); delete it and rerun"
            ) from None

    def read_diagnosis_part(self, key: str, path: str) -> DiagnoseOutcome | None:
        """The cached diagnosis ``key`` (for recording ``path``), None when there is none.

        A damaged part file (it cannot be: parts appear whole) is treated as absent.
        """
        part = self.diagnosis_part_path(key)
        if not part.is_file():
            return None
        try:
            with h5py.File(part, "r") as fh:
                return _read_diagnosis(fh, path)
        except (OSError, KeyError, ValueError):
            return None

    def write_diagnosis_part(self, outcome: DiagnoseOutcome, *, settings_hash: str) -> Path:
        """Write one diagnosis (``ok`` or ``no groan``) atomically to its part file."""
        from groanmeter import __version__

        if not outcome.cached:
            raise ValueError(f"only finished diagnoses are cached, not {outcome.path!r}")
        target = self.diagnosis_part_path(outcome.key)
        with atomic_path(target) as tmp:
            with h5py.File(tmp, "w") as fh:
                fh.attrs["format"] = DIAGNOSIS_PART_FORMAT
                fh.attrs["diagnosis_schema_version"] = DIAGNOSIS_SCHEMA_VERSION
                fh.attrs["settings_hash"] = settings_hash
                fh.attrs["groanmeter_version"] = __version__
                _write_diagnosis(fh, outcome)
        return target

    def is_done(self, key: str) -> bool:
        """A complete result for ``key`` exists (parts only appear whole)."""
        return self.part_path(key).is_file()

    def write_part(self, outcome: TaskOutcome) -> Path:
        """Write one successful outcome's results atomically to its part file."""
        if not outcome.ok or outcome.result is None:
            raise ValueError(f"only successful outcomes are cached, not {outcome.path!r}")
        target = self.part_path(outcome.key)
        with atomic_path(target) as tmp:
            with h5py.File(tmp, "w") as fh:
                fh.attrs["format"] = PART_FORMAT
                fh.attrs["schema_version"] = SCHEMA_VERSION
                fh.attrs["key"] = outcome.key
                fh.attrs["content_hash"] = outcome.content_hash
                fh.attrs["settings_hash"] = outcome.settings_hash
                _write_result(fh.create_group("result"), outcome.result)
        return target

    def write(
        self,
        entries: list[StoreEntry],
        *,
        settings: dict,
        settings_hash: str,
        diagnoses: list[DiagnoseOutcome | None] | None = None,
        diagnose_settings: dict | None = None,
        diagnose_settings_hash: str = "",
    ) -> None:
        """Rebuild the store from ``entries`` (in campaign order) and rename it into place.

        ``diagnoses`` (one per entry, None where there is none) and their
        settings are written when the run diagnoses (``batch --diagnose``).
        """
        counts = {s: sum(e.status == s for e in entries) for s in ("ok", "failed", "pending")}
        if diagnoses is not None and len(diagnoses) != len(entries):
            raise ValueError(f"{len(diagnoses)} diagnoses for {len(entries)} recordings")
        with atomic_path(self.path) as tmp:
            with h5py.File(tmp, "w") as fh:
                fh.attrs["format"] = STORE_FORMAT
                fh.attrs["schema_version"] = SCHEMA_VERSION
                fh.attrs["settings"] = json.dumps(settings, sort_keys=True)
                fh.attrs["settings_hash"] = settings_hash
                fh.attrs["n_recordings"] = len(entries)
                settings_json = json.dumps(settings, sort_keys=True)
                for status, count in counts.items():
                    fh.attrs[f"n_{status}"] = count
                if diagnoses is not None:
                    fh.attrs["diagnose_settings"] = json.dumps(diagnose_settings, sort_keys=True)
                    fh.attrs["diagnose_settings_hash"] = diagnose_settings_hash
                    fh.attrs["diagnosis_schema_version"] = DIAGNOSIS_SCHEMA_VERSION
                    for status in STATUSES:
                        count = sum(d is not None and d.status == status for d in diagnoses)
                        fh.attrs[f"n_diagnosis_{status.replace(' ', '_')}"] = count
                recordings = fh.create_group("recordings")
                width = max(5, len(str(len(entries))))
                for index, entry in enumerate(entries):
                    group = recordings.create_group(f"{index:0{width}d}")
                    if entry.status == "ok":
                        self._copy_part(entry, group)
                    group.attrs["path"] = entry.path
                    group.attrs["name"] = Path(entry.path).name
                    group.attrs["key"] = entry.key
                    group.attrs["content_hash"] = entry.content_hash
                    group.attrs["settings_hash"] = settings_hash
                    group.attrs["settings"] = settings_json
                    group.attrs["status"] = entry.status
                    group.attrs["error"] = entry.error
                    if diagnoses is not None and diagnoses[index] is not None:
                        _write_diagnosis(group.create_group(DIAGNOSIS), diagnoses[index])

    def _copy_part(self, entry: StoreEntry, group: h5py.Group) -> None:
        part = self.part_path(entry.key)
        try:
            with h5py.File(part, "r") as src:
                result = src["result"]
                for key, value in result.attrs.items():
                    group.attrs[key] = value
                for name in result:
                    src.copy(result[name], group, name=name)
        except (OSError, KeyError) as exc:
            raise GroanmeterError(
                f"{part}: unreadable result part ({exc}); delete it and rerun"
            ) from None
