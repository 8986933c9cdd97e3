"""Diagnose a held-out set and tabulate the verdicts against the truth (issue 12's test).

Usage (from the repository root; generate the sets first, see README.md)::

    python -m tests.heldout.evaluate /tmp/heldout/controls /tmp/heldout/effects --jobs 2 \\
        --out results.json --table confusion.md

Every recording of each set directory (its ``manifest.json``) is diagnosed with
groanmeter's defaults (``groanmeter.compare.diagnose.diagnose``, candidates on
``--jobs`` processes) exactly as ``groanmeter diagnose REC`` would; with
``--recordings-at-once``, ``--jobs`` recordings are diagnosed at a time, each in
one process (the slow suite's way: the same verdicts, more per hour). Per recording
the result holds the hidden effects and brake channel (from the truth), the
verdict, the baseline error, the named model's error and its reduction, the
wall time, and what diagnose said about effects it could not test; a recording
that diagnose refuses (its one-line error, e.g. no steady stick-slip cycles) gets
the verdict ``error`` and the message. The table counts verdicts per hidden cause.

**The oracle** (:func:`oracle`): on a recording whose hidden effects are all
feature-tested built-ins, the true model (every parameter the generator drew,
the effects at their true values) is fitted in diagnose's own comparison with
only the unmeasured pedal free (the forcing level), once with the effects and
once without. Its error with them is the least any model in diagnose's space can
reach, and the fall from without to with is how much of the effect this
comparison can see at all in that recording. The effect is *visible* when the
fall is at least issue 12's 50 %: the per-effect criterion is then the issue's
(named, error down >= 50 %); an effect that even the truth cannot show is to be
reported as not explained (``none`` or ``unexplained``), never as another
effect. Nor can diagnose be asked to name an effect that its calibrated baseline
already fits within the noise floor of recordings without one (:func:`visible`).

**The controls' truth** (``truth_error``, :func:`true_model_error`): on a
control, the paper's model at every parameter the generator drew, with only the
forcing level free. Where even it is above the noise floor, the recording is
beyond what one steady orbit of the paper's model reproduces (round 11: events on
orbits from 19 to 37 Hz in one recording), and ``none`` cannot come from the
calibration; the control table says how many controls the truth fits and how
many of those got ``none`` (:func:`control_table`).
"""

from __future__ import annotations

import functools
import json
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import click

#: What each hidden effect must give: named (features or force timing), or reported as not
#: identifiable (the verdict is then the calibrated baseline's: none).
IDENTIFIABLE = {"stribeck", "caliper_mode", "pad_viscous"}
#: The oracle's fall (without -> with the true effects) at which an effect is visible.
VISIBLE_FALL = 0.5


def expected(hidden: list[str], brake_channel: str | None) -> str:
    """The verdict a recording should get: ``none``, an effect, effects joined by ``+``."""
    named = [e for e in hidden if e in IDENTIFIABLE or (e == "hydraulic_lag" and brake_channel)]
    return "+".join(named) if named else "none"


def true_model_error(measured, truth: dict, *, with_effects: bool = True) -> float | None:
    """The generator's true model (every parameter it drew; its effects, unless
    ``with_effects`` is False) in diagnose's own comparison with only the unmeasured
    forcing level free: the least error any model of diagnose's space reaches on the
    recording. None when an effect is not a feature-tested built-in, or when the model
    gives no steady stick-slip at any level."""
    from groanmeter.compare.diagnose import Settings
    from groanmeter.compare.fit import fit
    from groanmeter.compare.simulation import COMPARE_FS_HZ
    from groanmeter.compare.space import LEVEL
    from groanmeter.compare.starts import bank_starts
    from groanmeter.effects.registry import get_effect
    from groanmeter.errors import GroanmeterError
    from groanmeter.model.spec import ModelSpec

    hidden = truth["effects"] if with_effects else []
    if any(e["name"] not in IDENTIFIABLE for e in hidden):
        return None
    effects = [get_effect(e["name"])(**{k: v for k, v in e.items() if k != "name"}) for e in hidden]
    spec = ModelSpec(fs_hz=COMPARE_FS_HZ).with_values(truth["params"]).with_effects(effects)
    starts = bank_starts(measured, [LEVEL], Settings.bank_starts)
    try:
        return fit(measured, spec, free=[LEVEL], starts=starts, refine=(0.1,)).error
    except GroanmeterError:  # no steady stick-slip at any level: the truth shows nothing
        return None


def oracle(measured, truth: dict) -> dict | None:
    """The true model's error with and without its effects (module docstring), or None
    when an effect is not a feature-tested built-in."""
    if not truth["effects"]:
        return None
    errors = {"with": true_model_error(measured, truth)}  # None: not a feature-tested built-in
    if errors["with"] is not None:
        errors["without"] = true_model_error(measured, truth, with_effects=False)
    if None in errors.values():
        return None
    fall = 1.0 - errors["with"] / errors["without"]
    return {
        "error_without": errors["without"],
        "error_with": errors["with"],
        "fall": fall,
        "shows_effect": fall >= VISIBLE_FALL,
    }


def diagnose_recording(path: Path, jobs: int = 2) -> dict:
    """Diagnose one held-out recording (the CLI's defaults) and compare with its truth."""
    from groanmeter.compare.diagnose import diagnose
    from groanmeter.effects.registry import available_effects
    from groanmeter.errors import GroanmeterError
    from groanmeter.executors import make_executor
    from groanmeter.io import open_recording
    from groanmeter.sim.fast import load_kernels

    loaded = sorted(n for n, cls in available_effects().items() if cls.source_file)
    if loaded:  # each is one more candidate, and the baseline is polished from its fit too
        raise RuntimeError(f"effect files are registered in this process: {', '.join(loaded)}")
    truth = json.loads(path.with_name(path.stem + ".truth.json").read_text())
    hidden = [e["name"] for e in truth["effects"]]
    brake = truth.get("brake_channel")
    load_kernels()
    truth_of = {
        "recording": path.name,
        "hidden": hidden,
        "brake_channel": brake,
        "expected": expected(hidden, brake),
        "oracle": None,
        "truth_error": None,
    }
    started = time.perf_counter()
    try:
        with open_recording(path) as recording, make_executor(jobs) as executor:
            result = diagnose(recording, map_fn=executor.simulation_map())
    except GroanmeterError as exc:  # what `groanmeter diagnose` reports in one line, exit 1
        return {
            **truth_of,
            "verdict": "error",
            "error": str(exc),
            "effects": [],
            "path": "",
            "baseline_error": None,
            "fitted_error": None,
            "reduction": None,
            "round_reductions": [],
            "not_tested": {},
            "wall_time_s": time.perf_counter() - started,
        }
    wall_time_s = time.perf_counter() - started
    truth_of["oracle"] = oracle(result.measured, truth)
    truth_of["truth_error"] = true_model_error(result.measured, truth) if not hidden else None
    named = result.named
    not_tested = {
        c.effect: c.note for c in result.candidates if not c.identifiable or c.tested == "no"
    }
    return {
        **truth_of,
        "verdict": result.verdict,
        "effects": result.effects,
        "path": result.path,
        "baseline_error": result.baseline.error,
        "fitted_error": result.fitted_error,
        "reduction": None if named is None else 1.0 - result.fitted_error / result.baseline.error,
        "round_reductions": [None if r.named is None else r.named.reduction for r in result.rounds],
        "not_tested": not_tested,
        "wall_time_s": wall_time_s,
    }


def diagnose_recordings(paths: list[Path], jobs: int = 2) -> Iterator[dict]:
    """:func:`diagnose_recording` of each path in order, ``jobs`` recordings at a time,
    each in one process: the most recordings per hour (the slow suite), the same
    verdicts and errors (a fit is the same with any map); each wall time is then one
    process's."""
    from groanmeter.executors import make_executor
    from groanmeter.sim.fast import load_kernels

    load_kernels()  # before forking: no worker compiles them again
    with make_executor(jobs, n_tasks=len(paths)) as executor:
        yield from executor.map(functools.partial(diagnose_recording, jobs=1), paths)


def recordings(set_dir: Path) -> list[Path]:
    manifest = json.loads((set_dir / "manifest.json").read_text())
    return [set_dir / entry["file"] for entry in manifest["recordings"]]


def confusion_table(results: list[dict]) -> str:
    """Markdown: per hidden cause, how many recordings got each verdict."""
    rows: dict[str, Counter] = {}
    for r in results:
        cause = "+".join(r["hidden"]) or "none (control)"
        if r["brake_channel"]:
            cause += f" ({r['brake_channel']})"
        rows.setdefault(cause, Counter())[r["verdict"]] += 1
    verdicts = sorted({r["verdict"] for r in results})
    lines = [
        "| hidden | n | " + " | ".join(verdicts) + " |",
        "|---|---|" + "---|" * len(verdicts),
    ]
    for cause, counts in sorted(rows.items()):
        cells = " | ".join(str(counts.get(v, "")) for v in verdicts)
        lines.append(f"| {cause} | {sum(counts.values())} | {cells} |")
    return "\n".join(lines)


def visible(result: dict, noise_floor: float) -> bool:
    """Whether diagnose can be asked to name the recording's effects: the truth shows them
    (the oracle's fall >= :data:`VISIBLE_FALL`) and the calibrated baseline without them
    is not already as close as a recording without any effect (its error above
    ``noise_floor``)."""
    o = result["oracle"]
    return bool(o and o["shows_effect"] and (result["baseline_error"] or 0.0) > noise_floor)


def oracle_table(results: list[dict], noise_floor: float) -> str:
    """Markdown: per recording with an oracle, what the truth shows against the verdict."""
    lines = [
        "| recording | hidden | brake | true model: without -> with effects | visible | "
        "calibrated baseline | verdict | error fall |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        o = r["oracle"]
        if o is None:
            continue
        fall = "" if r["reduction"] is None else f"{-100 * r['reduction']:.0f} %"
        base = r["baseline_error"]
        lines.append(
            f"| {r['recording']} | {'+'.join(r['hidden'])} | {r['brake_channel'] or ''} | "
            f"{o['error_without']:.3f} -> {o['error_with']:.3f} ({-100 * o['fall']:.0f} %) | "
            f"{'yes' if visible(r, noise_floor) else 'no'} | "
            f"{'' if base is None else f'{base:.3f}'} | {r['verdict']} | {fall} |"
        )
    return "\n".join(lines)


def truth_fits(result: dict, noise_floor: float) -> bool:
    """Whether the true model of a control fits it within ``noise_floor`` in diagnose's
    comparison (:func:`true_model_error`): where it does not, no calibration of the
    paper's model can reach ``none``."""
    e = result.get("truth_error")
    return e is not None and e <= noise_floor


def control_table(results: list[dict], noise_floor: float) -> str:
    """Markdown: per control, the true model's error against the calibrated baseline and
    the verdict, then how many the truth fits within the floor and how many of them got
    ``none``."""
    controls = [r for r in results if not r["hidden"]]
    lines = [
        "| control | brake | true model | calibrated baseline | verdict |",
        "|---|---|---|---|---|",
    ]
    for r in controls:
        e, base = r.get("truth_error"), r["baseline_error"]
        lines.append(
            f"| {r['recording']} | {r['brake_channel'] or ''} | "
            f"{'' if e is None else f'{e:.3f}'} | {'' if base is None else f'{base:.3f}'} | "
            f"{r['verdict']} |"
        )
    fitted = [r for r in controls if truth_fits(r, noise_floor)]
    n_none = sum(r["verdict"] == "none" for r in fitted)
    lines.append(
        f"\nThe true model fits {len(fitted)} of the {len(controls)} controls within the noise "
        f"floor {noise_floor:g}; {n_none} of those {len(fitted)} got none."
    )
    return "\n".join(lines)


def tables(results: list[dict]) -> str:
    """The confusion table, the oracle table and the control table (at diagnose's noise
    floor)."""
    from groanmeter.compare.diagnose import Settings

    floor = Settings.noise_floor
    return "\n\n".join(
        [confusion_table(results), oracle_table(results, floor), control_table(results, floor)]
    )


@click.command()
@click.argument("set_dirs", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--jobs", type=int, default=2, show_default=True)
@click.option(
    "--recordings-at-once",
    is_flag=True,
    help="Diagnose --jobs recordings at a time, each in one process (the slow suite's way: "
    "more recordings per hour, the same verdicts; each wall time is one process's).",
)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="results JSON")
@click.option("--table", type=click.Path(dir_okay=False, path_type=Path), help="markdown table")
def main(set_dirs, jobs, recordings_at_once, out, table):
    """Diagnose every recording of SET_DIRS; print one JSON line each, then the table."""
    paths = [path for set_dir in set_dirs for path in recordings(set_dir)]
    if recordings_at_once:
        outcomes = diagnose_recordings(paths, jobs)
    else:
        outcomes = (diagnose_recording(path, jobs) for path in paths)
    results = []
    for result in outcomes:  # one line as each recording is done
        results.append(result)
        click.echo(json.dumps(result), err=False)
    text = tables(results)
    click.echo(text)
    if out is not None:
        out.write_text(json.dumps(results, indent=1))
    if table is not None:
        table.write_text(text + "\n")


if __name__ == "__main__":
    main()
