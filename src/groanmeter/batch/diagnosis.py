"""``batch --diagnose``: diagnose every recording of a campaign that has groan events.

A campaign's diagnosis runs after its analysis, on the same executor: each
recording whose analysis found a groan event becomes a picklable
:class:`DiagnoseTask`; a worker runs :func:`run_diagnosis` on it, which calls
:func:`groanmeter.compare.diagnose.diagnose` serially (``map_fn=map``: the
parallelism is across recordings) and returns a :class:`DiagnoseOutcome`
whose ``summary`` is ``Diagnosis.to_dict()`` (``diagnose --json``) without
its wall time. The parent alone writes the outcomes to the store
(``store.py``).

A diagnosis has a status:

- ``ok``: diagnosed; ``verdict`` is the effect named, ``none`` or ``unexplained``;
- ``no groan``: nothing to diagnose, ``reason`` says why: the analysis found
  no groan event, or the diagnose channel has no groan with steady
  stick-slip cycles (:func:`groanmeter.compare.features.extract_features`);
- ``failed``: an error, one line; not cached, so a rerun retries it;
- ``pending``: not run (``--fail-fast`` stop, Ctrl-C).

Its resume key is the recording's content hash with the hash of the
:class:`DiagnoseSettings` (channel, candidates, diagnose's ``Settings``),
the calibration banks' keys (their size, version and ranges) and
:data:`DIAGNOSIS_SCHEMA_VERSION`: changing the analysis settings does not
redo the diagnoses, changing the diagnosis settings does not redo the
analysis.

The calibration banks (:mod:`groanmeter.compare.bank`) are loaded in the
parent before any task runs (:func:`prepare_banks`), built on the executor
when not cached yet, so no two workers build the same bank. (Were they to,
each would write it through an atomic rename and the bank would still be
read whole; only the work would be doubled.)
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from groanmeter.errors import GroanmeterError, RecordingError, failure_line
from groanmeter.tomlfile import is_number

#: Bumped whenever the stored diagnosis layout or what a diagnosis holds changes meaning.
DIAGNOSIS_SCHEMA_VERSION = 1

#: Statuses of a recording's diagnosis (module docstring).
STATUSES = ("ok", "no groan", "failed", "pending")

#: Why a recording without groan events is not diagnosed.
NO_GROAN_EVENT = "the analysis found no groan event"

#: Bank entries per executor task while a bank is built (amortizes per-task overhead).
BANK_CHUNKSIZE = 16


def default_settings():
    """The diagnose ``Settings`` that :func:`~groanmeter.compare.diagnose.diagnose` uses
    when given none (read at call time, so a changed default is seen)."""
    from groanmeter.compare.diagnose import diagnose

    return inspect.signature(diagnose).parameters["settings"].default


@dataclass(frozen=True)
class DiagnoseSettings:
    """What a campaign's diagnoses take (and so their resume key).

    Attributes
    ----------
    channel : str
        The acceleration channel whose groan the model is fitted to.
    candidates : tuple of str or None
        Effects to test; None: every registered effect.
    settings : groanmeter.compare.diagnose.Settings or None
        Thresholds and budgets; None: diagnose's defaults
        (:func:`default_settings`).
    """

    channel: str = "caliper"
    candidates: tuple[str, ...] | None = None
    settings: object = None

    def __post_init__(self) -> None:
        if self.settings is None:
            object.__setattr__(self, "settings", default_settings())
        if self.candidates is not None:
            object.__setattr__(self, "candidates", tuple(str(c) for c in self.candidates))

    def to_dict(self) -> dict:
        return {
            "channel": self.channel,
            "candidates": None if self.candidates is None else list(self.candidates),
            "settings": self.settings.to_dict(),
        }

    @classmethod
    def from_config(cls, table: dict) -> DiagnoseSettings:
        """From a config's ``[diagnose]`` table: ``channel``, ``candidates`` and any field
        of diagnose's ``Settings`` (e.g. ``baseline_budget``), checked by name.

        Raises
        ------
        GroanmeterError
            An unknown key, or a value of the wrong type.
        """
        from groanmeter.compare.diagnose import Settings

        fields = {f.name: f for f in dataclasses.fields(Settings)}
        known = ["channel", "candidates", *fields]
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise GroanmeterError(f"unknown [diagnose] key(s) {unknown}; known: {', '.join(known)}")
        base = default_settings()
        changes = {}
        for name, value in table.items():
            if name not in fields:
                continue
            expected = type(getattr(base, name))
            if not is_number(value):
                raise GroanmeterError(f"[diagnose] {name} = {value!r} is not a number")
            if expected is int and value != int(value):
                raise GroanmeterError(f"[diagnose] {name} = {value!r} is not a whole number")
            changes[name] = expected(value)
        candidates = table.get("candidates")
        if isinstance(candidates, str):
            candidates = [candidates]
        if candidates is not None and not (
            isinstance(candidates, list) and all(isinstance(c, str) for c in candidates)
        ):
            raise GroanmeterError(f"[diagnose] candidates = {candidates!r} is not a list of names")
        if not isinstance(table.get("channel", ""), str):
            raise GroanmeterError(f"[diagnose] channel = {table['channel']!r} is not a name")
        return cls(
            channel=str(table.get("channel", "caliper")),
            candidates=None if candidates is None else tuple(candidates),
            settings=dataclasses.replace(base, **changes),
        )

    def tested_effects(self) -> list[type]:
        """The effect classes the features can reveal, among the candidates (their banks).

        Raises
        ------
        GroanmeterError
            An unknown candidate name.
        """
        from groanmeter.effects.registry import available_effects, get_effect

        if self.candidates is None:
            classes = [available_effects()[name] for name in sorted(available_effects())]
        else:
            classes = [get_effect(name) for name in self.candidates]
        return [cls for cls in classes if cls.identifiable_from_acceleration]

    def bank_keys(self) -> list[str]:
        """The keys of the calibration banks a diagnosis reads: the baseline's, then each
        tested effect's (they change with the bank sizes, ranges and version)."""
        from groanmeter.compare.starts import bank_spec

        return [bank_spec().key(), *(bank_spec(cls).key() for cls in self.tested_effects())]

    @property
    def settings_hash(self) -> str:
        """SHA-256 (hex) of the settings, the bank keys and the schema."""
        payload = {
            "diagnose": self.to_dict(),
            "banks": self.bank_keys(),
            "schema": DIAGNOSIS_SCHEMA_VERSION,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class DiagnoseTask:
    """One recording to diagnose (picklable: all a worker needs).

    Attributes
    ----------
    path, content_hash : str
    settings : DiagnoseSettings
    settings_hash : str
        ``settings.settings_hash``, computed once in the parent.
    """

    path: str
    content_hash: str
    settings: DiagnoseSettings
    settings_hash: str

    @property
    def key(self) -> str:
        """Resume key: content hash and diagnosis settings hash (hex prefixes)."""
        return diagnosis_key(self.content_hash, self.settings_hash)


def diagnosis_key(content_hash: str, settings_hash: str) -> str:
    return f"{content_hash[:32]}-{settings_hash[:32]}"


@dataclass
class DiagnoseOutcome:
    """What a worker returns for one :class:`DiagnoseTask`, or what the store holds.

    Attributes
    ----------
    path, key, content_hash : str
    status : str
        ``ok``, ``no groan``, ``failed`` or ``pending`` (module docstring).
    verdict : str
        The verdict (``ok``), else "".
    reason : str
        The verdict's reason (``ok``), why there is nothing to diagnose
        (``no groan``) or the one-line error (``failed``).
    summary : dict
        ``Diagnosis.to_dict()`` without ``wall_time_s`` (``ok``), else empty.
    elapsed_s, cpu_s : float
        Wall and CPU time of the diagnosis on the worker, s (not stored).
    worker_pid : int
    """

    path: str
    key: str
    content_hash: str
    status: str
    verdict: str = ""
    reason: str = ""
    summary: dict = field(default_factory=dict)
    elapsed_s: float = 0.0
    cpu_s: float = 0.0
    worker_pid: int = 0

    @property
    def cached(self) -> bool:
        """Whether the store keeps it across runs (a failure is retried)."""
        return self.status in ("ok", "no groan")

    @property
    def fitted_error(self) -> float | None:
        return self.summary.get("fitted_error")

    @property
    def baseline_error(self) -> float | None:
        return self.summary.get("baseline", {}).get("error")


def run_diagnosis(task: DiagnoseTask) -> DiagnoseOutcome:
    """Diagnose one recording (top level, for worker processes); never raises for a bad file.

    The diagnose channel's groan is checked first
    (:func:`~groanmeter.compare.features.extract_features`): a recording it
    finds nothing to compare in is ``no groan`` with its reason; an unknown
    channel or any other error is ``failed`` with a one-line message naming
    the file.
    """
    from groanmeter.compare.diagnose import diagnose
    from groanmeter.compare.features import extract_features
    from groanmeter.htmlreport import clean
    from groanmeter.io.readers import open_recording

    started, started_cpu = time.perf_counter(), time.process_time()
    outcome = DiagnoseOutcome(
        task.path, task.key, task.content_hash, "failed", worker_pid=os.getpid()
    )
    s = task.settings
    try:
        with open_recording(task.path) as recording:
            try:
                extract_features(recording, channel=s.channel)
            except RecordingError:
                raise
            except GroanmeterError as exc:
                outcome.status, outcome.reason = "no groan", failure_line(exc)
            else:
                result = diagnose(
                    recording,
                    channel=s.channel,
                    candidates=None if s.candidates is None else list(s.candidates),
                    settings=s.settings,
                    map_fn=map,
                )
                summary = clean(result.to_dict())
                summary.pop("wall_time_s", None)  # results must not depend on timing
                outcome.status, outcome.summary = "ok", summary
                outcome.verdict, outcome.reason = result.verdict, result.reason
    except Exception as exc:  # noqa: BLE001 - isolate every bad recording, see docstring
        message = failure_line(exc)
        outcome.status = "failed"
        outcome.reason = message if task.path in message else f"{task.path}: {message}"
    outcome.elapsed_s = time.perf_counter() - started
    outcome.cpu_s = time.process_time() - started_cpu
    return outcome


def has_groan(events: Sequence[dict]) -> bool:
    """Whether a recording's stored analysis ``events`` table holds a groan event."""
    return any(e.get("kind") == "groan" for e in events)


def prepare_banks(
    settings: DiagnoseSettings,
    map_fn: Callable = map,
    *,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[str]:
    """Load every calibration bank the diagnoses read, building a missing one on ``map_fn``.

    Run in the parent before the tasks, so each bank is built once and the
    workers only read it from the cache. Returns the names of the banks built
    now. ``progress(bank, done, total)`` follows a build.
    """
    from groanmeter.compare import bank
    from groanmeter.compare.starts import bank_spec

    built = []
    for cls in [None, *settings.tested_effects()]:
        spec = bank_spec(cls)
        name = "baseline" if cls is None else cls.name
        cached = any(
            (folder / bank.file_name(spec)).is_file()
            for folder in (bank.SHIPPED_DIR, bank.cache_dir())
        )
        report = None if progress is None else (lambda d, t, n=name: progress(n, d, t))
        bank.load(spec, map_fn=map_fn, progress=report)
        if not cached:
            built.append(name)
    return built
