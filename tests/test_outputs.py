"""Outputs never destroy inputs, are checked before any computation, and appear whole or not.

``io.outputs.check_output_path`` refuses an output that is an input
recording, the sidecar of an input, another input (events JSON, config,
store) or an existing foreign HDF5 where a campaign store is written, and a
path that cannot be written; every command runs it before reading its
input. Multi-output commands write all their outputs at the end, or none.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from test_ingest import groan_like

from groanmeter.cli.main import cli
from groanmeter.io import Channel
from groanmeter.io.atomic import atomic_outputs
from groanmeter.io.outputs import OutputError, check_output_path, check_outputs
from groanmeter.io.soundfile_reader import write_soundfile

FS = 8000


@pytest.fixture
def rec(tmp_path):
    """A groan-like caliper recording with its sidecar: rec.wav + rec.json."""
    path = tmp_path / "rec.wav"
    write_soundfile(path, groan_like(FS)[:, None], FS, [Channel("caliper", "acceleration", "g")])
    return path


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _refused(result, path, problem):
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    (line,) = result.output.strip().splitlines()
    assert line.startswith(f"Error: {path}: ") and problem in line, line


@pytest.mark.parametrize(
    "target, problem",
    [("rec.wav", "is an input of this command"), ("rec.json", "is the sidecar of the input")],
)
@pytest.mark.parametrize(
    "command",
    [  # --csv and --data refuse a .wav or .json name by its suffix, before this check
        ["metrics", "{rec}", "--plot", "{out}"],
        ["spectrum", "{rec}", "--plot", "{out}"],
        ["waterfall", "{rec}", "-o", "{out}"],
        ["plot", "{rec}", "-o", "{out}"],
        ["simulate", "--force-from", "{rec}:caliper", "--duration", "0.01", "--plot", "{out}"],
    ],
)
def test_an_output_never_replaces_an_input_or_its_sidecar(rec, command, target, problem):
    before = _snapshot(rec.parent)
    out = rec.parent / target
    args = [a.format(rec=rec, out=out) for a in command]
    _refused(CliRunner().invoke(cli, args), out, problem)
    assert _snapshot(rec.parent) == before


def test_metrics_csv_is_not_the_events_file(rec, tmp_path):
    events = tmp_path / "ev.csv"  # an events file under a CSV name
    detect = CliRunner().invoke(cli, ["detect", str(rec), "--json"])
    events.write_text(detect.stdout)
    result = CliRunner().invoke(cli, ["metrics", "--events", str(events), "--csv", str(events)])
    _refused(result, events, "is an input of this command")
    assert json.loads(events.read_text())["events"]


def test_report_and_batch_never_replace_a_store_or_a_recording(rec, tmp_path):
    store = tmp_path / "camp.h5"
    first = CliRunner().invoke(cli, ["batch", str(rec), "-o", str(store), "-j", "1"])
    assert first.exit_code == 0, first.output
    stored = store.read_bytes()
    over = CliRunner().invoke(cli, ["report", str(store), "-o", str(store)])
    assert over.exit_code == 2 and "an HTML report needs a name ending in .html" in over.output
    assert store.read_bytes() == stored
    # an HDF5 recording (not a campaign store) is never replaced by a batch store
    foreign = tmp_path / "measured.h5"
    with h5py.File(foreign, "w") as fh:
        fh.attrs["sample_rate"] = float(FS)
        fh.create_dataset("caliper", data=np.zeros(100)).attrs["quantity"] = "acceleration"
    kept = foreign.read_bytes()
    result = CliRunner().invoke(cli, ["batch", str(rec), "-o", str(foreign), "-j", "1"])
    _refused(result, foreign, "not a groanmeter-campaign store")
    assert foreign.read_bytes() == kept
    text = tmp_path / "notes.h5"
    text.write_text("my notes")
    _refused(
        CliRunner().invoke(cli, ["batch", str(rec), "-o", str(text)]), text, "not an HDF5 file"
    )
    assert text.read_text() == "my notes"
    # the summary is not an input's sidecar either, and its own store may be rebuilt
    sidecar = rec.with_suffix(".json")
    kept = sidecar.read_bytes()
    result = CliRunner().invoke(
        cli, ["batch", str(rec), "-o", str(store), "--summary", str(sidecar)]
    )
    _refused(result, sidecar, "is the sidecar of the input")
    assert sidecar.read_bytes() == kept
    again = CliRunner().invoke(cli, ["batch", str(rec), "-o", str(store), "-j", "1"])
    assert again.exit_code == 0, again.output


@pytest.mark.parametrize(
    "command",
    [
        ["detect", "{rec}", "--csv", "{out}.csv"],
        ["metrics", "{rec}", "--plot", "{out}.png"],
        ["spectrum", "{rec}", "--plot", "{out}.png"],
        ["waterfall", "{rec}", "--data", "{out}.h5"],
        ["plot", "{rec}", "-o", "{out}.png"],
        ["batch", "{rec}", "--summary", "{out}.csv", "-o", "{tmp}/new.h5"],
        ["report", "{tmp}/camp.h5", "-o", "{out}.html"],
        ["simulate", "--duration", "0.01", "-o", "{out}.h5"],
        ["sweep", "--vary", "mu_k=0.3,0.4", "--duration", "0.01", "--data", "{out}.h5"],
        ["synth", "--duration", "1", "-o", "{tmp}/sub/bad.wav/x.wav"],
    ],
)
def test_an_unwritable_output_is_refused_before_any_computation(
    rec, tmp_path, command, monkeypatch
):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where a folder is expected")
    out = blocker / "out"
    (tmp_path / "camp.h5").touch()  # report's input must exist (click checks it)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "bad.wav").write_text("a file")

    def no_computation(*args, **kwargs):
        raise AssertionError("computed before checking the output path")

    import groanmeter.analysis.events as events
    import groanmeter.sim as sim
    import groanmeter.sim.sweep as sweep
    import groanmeter.synth as synth

    monkeypatch.setattr(events, "detect_events", no_computation)
    monkeypatch.setattr(sim, "simulate", no_computation)
    monkeypatch.setattr(sweep, "run_sweep", no_computation)
    monkeypatch.setattr(synth, "write_synth", no_computation)
    args = [a.format(rec=rec, out=out, tmp=tmp_path) for a in command]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "computed before" not in result.output
    (line,) = result.output.strip().splitlines()
    assert "cannot write" in line and "is not a directory" in line


def test_two_outputs_of_one_command_must_differ(rec, tmp_path):
    out = tmp_path / "same.h5"
    result = CliRunner().invoke(cli, ["waterfall", str(rec), "-o", str(out), "--data", str(out)])
    _refused(result, out, "is given for two outputs")
    wav = tmp_path / "sim.wav"
    side = tmp_path / "sim.json"
    result = CliRunner().invoke(
        cli, ["simulate", "--duration", "0.01", "--wav", str(wav), "--plot", str(side)]
    )
    _refused(result, side, "is given for two outputs")


def test_metrics_that_fails_leaves_no_csv(tmp_path):
    quiet = tmp_path / "quiet.wav"
    write_soundfile(
        quiet, np.zeros((FS, 1)), FS, [Channel("caliper", "acceleration", "g")], "PCM_16"
    )
    csv, png = tmp_path / "m.csv", tmp_path / "m.png"
    result = CliRunner().invoke(cli, ["metrics", str(quiet), "--csv", str(csv), "--plot", str(png)])
    assert result.exit_code == 1 and "no events to rank" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quiet.json", "quiet.wav"]


def test_atomic_outputs_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    a.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_outputs(a, None, b) as (ta, none, tb):
            assert none is None and ta.suffix == ".csv" and tb.suffix == ".png"
            ta.write_text("new")
            raise RuntimeError("the figure failed")
    assert a.read_text() == "old" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
    with atomic_outputs(a, b) as (ta, tb):
        ta.write_text("new")
        tb.write_text("figure")
    assert a.read_text() == "new" and b.read_text() == "figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.png"]


def test_check_output_path_library(tmp_path, rec):
    assert check_output_path(tmp_path / "new" / "deeper" / "x.csv", inputs=[rec]).name == "x.csv"
    assert not (tmp_path / "new").exists()  # checking creates nothing
    with pytest.raises(OutputError, match="is a directory"):
        check_output_path(tmp_path)
    with pytest.raises(OutputError, match="sidecar of the input"):
        check_output_path(tmp_path / "sub" / ".." / "rec.json", inputs=[rec])
    (tmp_path / "link.wav").symlink_to(rec)
    with pytest.raises(OutputError, match="is an input"):
        check_output_path(tmp_path / "link.wav", inputs=[rec])
    assert check_outputs([None, tmp_path / "a.csv"], inputs=[None, "-"]) == [tmp_path / "a.csv"]


@pytest.mark.parametrize(
    "args, what",
    [
        (["simulate", "--duration", "0.01", "-o", "run.png"], "an HDF5 file"),
        (["sweep", "--vary", "gamma=30", "--data", "map.png"], "an HDF5 file"),
        (["waterfall", "{rec}", "--data", "wf.png"], "an HDF5 file"),
        (["detect", "{rec}", "--csv", "events.png"], "a CSV table"),
        (["metrics", "{rec}", "--csv", "rows.h5"], "a CSV table"),
        (["compare", "{rec}", "-o", "report.png"], "an HTML report"),
        (["diagnose", "{rec}", "--report", "report.png"], "an HTML report"),
        (["batch", "{rec}", "-o", "campaign.csv"], "an HDF5 file"),
        (["batch", "{rec}", "-o", "c.h5", "--summary", "summary.txt"], "a summary"),
        (["report", "{rec}", "-o", "report.png"], "an HTML report"),
    ],
)
def test_an_output_named_for_another_format_is_refused_before_any_work(
    tmp_path, monkeypatch, args, what
):
    """simulate -o run.png wrote HDF5 under a .png name, compare -o report.png HTML."""
    from pathlib import Path

    rec = str(Path(__file__).resolve().parents[1] / "data-samples" / "groan-run.wav")
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli, [a.replace("{rec}", rec) for a in args])
    assert result.exit_code == 2, result.output
    assert f"{what} needs a name ending in" in result.output
    assert list(tmp_path.iterdir()) == []
