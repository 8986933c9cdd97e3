"""The time-history figure, its min/max envelope and the plot command."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.analysis.events import Event
from groanmeter.analysis.timehistory import minmax_envelope, time_history
from groanmeter.cli.main import cli
from groanmeter.errors import GroanmeterError
from groanmeter.io import ArrayRecording, Channel
from groanmeter.plots.ranking import plot_ranking
from groanmeter.plots.timehistory import plot_time_history

matplotlib.use("Agg")

FS = 48000
PNG = b"\x89PNG\r\n\x1a\n"
GROAN_RUN = Path(__file__).resolve().parent.parent / "data-samples" / "groan-run.wav"


def test_envelope_matches_direct_min_max():
    rng = np.random.default_rng(2)
    x = rng.standard_normal((100_003, 2))
    rec = ArrayRecording(x, FS, ["a", "b"])
    t, lo, hi = minmax_envelope(rec, ["a", "b"], 1000, 90_000, 500, block_samples=7000)
    per_bin = int(np.ceil(89_000 / 500))
    assert len(t) <= 500 and lo.shape == hi.shape == (len(t), 2)
    for k in (0, 17, len(t) - 1):
        seg = x[1000 + k * per_bin : min(1000 + (k + 1) * per_bin, 90_000)]
        assert np.allclose(lo[k], seg.min(axis=0)) and np.allclose(hi[k], seg.max(axis=0))
    # a single spike survives the reduction
    x[50_000, 0] = 40.0
    _, _, hi = minmax_envelope(rec, ["a"], 0, rec.n_samples, 300)
    assert hi.max() == 40.0


def test_plot_time_history_draws_events(tmp_path):
    x = np.zeros((5 * FS, 2))
    x[FS : 2 * FS, 0] = np.sin(2 * np.pi * 76 * np.arange(FS) / FS)
    rec = ArrayRecording(
        x, FS, [Channel("caliper", "acceleration", "g"), Channel("mic", "sound_pressure", "Pa")]
    )
    events = [
        Event(1, "caliper", 1.0, 2.0, 76, "groan", (), 76.0, 1.0),
        Event(2, "mic", 4.0, 4.1, 1, "creak", (), None, 0.1),
        Event(3, "caliper", 6.0, 6.5, 1, "creak", (), None, 0.1),  # outside the range
    ]
    out = tmp_path / "th.png"
    info = plot_time_history(out, time_history(rec, end_s=5.0), events=events)
    assert out.read_bytes()[:8] == PNG
    assert info["envelope"] and info["columns"] <= 1600
    assert info["events"] == [1, 2]
    zoom = time_history(rec, start_s=1.0, end_s=1.01, band_hz=(50, 250))
    info = plot_time_history(tmp_path / "zoom.png", zoom)
    assert not info["envelope"] and info["samples"] == 480


def test_plot_ranking_writes_file(tmp_path):
    rows = [
        {"event": i, "kind": k, "channel": "strut", "unit": "g", "sqrt_Q4": v}
        for i, k, v in ((1, "creak", 0.1), (2, "groan", 0.5))
    ]
    out = tmp_path / "rank.png"
    plot_ranking(out, rows, title="t")
    assert out.read_bytes()[:8] == PNG
    with pytest.raises(GroanmeterError, match="none.png: no event metrics"):
        plot_ranking(tmp_path / "none.png", [])
    assert not (tmp_path / "none.png").exists()


def test_cli_plot_sample(tmp_path):
    out = tmp_path / "run.png"
    result = CliRunner().invoke(cli, ["plot", str(GROAN_RUN), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["envelope"] is True and info["samples"] == 10 * FS
    assert info["events"] == [1, 2, 3, 4, 5]  # one id per event, shaded on strut and caliper
    assert out.read_bytes()[:8] == PNG


def test_cli_plot_with_events_file_and_window(tmp_path):
    runner = CliRunner()
    events = tmp_path / "ev.json"
    events.write_text(runner.invoke(cli, ["detect", str(GROAN_RUN), "--json"]).output)
    out = tmp_path / "zoom.svg"
    result = runner.invoke(
        cli,
        ["plot", str(GROAN_RUN), "-o", str(out), "--events", str(events)]
        + ["--start", "4.9", "--end", "5.2", "--channel", "caliper", "--json"],
    )
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["events"] == [4]
    assert out.read_text().lstrip().startswith("<?xml")


def test_cli_plot_bad_input(tmp_path):
    runner = CliRunner()
    out = tmp_path / "bad.png"
    result = runner.invoke(cli, ["plot", str(GROAN_RUN), "-o", str(out), "--channel", "nope"])
    assert result.exit_code == 1 and "unknown channel 'nope'" in result.output
    assert len(result.output.strip().splitlines()) == 1
    result = runner.invoke(cli, ["plot", str(GROAN_RUN), "-o", str(out), "--start", "50"])
    assert result.exit_code == 1 and "past the end" in result.output
    result = runner.invoke(
        cli, ["plot", str(GROAN_RUN), "-o", str(out), "--start", "2", "--end", "1"]
    )
    assert result.exit_code == 2
    result = runner.invoke(cli, ["plot", str(GROAN_RUN), "-o", str(out), "--band", "x"])
    assert result.exit_code == 2
    assert not out.exists()
    assert not list(tmp_path.iterdir())
