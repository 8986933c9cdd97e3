"""The one matplotlib set-up of every figure: formats by suffix, atomic writes, decimation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.errors import GroanmeterError
from groanmeter.plots.figure import (
    FIGURE_SUFFIXES,
    check_figure_path,
    decimate_minmax,
    figure_png,
    new_figure,
    pixel_columns,
    plot_line,
    save_figure,
)

PNG = b"\x89PNG\r\n\x1a\n"
SAMPLES = Path(__file__).resolve().parents[1] / "data-samples"


@pytest.mark.parametrize("name", ["x.xyz", "noext"])
def test_a_path_without_a_figure_suffix_is_one_line_naming_it(tmp_path, name):
    path = tmp_path / name
    fig = new_figure((3, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    with pytest.raises(GroanmeterError) as info:
        save_figure(fig, path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert ".png" in message and ".svg" in message
    assert list(tmp_path.iterdir()) == []  # nothing written, no .part


def test_the_suffix_picks_the_format_case_insensitively(tmp_path):
    fig = new_figure((3, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    assert save_figure(fig, tmp_path / "a.PNG").read_bytes()[:8] == PNG
    assert save_figure(fig, tmp_path / "a.svg").read_text().lstrip().startswith("<?xml")
    assert save_figure(fig, tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"
    assert figure_png(fig)[:8] == PNG
    assert check_figure_path("b.Pdf").name == "b.Pdf" and ".webp" in FIGURE_SUFFIXES
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.PNG", "a.pdf", "a.svg"]


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "--case", "I", "--duration", "0.02", "--plot"],
        ["sweep", "--case", "II", "--duration", "0.2", "--vary", "gamma=100,200", "-o"],
        # these two named their temporary part file, after the analysis
        ["waterfall", str(SAMPLES / "groan-run.wav"), "--event", "2", "-o"],
        ["metrics", str(SAMPLES / "groan-run.wav"), "--plot"],
        # these two refused it only after the analysis (one callback checks all six now)
        ["spectrum", str(SAMPLES / "groan-run.wav"), "--event", "2", "--plot"],
        ["plot", str(SAMPLES / "groan-run.wav"), "-o"],
    ],
)
@pytest.mark.parametrize("name", ["x.xyz", "noext"])
def test_cli_refuses_a_bad_figure_suffix_before_running(tmp_path, args, name, monkeypatch):
    """One line naming the path, exit 1, nothing written, and no analysis or run first."""

    def no_reading(*_args, **_kwargs):
        raise AssertionError("the recording was opened before the figure name was checked")

    for module in ("groanmeter.io", "groanmeter.cli.plot", "groanmeter.cli.metrics"):
        monkeypatch.setattr(f"{module}.open_recording", no_reading)
    out = tmp_path / name
    result = CliRunner().invoke(cli, [*args, str(out)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"Error: {out}: ")
    assert "Traceback" not in result.output and not out.exists()


def test_decimation_keeps_every_peak_and_dip_in_order():
    rng = np.random.default_rng(3)
    x = np.arange(262_144) * 0.01
    y = rng.normal(size=x.size)
    y[100_003], y[200_001] = 50.0, -40.0
    xs, ys = decimate_minmax(x, y, 1000)
    assert xs.size <= 2000 and xs.size == ys.size
    assert ys.max() == 50.0 and ys.min() == -40.0
    assert np.all(np.diff(xs) >= 0)  # still a line from left to right
    per = int(np.ceil(x.size / 1000))
    n_bins = int(np.ceil(x.size / per))
    assert xs.size == 2 * n_bins
    for k in (0, 381, n_bins - 1):  # each column's extremes are the original ones
        run = y[k * per : (k + 1) * per]
        assert set(ys[2 * k : 2 * k + 2]) == {run.min(), run.max()}
    short_x, short_y = decimate_minmax(x[:50], y[:50], 1000)
    assert np.array_equal(short_x, x[:50]) and np.array_equal(short_y, y[:50])


def test_plot_line_draws_at_the_axes_pixel_width():
    fig = new_figure((8, 2), dpi=100)
    ax = fig.add_subplot()
    width = pixel_columns(ax)
    assert 500 < width < 800  # 8 in at 100 dpi, minus the default margins
    (line,) = plot_line(ax, np.arange(100_000), np.sin(np.arange(100_000) / 50.0))
    assert len(line.get_xdata()) <= 2 * width
