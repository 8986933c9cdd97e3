"""Options shared by several commands, as reusable decorators and parsers."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from groanmeter.errors import GroanmeterError

if TYPE_CHECKING:
    from groanmeter.analysis.events import Detection
    from groanmeter.io.recording import Recording


def parse_range(value: str | None, *, what: str, unit: str, example: str):
    """``"LO-HI"`` -> (LO, HI) as floats with 0 <= LO < HI; click.BadParameter otherwise."""
    if value is None:
        return None
    try:
        lo_text, hi_text = value.replace(",", "-").split("-")
        lo, hi = float(lo_text), float(hi_text)
    except ValueError:
        raise click.BadParameter(f"{value!r} is not {what} in {unit}, e.g. {example}") from None
    if not 0 <= lo < hi:
        raise click.BadParameter(f"{value!r} needs 0 <= {what.replace('-', ' < ')}")
    return lo, hi


def parse_band(value: str | None) -> tuple[float, float] | None:
    """``"50-250"`` -> (50.0, 250.0) Hz; raises click.BadParameter otherwise."""
    return parse_range(value, what="LO-HI", unit="Hz", example="50-250")


def _band_callback(ctx, param, value):
    return parse_band(value)


band_option = click.option(
    "--band",
    callback=_band_callback,
    metavar="LO-HI",
    help="Zero-phase band-pass in Hz before computing, e.g. 50-250.",
)


def _pressure_gain_callback(ctx, param, value):
    import math

    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"{value:g} N/bar must be a finite number > 0")
    return value


pressure_gain_option = click.option(
    "--pressure-gain",
    "pressure_gain_n_per_bar",
    type=float,
    default=None,
    metavar="N_PER_BAR",
    callback=_pressure_gain_callback,
    help="The model's normal force per bar of line pressure, N/bar, to use a brake-pressure "
    "channel (bar, mbar, hPa, Pa, kPa, MPa, psi) as the normal force when there is no "
    "force channel. The brake torque is rb mu Fn, so Fn counts both pad faces: 2 x piston "
    "area on one side x 1e5 Pa/bar, e.g. one 20 cm^2 piston of a floating caliper: "
    "2 x 2e-3 m^2 x 1e5 Pa = 400 N/bar. Without it a pressure channel is not used.",
)


def simulation_jobs_option(what: str):
    """``--jobs``: worker processes for ``what`` (diagnose, fit); default 2."""
    return click.option(
        "--jobs",
        type=click.IntRange(min=1),
        default=2,
        show_default=True,
        help=f"Worker processes for {what}.",
    )


json_option = click.option(
    "--json", "as_json", is_flag=True, help="Print results as JSON on stdout."
)

channel_option = click.option(
    "--channel",
    "channels",
    multiple=True,
    metavar="NAME|INDEX",
    help="Channel by name (case-insensitive) or index; repeat for several. Default: all.",
)


#: Most output samples (times --substeps) one simulation may produce: about 200 bytes
#: each in memory, so ~2 GB (208 s at 48 kHz).
MAX_SIMULATION_SAMPLES = 10_000_000


def _flag(name: str) -> str:
    return "--" + name.removesuffix("_s").removesuffix("_hz").removesuffix("_n").replace("_", "-")


def suffix_callback(suffixes: tuple[str, ...], what: str):
    """A click callback refusing an output path that does not end in one of ``suffixes``
    (``simulate -o run.png`` wrote HDF5 under a .png name, ``compare -o r.png`` HTML)."""

    def callback(ctx, param, value):
        if value is not None and not str(value).lower().endswith(suffixes):
            raise click.BadParameter(
                f"{str(value)!r}: {what} needs a name ending in {' or '.join(suffixes)}"
            )
        return value

    callback.suffixes = suffixes
    return callback


HTML_NAME = suffix_callback((".html", ".htm"), "an HTML report")
HDF5_NAME = suffix_callback((".h5", ".hdf5"), "an HDF5 file")
CSV_NAME = suffix_callback((".csv",), "a CSV table")
SUMMARY_NAME = suffix_callback((".csv", ".json"), "a summary")


def check_command_outputs(outputs, *, figures=(), inputs=()) -> None:
    """A command's outputs checked before any work: none replaces an input or another
    output (:func:`groanmeter.io.outputs.check_outputs`), then each figure path names a
    figure format (:func:`groanmeter.plots.figure.check_figure_path`, imported only when
    there is one, so the CLI starts without matplotlib). ``None`` entries are skipped."""
    from groanmeter.io.outputs import check_outputs

    check_outputs([*outputs, *figures], inputs=inputs)
    figures = [path for path in figures if path is not None]
    if figures:
        from groanmeter.plots.figure import check_figure_path

        for path in figures:
            check_figure_path(path)


def check_finite_options(opts: dict) -> None:
    """click.BadParameter naming the flag of the first float option that is inf or NaN
    (``--duration inf``, ``--set mu_k=nan``, ``--gamma inf``...)."""
    import math

    for name, value in opts.items():
        if isinstance(value, dict):
            for key, item in value.items():
                if isinstance(item, float) and not math.isfinite(item):
                    hint = "--set" if name == "param_sets" else _flag(key)
                    raise click.BadParameter(
                        f"{key}={item!r} is not a finite number", param_hint=hint
                    )
        elif isinstance(value, float) and not math.isfinite(value):
            flag = {"fs_hz": "--fs", "force_n": "--force"}.get(name, _flag(name))
            raise click.BadParameter(f"{value!r} is not a finite number", param_hint=flag)


def check_simulation_size(duration_s: float, fs_hz: float, substeps: int = 1) -> None:
    """click.BadParameter when duration x sample rate (x substeps) exceeds
    :data:`MAX_SIMULATION_SAMPLES` (``--duration 1e6`` or ``--fs 1e9`` would need TBs)."""
    n = duration_s * fs_hz * substeps
    if n > MAX_SIMULATION_SAMPLES:
        raise click.BadParameter(
            f"{duration_s:g} s at {fs_hz:g} Hz"
            + (f" x {substeps} substeps" if substeps > 1 else "")
            + f" is {n:.3g} samples, more than {MAX_SIMULATION_SAMPLES:.0e} "
            f"({MAX_SIMULATION_SAMPLES / 48000:.0f} s at 48 kHz): shorten --duration or lower --fs",
            param_hint="--duration/--fs",
        )


def model_inputs(opts: dict) -> list[str]:
    """Input files named by the model options (--params, --effect-file, --force-from):
    outputs must not replace them (:func:`groanmeter.io.outputs.check_outputs`)."""
    inputs = [opts.get("params_file"), *(opts.get("effect_files") or ())]
    force_from = opts.get("force_from")
    if force_from:
        rec, sep, _ = force_from.rpartition(":")
        inputs.append(force_from if Path(force_from).is_file() or not sep else rec)
    return [p for p in inputs if p]


def events_option(help_text: str):
    """``--events FILE.json|-``: detect's JSON, read with :func:`load_detection`."""
    return click.option("--events", "events_source", metavar="FILE.json|-", help=help_text)


def load_detection(source: str) -> Detection:
    """A Detection from detect's JSON in a file, or on stdin for ``-``."""
    from groanmeter.analysis.events import Detection

    if source == "-":
        text, where = sys.stdin.read(), "<stdin>"
    else:
        try:
            text, where = Path(source).read_text(), source
        except OSError as exc:
            raise GroanmeterError(f"{source}: cannot read events ({exc.strerror})") from None
    try:
        payload = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GroanmeterError(f"{where}: not detect --json output ({exc.msg})") from None
    try:
        return Detection.from_dict(payload)
    except GroanmeterError as exc:
        raise GroanmeterError(f"{where}: {exc}") from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or a.samefile(b)
    except OSError:
        return False


def check_detection_recording(detection: Detection, recording: Recording) -> None:
    """Raise unless ``detection`` was made on ``recording`` (same file).

    Events detected in memory (no recording named) and in-memory recordings
    are not checked.
    """
    if detection.recording is None or recording.path is None:
        return
    if not _same_file(Path(detection.recording), Path(recording.path)):
        raise GroanmeterError(
            f"the events are for {detection.recording}, not {Path(recording.path).resolve()}; "
            "run 'groanmeter detect' on this recording"
        )


def echo_json(payload: object) -> None:
    """Write ``payload`` as JSON on stdout (NaN becomes null)."""
    click.echo(json.dumps(_clean(payload), indent=2))


def _clean(value: object) -> object:
    import math

    import numpy as np

    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def progress_enabled() -> bool:
    """Progress bars only when stderr is a terminal and --quiet is not set."""
    ctx = click.get_current_context(silent=True)
    quiet = bool(ctx and ctx.find_root().obj and ctx.find_root().obj.get("quiet"))
    return not quiet and sys.stderr.isatty()


class Progress:
    """Progress of one stage on stderr: a bar on a terminal, plain lines otherwise.

    Called as ``progress(done, total, best_error)`` (the fitters' callback);
    :meth:`say` prints a stage line. Plain lines come at every tenth of the
    total, so a log shows a long run moving without flooding it.
    """

    def __init__(self, stage: str):
        self.stage = stage
        self.tty = sys.stderr.isatty()
        self._last_tenth = -1
        self._started = None

    def __call__(self, done: int, total: int, best: float | None = None) -> None:
        import time

        if self._started is None:
            self._started = time.perf_counter()
        total = max(total, done, 1)
        best_text = "" if best is None else f"  best E {best:.4f}"
        if self.tty:
            filled = int(30 * done / total)
            bar = "#" * filled + "-" * (30 - filled)
            end = "\n" if done >= total else ""
            click.echo(f"\r{self.stage} [{bar}] {done}/{total}{best_text}", nl=False, err=True)
            if end:
                click.echo("", err=True)
            return
        tenth = int(10 * done / total)
        if tenth != self._last_tenth:
            self._last_tenth = tenth
            elapsed = time.perf_counter() - self._started
            click.echo(f"{self.stage}: {done}/{total}{best_text} ({elapsed:.0f} s)", err=True)

    def say(self, line: str) -> None:
        """One line about the stage (after a bar, on its own line)."""
        if self.tty:
            click.echo("", err=True)
        click.echo(f"{self.stage}: {line}", err=True)


def progress_callback(stage: str) -> Progress | None:
    """A :class:`Progress` for ``stage``, or None under ``--quiet``."""
    ctx = click.get_current_context(silent=True)
    quiet = bool(ctx and ctx.find_root().obj and ctx.find_root().obj.get("quiet"))
    return None if quiet else Progress(stage)


def window_options(func):
    """--events / --event / --start / --end, shared by spectrum and waterfall."""
    func = click.option(
        "--end", "end_s", type=float, default=None, metavar="S", help="Window end, s."
    )(func)
    func = click.option(
        "--start", "start_s", type=float, default=None, metavar="S", help="Window start, s."
    )(func)
    func = click.option(
        "--event",
        type=click.IntRange(min=0),
        default=None,
        metavar="N",
        help="Analyse event N: detect's id in --events, else as found by 'groanmeter "
        "detect' with its default settings.",
    )(func)
    func = events_option(
        "Events from 'groanmeter detect REC --json' (a file, or - for stdin) that "
        "--event N refers to, so ids match a detect run with custom options. Default: "
        "detect with default settings."
    )(func)
    return func


def check_window_options(event, start_s, end_s, events_source=None) -> None:
    if events_source is not None and event is None:
        raise click.BadParameter("--events needs --event N", param_hint="--events")
    if event is not None and (start_s is not None or end_s is not None):
        raise click.BadParameter("use either --event or --start/--end", param_hint="--event")
    if start_s is not None and start_s < 0:
        raise click.BadParameter(f"{start_s=} must be >= 0 s", param_hint="--start")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise click.BadParameter(f"{end_s=} must be > {start_s=}", param_hint="--end")


def window_detection(events_source, recording):
    """detect's events read from ``--events`` and checked against ``recording``, or None."""
    if events_source is None:
        return None
    detection = load_detection(events_source)
    check_detection_recording(detection, recording)
    return detection
