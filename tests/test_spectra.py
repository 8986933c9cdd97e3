"""Narrowband / band-limited spectra and stick-slip orders (paper section 3)."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.analysis.spectra import (
    PAPER_DF_HZ,
    area_50_250,
    band_area,
    band_mean_square,
    find_orders,
    narrowband,
    parabolic_peak,
    recording_spectrum,
)
from groanmeter.cli.main import cli
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.soundfile_reader import write_soundfile

matplotlib.use("Agg")


def impulse_train(
    fs_hz: float,
    rate_hz: float,
    duration_s: float,
    *,
    resonance_hz: float = 300.0,
    zeta: float = 0.03,
    amplitude: float = 1.0,
    noise: float = 0.01,
    seed: int = 0,
) -> np.ndarray:
    """Stick-slip-like signal: an impulse every 1/rate_hz s, each ringing a decaying resonance."""
    n = int(round(duration_s * fs_hz))
    t = np.arange(n) / fs_hz
    x = np.zeros(n)
    wn = 2 * np.pi * resonance_hz
    wd = wn * np.sqrt(1 - zeta**2)
    ring = int(0.05 * fs_hz)
    for t0 in np.arange(0.0, duration_s, 1.0 / rate_hz):
        i = int(np.ceil(t0 * fs_hz))
        if i >= n:
            break
        tt = t[i : i + ring] - t0
        x[i : i + ring] += amplitude * np.exp(-zeta * wn * tt) * np.sin(wd * tt)
    return x + noise * np.random.default_rng(seed).standard_normal(n)


def test_df_is_the_papers_at_48k_and_at_other_rates():
    s48 = narrowband(np.random.default_rng(0).standard_normal(48000), 48000)
    assert s48.n_fft == 2**18
    assert s48.df_hz == pytest.approx(0.1831, abs=1e-4)
    for fs in (44100, 25600):
        s = narrowband(np.random.default_rng(1).standard_normal(fs), fs)
        assert s.df_hz <= PAPER_DF_HZ + 1e-12
        assert s.df_hz == pytest.approx(PAPER_DF_HZ, rel=0.01)
        assert band_mean_square(s).m_bins == 55


@pytest.mark.parametrize("fs", [48000, 44100])
def test_sine_amplitude_reads_back_within_one_percent(fs):
    t = np.arange(fs) / fs
    for f, a in ((76.0, 0.7), (152.3, 0.05), (1234.5, 2.0)):
        s = narrowband(a * np.sin(2 * np.pi * f * t + 0.3), fs)
        i = int(np.argmax(s.amplitude))
        assert s.freqs_hz[i] == pytest.approx(f, abs=s.df_hz)
        assert s.amplitude[i] == pytest.approx(a, rel=0.01)


def test_density_integral_is_mean_square_and_bands_obey_parseval():
    fs = 48000
    rng = np.random.default_rng(3)
    x = 0.3 * rng.standard_normal(fs) + np.sin(2 * np.pi * 76 * np.arange(fs) / fs)
    s = narrowband(x, fs)
    assert np.sum(s.density) * s.df_hz == pytest.approx(s.mean_square, rel=1e-10)
    # stationary record: the windowed mean square is the record's mean square
    assert s.mean_square == pytest.approx(np.mean(x**2), rel=0.03)
    bands = band_mean_square(s)
    assert bands.m_bins == 55
    assert bands.band_hz == pytest.approx(10.07, abs=0.01)
    assert np.sum(bands.mean_square) == pytest.approx(s.mean_square, rel=1e-10)
    assert np.allclose(bands.psi_ms * bands.band_hz, bands.mean_square)
    assert bands.centre_hz[0] == pytest.approx(bands.band_hz / 2)
    # the 76 Hz line (mean square 0.5) sits in band 8: 70.5-80.6 Hz
    n = int(np.argmax(bands.mean_square))
    assert bands.lower_hz[n] <= 76 < bands.upper_hz[n]
    assert bands.mean_square[n] == pytest.approx(0.5, rel=0.05)
    # other band widths: still Parseval
    for m in (1, 7, 300):
        assert np.sum(band_mean_square(s, m_bins=m).mean_square) == pytest.approx(
            s.mean_square, rel=1e-10
        )


def test_area_50_250_is_the_band_mean_square():
    fs = 48000
    t = np.arange(fs) / fs
    x = 0.4 * np.sin(2 * np.pi * 100 * t) + 0.3 * np.sin(2 * np.pi * 24 * t)
    x += 0.2 * np.sin(2 * np.pi * 600 * t)
    s = narrowband(x, fs)
    assert area_50_250(s) == pytest.approx(0.4**2 / 2, rel=0.01)
    assert band_area(s, (0, 50)) == pytest.approx(0.3**2 / 2, rel=0.01)


@pytest.mark.parametrize("fs", [48000, 44100, 25600])
def test_impulse_train_fundamental_and_orders(fs):
    f0 = 76.3
    s = narrowband(impulse_train(fs, f0, 1.0), fs)
    orders = find_orders(s, n_orders=11)
    assert orders.fundamental_hz == pytest.approx(f0, abs=0.2)
    assert orders.method == "order-1 peak"
    assert len(orders.orders) == 11
    assert orders.n_discernible == 11
    for o in orders.orders:
        assert o.frequency_hz == pytest.approx(o.k * f0, abs=0.2 * o.k + s.df_hz)
    # the 300 Hz ringing makes order 4 (305 Hz) the strongest
    assert max(orders.orders, key=lambda o: o.amplitude).k == 4


def test_a_parabolic_peak_interpolates_only_at_a_local_maximum():
    """The vertex of a sampled parabola is found to the sub-bin; a bin below a neighbour
    (an order slot's edge) is returned as is, with no extrapolation."""
    x = np.arange(9.0)
    log_a = -0.5 * (x - 4.3) ** 2
    offset, value = parabolic_peak(log_a, 4)
    assert offset == pytest.approx(0.3) and value == pytest.approx(0.0, abs=1e-12)
    edge = np.array([0.0, 5.0, 4.99, -30.0, -60.0])
    assert parabolic_peak(edge, 2) == (0.0, pytest.approx(4.99))
    assert parabolic_peak(edge[::-1].copy(), 2) == (0.0, pytest.approx(4.99))


def test_engine_idle_below_50_hz_is_not_the_fundamental():
    fs = 48000
    t = np.arange(fs) / fs
    idle = sum(a * np.sin(2 * np.pi * k * 24.0 * t) for k, a in ((1, 3.0), (2, 1.0), (3, 0.5)))
    x = impulse_train(fs, 76.3, 1.0, amplitude=0.3) + idle
    s = narrowband(x, fs)
    assert find_orders(s).fundamental_hz == pytest.approx(76.3, abs=0.2)
    # even with a search range reaching down to 20 Hz, 24 Hz (few orders) loses
    assert find_orders(s, search_hz=(20, 200)).fundamental_hz == pytest.approx(76.3, abs=0.2)


def test_no_half_or_double_fundamental():
    fs = 48000
    # weak fundamental, strong 2nd order: must still report f0, not 2 f0
    s = narrowband(impulse_train(fs, 60.0, 1.0, resonance_hz=125.0), fs)
    assert find_orders(s, search_hz=(20, 200)).fundamental_hz == pytest.approx(60.0, abs=0.2)
    # a 100 Hz series: 50 Hz is in range but its odd slots are empty
    s = narrowband(impulse_train(fs, 100.0, 1.0), fs)
    assert find_orders(s).fundamental_hz == pytest.approx(100.0, abs=0.2)
    # a 37 Hz model orbit searched from 20 Hz is not reported as 74 Hz
    s = narrowband(impulse_train(fs, 36.76, 1.0, resonance_hz=95.4), fs)
    assert find_orders(s, search_hz=(20, 200)).fundamental_hz == pytest.approx(36.76, abs=0.2)
    # ... nor with the default 50-200 Hz search: 73.5 Hz has discernible odd half-orders
    assert find_orders(s).fundamental_hz == pytest.approx(36.76, abs=0.2)
    assert find_orders(s, subharmonic_min_hz=50).fundamental_hz == pytest.approx(73.52, abs=0.2)


def test_noise_has_no_fundamental():
    s = narrowband(np.random.default_rng(5).standard_normal(48000), 48000)
    orders = find_orders(s)
    assert orders.fundamental_hz is None
    assert orders.orders == []


def test_sound_pressure_levels_in_db():
    fs = 48000
    t = np.arange(fs) / fs
    # 1 Pa rms = 93.98 dB re 20 uPa
    s = narrowband(np.sqrt(2) * np.sin(2 * np.pi * 80 * t), fs, unit="Pa")
    assert s.is_sound_pressure
    from groanmeter.analysis.spectra import level_db

    assert level_db(area_50_250(s)) == pytest.approx(93.98, abs=0.1)


def test_recording_spectrum_reads_only_the_window():
    fs = 48000
    x = np.zeros((10 * fs, 1))
    x[3 * fs : 4 * fs, 0] = np.sin(2 * np.pi * 80 * np.arange(fs) / fs)

    class Counting(ArrayRecording):
        read_spans: list = []

        def _read_raw(self, start, stop):
            self.read_spans.append((start, stop))
            return super()._read_raw(start, stop)

    rec = Counting(x, fs, [Channel("caliper", "acceleration", "g")])
    s = recording_spectrum(rec, "CALIPER", start_s=3.0, end_s=4.0)
    assert rec.read_spans == [(3 * fs, 4 * fs)]
    assert s.amplitude.max() == pytest.approx(1.0, rel=0.01)
    rec.read_spans.clear()
    s = recording_spectrum(rec, 0)
    assert rec.read_spans == [(0, fs)]
    assert s.amplitude.max() < 1e-12


# -- command line --------------------------------------------------------------
@pytest.fixture
def groan_wav(tmp_path):
    fs = 48000
    strut = impulse_train(fs, 76.3, 2.0, amplitude=0.5)
    ear = 0.02 * impulse_train(fs, 76.3, 2.0, seed=2) + 0.05 * np.sin(
        2 * np.pi * 24 * np.arange(2 * fs) / fs
    )
    path = tmp_path / "run.wav"
    write_soundfile(
        path,
        np.column_stack([strut, ear]),
        fs,
        [Channel("strut", "acceleration", "g"), Channel("driver_ear", "sound_pressure", "Pa")],
        subtype="FLOAT",
    )
    return path


def test_cli_spectrum_json(groan_wav, tmp_path):
    plot = tmp_path / "spec.png"
    result = CliRunner().invoke(
        cli, ["spectrum", str(groan_wav), "--json", "--plot", str(plot), "--orders", "6"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["window"]["source"] == "default: first 1 s"
    assert out["window"]["end_s"] == pytest.approx(1.0)
    assert [c["channel"] for c in out["channels"]] == ["strut", "driver_ear"]
    for c in out["channels"]:
        assert c["fundamental_hz"] == pytest.approx(76.3, abs=0.2)
        assert [o["k"] for o in c["orders"]] == [1, 2, 3, 4, 5, 6]
        assert c["df_hz"] == pytest.approx(0.1831, abs=1e-4)
        assert c["bands"]["m_bins"] == 55
        assert c["bands"]["total_mean_square"] == pytest.approx(c["mean_square"], rel=1e-9)
    ear = out["channels"][1]
    assert ear["orders"][0]["level_db"] is not None
    assert ear["area_50_250"]["level_db"] == pytest.approx(
        10 * np.log10(ear["area_50_250"]["mean_square"] / 4e-10), abs=1e-6
    )
    assert out["channels"][0]["orders"][0]["level_db"] is None
    assert plot.stat().st_size > 10_000


def test_cli_spectrum_table_window_and_band_width(groan_wav):
    result = CliRunner().invoke(
        cli,
        [
            "spectrum",
            str(groan_wav),
            "--channel",
            "STRUT",
            "--start",
            "0.5",
            "--end",
            "1.5",
            "--band-width-bins",
            "110",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "0.500-1.500 s (start-end)" in result.output
    assert "fundamental: 76.3" in result.output
    assert "fb = 20.14 Hz (m = 110 bins)" in result.output
    assert "driver_ear" not in result.output


def test_cli_spectrum_bad_options(groan_wav):
    runner = CliRunner()
    r = runner.invoke(cli, ["spectrum", str(groan_wav), "--event", "1", "--start", "0"])
    assert r.exit_code == 2
    r = runner.invoke(cli, ["spectrum", str(groan_wav), "--start", "1", "--end", "0.5"])
    assert r.exit_code == 2
    r = runner.invoke(cli, ["spectrum", str(groan_wav), "--search", "0-200"])
    assert r.exit_code == 2
    r = runner.invoke(cli, ["spectrum", str(groan_wav), "--start", "5"])
    assert r.exit_code == 1
    assert "outside the record" in r.output


def test_cli_spectrum_on_simulated_hdf5_at_other_rate(tmp_path):
    fs = 2**15  # the simulator's output rate, 32768 Hz
    caliper = impulse_train(fs, 36.76, 1.5, resonance_hz=95.4, amplitude=2.0)
    rotor = impulse_train(fs, 36.76, 1.5, resonance_hz=95.4, amplitude=0.5, seed=1)
    path = tmp_path / "sim.h5"
    write_hdf5_recording(
        path,
        np.column_stack([caliper, rotor]),
        fs,
        [Channel("caliper", "acceleration", "g"), Channel("rotor", "acceleration", "g")],
    )
    result = CliRunner().invoke(
        cli, ["spectrum", str(path), "--json", "--search", "20-200", "--channel", "caliper"]
    )
    assert result.exit_code == 0, result.output
    c = json.loads(result.output)["channels"][0]
    assert c["unit"] == "g"
    assert c["fundamental_hz"] == pytest.approx(36.76, abs=0.2)
    assert c["df_hz"] == pytest.approx(PAPER_DF_HZ, rel=0.01)


def test_cli_event_window(tmp_path):
    fs = 48000
    x = 0.005 * np.random.default_rng(9).standard_normal(4 * fs)
    x[int(1.5 * fs) : int(2.5 * fs)] += impulse_train(fs, 76.3, 1.0, noise=0.0)
    path = tmp_path / "event.wav"
    write_soundfile(path, x[:, None], fs, [Channel("caliper", "acceleration", "g")], "FLOAT")
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--event", "1", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["window"]["channel"] == "caliper"
    assert out["window"]["start_s"] == pytest.approx(1.5, abs=0.01)
    assert out["window"]["end_s"] == pytest.approx(2.5, abs=0.02)
    assert out["channels"][0]["record_s"] == pytest.approx(1.0, abs=0.03)
    assert out["channels"][0]["fundamental_hz"] == pytest.approx(76.3, abs=0.2)
    result = CliRunner().invoke(cli, ["waterfall", str(path), "--event", "1", "--json"])
    assert result.exit_code == 0, result.output
    wf = json.loads(result.output)
    assert wf["channel"] == "caliper"
    assert 1.5 < wf["track"][0]["time_s"] < wf["track"][-1]["time_s"] < 2.5
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--event", "5"])
    assert result.exit_code == 1
    assert f"{path}: no event 5; events are 1" in result.output
