"""Narrowband and band-limited spectra and stick-slip orders (paper section 3).

The paper analyses a record of T = 1 s with a Hann window, zero-padded to
2^18 points at 48 kHz, i.e. a frequency spacing df = 48000 / 2^18 = 0.183 Hz
(its Figs. 11-12), and averages m = 55 bins (fb = m df = 10.07 Hz) into the
band-limited mean square

    psi_ms(n) = (1 / fb) * integral over [(n-1) fb, n fb] of psi^2(f) df

shown at the band centres (n - 1/2) fb (its Figs. 13-14). Groan shows as a
stick-slip fundamental near 76 Hz with orders 152, 226, 303, 378, 454 Hz,
discernible to the 11th order; engine idle dominates below 50 Hz. The paper
proposes the area under the spectrum over 50-250 Hz as a frequency-domain
metric.

Scaling (all one-sided, in the channel's physical unit ``u``):

- ``density`` psi^2(f) in u^2/Hz: ``2 |X_k|^2 / (fs * sum(w^2))`` (DC and
  Nyquist not doubled), window-power corrected, so that its sum times df is
  exactly the window-weighted mean square ``sum(w^2 x^2) / sum(w^2)``; for a
  stationary record that is the record's mean square (1/T) integral x^2 dt.
- ``amplitude`` in u (peak): ``2 |X_k| / sum(w)``, window-gain corrected, so a
  sine of amplitude A reads A at its peak.
- Sound pressure (unit Pa) also in dB re 20 uPa: a line's level uses its RMS
  value A / sqrt(2); a band uses its mean square.

At other sample rates the same df is kept: ``n_fft`` is the next fast FFT
length >= fs / df (scipy.fft.next_fast_len), so df is at most 0.183 Hz and
within 1 % of it (0.1815 Hz at 44.1 kHz). A record longer than 1 / df is not
truncated: ``n_fft`` grows to the next fast length >= the record length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import fft as sp_fft
from scipy import ndimage, signal

from groanmeter.errors import GroanmeterError, ParameterError, RecordingError
from groanmeter.io.recording import Recording

if TYPE_CHECKING:
    from groanmeter.analysis.events import Detection

#: The paper's frequency spacing, Hz: 48 kHz zero-padded to 2^18 points.
PAPER_DF_HZ = 48000.0 / 2**18
#: Target band width m * df of the band-limited mean square, Hz (paper: m df ~ 10 Hz).
PAPER_BAND_HZ = 10.0
#: Default analysis record length when no event or window is given, s (paper T = 1 s).
DEFAULT_RECORD_S = 1.0
#: Reference sound pressure for dB, Pa.
P_REF_PA = 20e-6
#: Lowest stick-slip fundamental searched in measured data, Hz (engine idle lies below).
DEFAULT_SEARCH_HZ = (50.0, 200.0)
#: An order counts as discernible when its peak is this far above the local floor, dB.
DISCERNIBLE_DB = 10.0
#: The running-median floor of :func:`stick_slip_orders` spans at least this many
#: resolutions (20 Hz at T = 1 s; 60 Hz on the waterfall's 0.2 s frames).
FLOOR_RESOLUTIONS = 8.0


def fft_length(fs_hz: float, resolution_hz: float | None = None, n_samples: int = 0) -> int:
    """FFT length giving a spacing of at most ``resolution_hz`` at ``fs_hz``.

    Parameters
    ----------
    fs_hz : float
        Sample rate, Hz.
    resolution_hz : float, optional
        Wanted frequency spacing df, Hz; default :data:`PAPER_DF_HZ` (0.183 Hz).
    n_samples : int
        Record length; the FFT is never shorter than the record.

    Returns
    -------
    int
        The next fast FFT length >= max(fs / df, n_samples); exactly 2^18 at
        48 kHz with the default df.
    """
    df = PAPER_DF_HZ if resolution_hz is None else float(resolution_hz)
    if not df > 0:
        raise ParameterError(f"{resolution_hz=} must be > 0 Hz")
    needed = max(math.ceil(fs_hz / df - 1e-9), int(n_samples), 1)
    return int(sp_fft.next_fast_len(needed, real=True))


def hann_resolution_hz(fs_hz: float, n_samples: int) -> float:
    """Equivalent noise bandwidth of an N-point symmetric Hann window, Hz.

    N sum(w^2) / (sum w)^2 = 1.5 N / (N - 1) bins of fs / N: 1.5 fs / (N - 1),
    about 1.5 / T for a record of T s. Lines closer than this are not resolved.
    """
    return 1.5 * fs_hz / max(int(n_samples) - 1, 1)


@dataclass(frozen=True)
class Spectrum:
    """A one-sided Hann-windowed narrowband spectrum of one record.

    Attributes
    ----------
    freqs_hz : (n_fft // 2 + 1,) array
        Bin frequencies k * df, Hz.
    density : array
        psi^2(f), unit^2/Hz; ``density.sum() * df_hz == mean_square``.
    amplitude : array
        Peak amplitude per bin, unit (a sine of amplitude A reads A).
    fs_hz : float
        Sample rate, Hz.
    n_fft : int
        FFT length after zero-padding.
    n_samples : int
        Samples in the record (T = n_samples / fs_hz).
    mean_square : float
        Window-weighted mean square sum(w^2 x^2) / sum(w^2), unit^2: the
        integral of ``density``.
    record_mean_square : float
        Plain mean square (1/T) integral x^2 dt of the record, unit^2.
    unit, quantity, channel : str
        What the channel holds (for labels and dB).
    start_s : float
        Time of the record's first sample in the recording, s.
    """

    freqs_hz: np.ndarray
    density: np.ndarray
    amplitude: np.ndarray
    fs_hz: float
    n_fft: int
    n_samples: int
    mean_square: float
    record_mean_square: float
    unit: str = ""
    quantity: str = "other"
    channel: str = ""
    start_s: float = 0.0

    @property
    def df_hz(self) -> float:
        """Frequency spacing fs / n_fft, Hz."""
        return self.fs_hz / self.n_fft

    @property
    def record_s(self) -> float:
        """Record length T, s."""
        return self.n_samples / self.fs_hz

    @property
    def resolution_hz(self) -> float:
        """Frequency resolution, Hz: the Hann window's noise bandwidth 1.5 fs / (N - 1).

        About 1.5 / T, whatever the zero-padding: ``df_hz`` is only the
        spacing of the interpolated bins (0.183 Hz on a 0.1 s record, whose
        resolution is 15 Hz).
        """
        return hann_resolution_hz(self.fs_hz, self.n_samples)

    @property
    def is_sound_pressure(self) -> bool:
        """True when levels in dB re 20 uPa apply (unit Pa)."""
        return self.unit == "Pa"


def narrowband(
    x: np.ndarray,
    fs_hz: float,
    *,
    resolution_hz: float | None = None,
    unit: str = "",
    quantity: str = "other",
    channel: str = "",
    start_s: float = 0.0,
) -> Spectrum:
    """Hann-windowed, zero-padded one-sided spectrum (paper section 3, Figs. 11-12).

    Parameters
    ----------
    x : (N,) array
        The record in physical units (g, Pa...), N >= 2.
    fs_hz : float
        Sample rate, Hz.
    resolution_hz : float, optional
        Frequency spacing df, Hz; default 48000 / 2^18 = 0.183 Hz. The FFT
        length is :func:`fft_length`.
    unit, quantity, channel : str
        Carried into the result for labels and dB.
    start_s : float
        Time of ``x[0]`` in the recording, s.

    Returns
    -------
    Spectrum
        ``density`` in unit^2/Hz and ``amplitude`` in unit (peak), scaled as
        the module docstring states.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise GroanmeterError(f"a spectrum needs a 1-D record of >= 2 samples, got {x.shape}")
    if not fs_hz > 0:
        raise GroanmeterError(f"sample rate {fs_hz!r} Hz must be > 0")
    n_fft = fft_length(fs_hz, resolution_hz, x.size)
    window = signal.get_window("hann", x.size, fftbins=False)
    magnitude = np.abs(sp_fft.rfft(x * window, n=n_fft))
    power = magnitude**2
    one_sided = np.full(power.size, 2.0)
    one_sided[0] = 1.0
    if n_fft % 2 == 0:
        one_sided[-1] = 1.0
    w2 = float(np.sum(window**2))
    density = one_sided * power / (fs_hz * w2)
    amplitude = one_sided * magnitude / float(np.sum(window))
    return Spectrum(
        freqs_hz=np.arange(power.size) * (fs_hz / n_fft),
        density=density,
        amplitude=amplitude,
        fs_hz=float(fs_hz),
        n_fft=n_fft,
        n_samples=int(x.size),
        mean_square=float(np.sum((window * x) ** 2) / w2),
        record_mean_square=float(np.mean(x**2)),
        unit=unit,
        quantity=quantity,
        channel=channel,
        start_s=float(start_s),
    )


def recording_spectrum(
    recording: Recording,
    channel: str | int,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    resolution_hz: float | None = None,
) -> Spectrum:
    """Narrowband spectrum of one channel over ``[start_s, end_s)``, reading only that slice.

    Defaults: ``start_s`` = 0 and ``end_s`` = ``start_s`` + 1 s (the paper's
    T = 1 s), clipped to the record, so a long file is never read whole.
    """
    start_s, end_s = analysis_window(recording, start_s, end_s)
    return read_spectrum(recording, channel, start_s, end_s, resolution_hz)[1]


def read_spectrum(
    recording: Recording,
    channel: str | int,
    start_s: float,
    end_s: float,
    resolution_hz: float | None = None,
) -> tuple[np.ndarray, Spectrum]:
    """The samples of one channel over ``[start_s, end_s)`` and their narrowband spectrum.

    The samples feed :func:`stick_slip_orders` (its envelope spectrum).
    """
    ch = recording.channel(channel)
    first = recording.seconds_to_index(start_s)
    last = recording.seconds_to_index(end_s)
    if last - first < 2:
        raise GroanmeterError(
            f"{recording.label}: window {start_s:g}-{end_s:g} s holds fewer than 2 samples"
        )
    x = recording.read(channel, first, last)
    spec = narrowband(
        x,
        recording.sample_rate_hz,
        resolution_hz=resolution_hz,
        unit=ch.unit,
        quantity=ch.quantity,
        channel=ch.name,
        start_s=first / recording.sample_rate_hz,
    )
    return x, spec


def analysis_window(
    recording: Recording,
    start_s: float | None = None,
    end_s: float | None = None,
    default_s: float = DEFAULT_RECORD_S,
) -> tuple[float, float]:
    """The window [start, end) in s: given bounds, else ``default_s`` from the start.

    Raises
    ------
    GroanmeterError
        The window is empty or outside the record.
    """
    start = 0.0 if start_s is None else float(start_s)
    end = start + default_s if end_s is None else float(end_s)
    end = min(end, recording.duration_s)
    if start < 0 or not end > start:
        raise GroanmeterError(
            f"{recording.label}: window {start:g}-{end:g} s is empty or outside the record "
            f"(0-{recording.duration_s:g} s)"
        )
    return start, end


@dataclass(frozen=True)
class Window:
    """An analysis window in a recording: [start_s, end_s) and how it was chosen.

    For an event, ``channel`` is the channel(s) it was detected on (``+``
    joined), ``lead_channel`` the one whose impulses it carries
    (:attr:`groanmeter.analysis.events.Event.lead`) and ``rate_hz`` its
    impulse rate (groans); all None otherwise.
    """

    start_s: float
    end_s: float
    source: str
    channel: str | None = None
    lead_channel: str | None = None
    rate_hz: float | None = None

    def to_dict(self) -> dict:
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "source": self.source,
            "channel": self.channel,
            "lead_channel": self.lead_channel,
            "rate_hz": self.rate_hz,
        }


def select_window(
    recording: Recording,
    *,
    event: int | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    default_s: float | None = DEFAULT_RECORD_S,
    detection: Detection | None = None,
) -> Window:
    """The window a command analyses: an event, explicit bounds, or a default span.

    Parameters
    ----------
    recording : Recording
    event : int, optional
        Id of an event in ``detection``, or when that is None of one found by
        :func:`groanmeter.analysis.events.detect_events` with its default
        settings; its [start_s, end_s] is the window.
    start_s, end_s : float, optional
        Explicit bounds, s; a missing end is ``start_s + default_s`` (or the
        record's end when ``default_s`` is None).
    default_s : float or None
        Span from the start when no end is given, s; None means to the end
        of the record. Default 1 s (the paper's T).
    detection : Detection, optional
        Events to pick ``event`` from (e.g. ``detect --json`` read back), so
        that ids are those of a detection with custom settings.

    Raises
    ------
    GroanmeterError
        The event does not exist (the message lists the ids) or the window
        is empty.
    """
    if event is not None:
        from groanmeter.analysis.events import detect_events

        try:
            ev = (detection if detection is not None else detect_events(recording)).event(event)
        except RecordingError:
            raise
        except GroanmeterError as exc:
            raise GroanmeterError(f"{recording.label}: {exc}") from None
        return Window(
            float(ev.start_s),
            float(ev.end_s),
            f"event {ev.id} ({ev.channel})",
            ev.channel,
            ev.lead.channel,
            ev.impulse_rate_hz,
        )
    span = recording.duration_s if default_s is None else default_s
    start, end = analysis_window(recording, start_s, end_s, span)
    if start_s is None and end_s is None:
        source = (
            "whole record"
            if end >= recording.duration_s and start == 0
            else (f"default: first {end - start:g} s")
        )
    else:
        source = "start-end"
    return Window(start, end, source)


# -- band-limited mean square ---------------------------------------------------
@dataclass(frozen=True)
class BandSpectrum:
    """Band-limited mean square of a spectrum (paper section 3, Figs. 13-14).

    Band n (1-based) holds bins (n-1) m ... n m - 1, nominally the frequencies
    [(n-1) fb, n fb) with fb = m df; the last band may be partial (up to Nyquist).

    Attributes
    ----------
    lower_hz, upper_hz, centre_hz : arrays
        Band edges (n-1) fb, n fb and centre (n - 1/2) fb, Hz.
    psi_ms : array
        The paper's psi_ms(n) = (1/fb) * integral of psi^2 over the band,
        unit^2/Hz (the band's mean density).
    mean_square : array
        The band's mean-square contribution, integral of psi^2 over the band,
        unit^2; the bands sum to :attr:`Spectrum.mean_square` (Parseval).
    m_bins : int
        Bins per band.
    band_hz : float
        fb = m df, Hz.
    """

    lower_hz: np.ndarray
    upper_hz: np.ndarray
    centre_hz: np.ndarray
    psi_ms: np.ndarray
    mean_square: np.ndarray
    m_bins: int
    band_hz: float


def band_mean_square(
    spectrum: Spectrum, *, m_bins: int | None = None, band_hz: float | None = None
) -> BandSpectrum:
    """Band-limited mean square psi_ms(n) (paper section 3, after Fig. 12).

    Parameters
    ----------
    spectrum : Spectrum
    m_bins : int, optional
        Bins per band m. Default: round(``band_hz`` / df), i.e. 55 bins at the
        paper's df = 0.183 Hz (fb = 10.07 Hz).
    band_hz : float, optional
        Target band width m df in Hz when ``m_bins`` is not given; default 10 Hz.

    Returns
    -------
    BandSpectrum
    """
    df = spectrum.df_hz
    if m_bins is None:
        target = PAPER_BAND_HZ if band_hz is None else float(band_hz)
        if not target > 0:
            raise ParameterError(f"{band_hz=} must be > 0 Hz")
        m_bins = max(1, round(target / df))
    m_bins = int(m_bins)
    if m_bins < 1:
        raise ParameterError(f"{m_bins=} must be >= 1")
    contrib = spectrum.density * df
    n_bands = math.ceil(contrib.size / m_bins)
    padded = np.zeros(n_bands * m_bins)
    padded[: contrib.size] = contrib
    mean_square = padded.reshape(n_bands, m_bins).sum(axis=1)
    fb = m_bins * df
    n = np.arange(1, n_bands + 1)
    return BandSpectrum(
        lower_hz=(n - 1) * fb,
        upper_hz=n * fb,
        centre_hz=(n - 0.5) * fb,
        psi_ms=mean_square / fb,
        mean_square=mean_square,
        m_bins=m_bins,
        band_hz=fb,
    )


def band_area(spectrum: Spectrum, band_hz: tuple[float, float]) -> float:
    """Integral of psi^2(f) over bins with lo <= f < hi: the band's mean square, unit^2."""
    lo, hi = band_hz
    if not 0 <= lo < hi:
        raise ParameterError(f"{band_hz=} needs 0 <= lo < hi")
    inside = (spectrum.freqs_hz >= lo) & (spectrum.freqs_hz < hi)
    return float(np.sum(spectrum.density[inside]) * spectrum.df_hz)


def area_50_250(spectrum: Spectrum) -> float:
    """The paper's proposed frequency-domain metric: area under psi^2(f) over 50-250 Hz.

    The spectrum integrated is the density psi^2 (unit^2/Hz), so the area is
    the mean square of the 50-250 Hz content, unit^2 (g^2 or Pa^2); its square
    root is the band's RMS.
    """
    return band_area(spectrum, (50.0, 250.0))


def level_db(mean_square_pa2: float | np.ndarray) -> float | np.ndarray:
    """Sound pressure level of a mean square, dB re (20 uPa)^2."""
    ms = np.asarray(mean_square_pa2, dtype=float)
    with np.errstate(divide="ignore"):
        out = 10.0 * np.log10(ms / P_REF_PA**2)
    return float(out) if out.ndim == 0 else out


# -- stick-slip orders ------------------------------------------------------------
@dataclass(frozen=True)
class Order:
    """One order k of the stick-slip fundamental.

    Attributes
    ----------
    k : int
    nominal_hz : float
        k * f0, Hz.
    frequency_hz : float
        Interpolated peak frequency within the search slot around k f0, Hz.
    amplitude : float
        Peak amplitude, unit (interpolated).
    prominence_db : float
        Peak height above the local median floor, dB.
    discernible : bool
        ``prominence_db`` >= :data:`DISCERNIBLE_DB`.
    level_db : float or None
        RMS level dB re 20 uPa for sound pressure, else None.
    """

    k: int
    nominal_hz: float
    frequency_hz: float
    amplitude: float
    prominence_db: float
    discernible: bool
    level_db: float | None = None

    def to_dict(self) -> dict:
        return {
            "k": self.k,
            "nominal_hz": self.nominal_hz,
            "frequency_hz": self.frequency_hz,
            "amplitude": self.amplitude,
            "prominence_db": self.prominence_db,
            "discernible": self.discernible,
            "level_db": self.level_db,
        }


@dataclass(frozen=True)
class Orders:
    """The stick-slip fundamental and its orders found in a spectrum.

    Attributes
    ----------
    fundamental_hz : float or None
        f0, Hz; None when no harmonic series stands out of the floor.
    orders : list of Order
        Orders 1..N (empty when ``fundamental_hz`` is None).
    search_hz : (lo, hi)
        Range searched for f0, Hz.
    method : str
        How f0 was refined: ``"order-1 peak"`` (parabolic interpolation of
        the fundamental's peak) or ``"harmonic fit"`` (least squares over the
        discernible orders when order 1 itself is not discernible).
    unit : str
    """

    fundamental_hz: float | None
    orders: list[Order] = field(default_factory=list)
    search_hz: tuple[float, float] = DEFAULT_SEARCH_HZ
    method: str = ""
    unit: str = ""

    @property
    def n_discernible(self) -> int:
        """How many orders stand out of the floor by >= DISCERNIBLE_DB (10 dB)."""
        return sum(o.discernible for o in self.orders)

    def to_dict(self) -> dict:
        return {
            "fundamental_hz": self.fundamental_hz,
            "search_hz": list(self.search_hz),
            "method": self.method,
            "unit": self.unit,
            "n_discernible": self.n_discernible,
            "orders": [o.to_dict() for o in self.orders],
        }


def _slot_half_width_hz(nominal_hz: float, df: float, f0: float) -> float:
    """Half-width of the search slot around an order, Hz: 1 % of k f0, 2-bin floor."""
    return min(max(2.0 * df, 0.01 * nominal_hz), 0.25 * f0)


def parabolic_peak(log_a: np.ndarray, i: int) -> tuple[float, float]:
    """Vertex (offset in bins, log value) of the parabola through bins i-1, i, i+1.

    Bin i itself (offset 0) when it is no local maximum (e.g. the largest bin of an
    order's slot on the slot's edge): the vertex then lies more than half a bin away,
    outside the three points, and extrapolating to it can overflow.
    """
    if i <= 0 or i >= log_a.size - 1:
        return 0.0, float(log_a[i])
    a, b, c = log_a[i - 1], log_a[i], log_a[i + 1]
    denom = a - 2.0 * b + c
    if denom >= 0 or b < a or b < c:
        return 0.0, float(b)
    offset = 0.5 * (a - c) / denom
    return float(offset), float(b - 0.25 * (a - c) * offset)


def find_orders(
    spectrum: Spectrum,
    *,
    search_hz: tuple[float, float] = DEFAULT_SEARCH_HZ,
    n_orders: int = 11,
    n_score: int = 6,
    floor_hz: float = 20.0,
    subharmonic_min_hz: float = 20.0,
    fundamental_hz: float | None = None,
) -> Orders:
    """The stick-slip fundamental f0 and the amplitudes of its orders 1..N.

    Method: the amplitude spectrum is divided by its running median over
    ``floor_hz`` (the local floor), giving a prominence P(f). Each candidate
    f0 on the df grid in ``search_hz`` scores the harmonic product
    sum_{k=1}^{n_score} log max P over a slot of +-1 % around k f0 (a fixed
    number of orders, so 2 f0 scores lower for lacking the odd orders, and
    f0/2 lower for its empty odd slots). The best candidate then passes an
    explicit subharmonic check (if at least two of the odd half-order slots
    f0/2, 3 f0/2, 5 f0/2 hold discernible peaks, f0/2 is the fundamental,
    even below the search range down to ``subharmonic_min_hz``: a series
    with all those peaks is one repetition rate, not engine idle) and an
    octave check (if only even orders are discernible and 2 f0 is in range,
    2 f0 is). f0 is refined by parabolic interpolation of the log amplitude
    at the order-1 peak.

    Parameters
    ----------
    spectrum : Spectrum
    search_hz : (lo, hi)
        Range scored for f0, Hz. Default 50-200 Hz: engine idle dominates
        measured data below 50 Hz. A lower fundamental (the paper's model
        orbit at ~37 Hz) is still found by the subharmonic check when its
        odd orders are discernible; ``(20, 200)`` scores it directly.
    n_orders : int
        Orders reported (paper: discernible to the 11th).
    n_score : int
        Orders in the harmonic-product score (paper: the first six orders).
    floor_hz : float
        Width of the running-median floor, Hz.
    subharmonic_min_hz : float
        Lowest f0 the subharmonic check may descend to, Hz.
    fundamental_hz : float, optional
        A known f0 (Hz), e.g. the impulse train's rate
        (:func:`stick_slip_orders`): no search, the orders are measured at
        k f0 and ``method`` is ``"given"``.

    Returns
    -------
    Orders
        ``fundamental_hz`` is None when the best candidate's median order
        prominence is below 10 dB (no harmonic series).
    """
    lo, hi = float(search_hz[0]), float(search_hz[1])
    if not 0 < lo < hi:
        raise ParameterError(f"{search_hz=} needs 0 < lo < hi")
    if n_orders < 1 or n_score < 1:
        raise ParameterError(f"{n_orders=} and {n_score=} must be >= 1")
    df, unit = spectrum.df_hz, spectrum.unit
    f_top = max(n_orders, n_score) * hi * 1.05 + floor_hz
    searched = spectrum.amplitude[: min(spectrum.amplitude.size, int(f_top / df) + 2)]
    tiny = max(float(np.max(searched)), 1e-300) * 1e-12  # log floor of the searched bins
    if fundamental_hz is not None:
        if not fundamental_hz > 0:
            raise ParameterError(f"{fundamental_hz=} must be > 0 Hz")
        f0 = float(fundamental_hz)
        slots = _OrderSlots.of(spectrum, n_orders * f0 * 1.05 + floor_hz, floor_hz, tiny)
        orders = [slots.order(k, f0) for k in range(1, n_orders + 1)]
        return Orders(f0, orders, (lo, hi), "given", unit)
    slots = _OrderSlots.of(spectrum, f_top, floor_hz, tiny)
    candidates = np.arange(math.ceil(lo / df), math.floor(hi / df) + 1)
    if candidates.size == 0 or candidates[-1] * n_score >= slots.n_bins:
        return Orders(None, [], (lo, hi), "", unit)
    score = slots.harmonic_scores(candidates, n_score)
    f0 = slots.octave_checked(float(candidates[np.argmax(score)] * df), hi, subharmonic_min_hz)
    first = [slots.order(k, f0) for k in range(1, n_score + 1)]
    if np.median([o.prominence_db for o in first]) < DISCERNIBLE_DB:
        return Orders(None, [], (lo, hi), "", unit)
    if first[0].discernible:
        f0 = first[0].frequency_hz
        method = "order-1 peak"
    else:
        used = [o for o in first if o.discernible]
        ks = np.array([o.k for o in used], dtype=float)
        fs = np.array([o.frequency_hz for o in used])
        f0 = float(np.sum(ks * fs) / np.sum(ks**2))
        method = "harmonic fit"
    orders = [slots.order(k, f0) for k in range(1, n_orders + 1)]
    return Orders(f0, orders, (lo, hi), method, unit)


@dataclass(frozen=True)
class _OrderSlots:
    """A spectrum's log amplitude and prominence over the floor, read in order slots.

    Attributes
    ----------
    log_a : array
        log amplitude of the first ``n_bins`` bins (floored at ``tiny``).
    log_p : array
        log prominence: ``log_a`` minus the log of the running-median floor.
    df : float
        Bin spacing, Hz.
    sound_pressure : bool
        Orders get a level in dB re 20 uPa.
    """

    log_a: np.ndarray
    log_p: np.ndarray
    df: float
    sound_pressure: bool

    @classmethod
    def of(cls, spectrum: Spectrum, f_top: float, floor_hz: float, tiny: float) -> _OrderSlots:
        """The slots of ``spectrum`` up to ``f_top`` Hz, its floor ``floor_hz`` wide."""
        df = spectrum.df_hz
        amp = spectrum.amplitude[: min(spectrum.amplitude.size, int(f_top / df) + 2)]
        floor_bins = max(3, int(round(floor_hz / df)) | 1)
        log_a = np.log(np.maximum(amp, tiny))
        log_floor = np.log(
            np.maximum(ndimage.median_filter(amp, size=floor_bins, mode="nearest"), tiny)
        )
        return cls(log_a, log_a - log_floor, df, spectrum.is_sound_pressure)

    @property
    def n_bins(self) -> int:
        return self.log_a.size

    def harmonic_scores(self, candidates: np.ndarray, n_score: int) -> np.ndarray:
        """Each candidate bin's harmonic-product score over orders 1..``n_score``."""
        df, log_p, n_bins = self.df, self.log_p, self.n_bins
        score = np.zeros(candidates.size)
        # Slot widths scale with k f0: score the candidates in sub-ranges of <= 20 %.
        group_of = np.floor(np.log(candidates / candidates[0]) / np.log(1.2)).astype(int)
        for group in np.unique(group_of):
            sel = group_of == group
            f_mid = float(np.mean(candidates[sel])) * df
            for k in range(1, n_score + 1):
                half = max(1, int(round(_slot_half_width_hz(k * f_mid, df, f_mid) / df)))
                centres = candidates[sel] * k
                i0, i1 = max(centres[0] - half, 0), min(centres[-1] + half + 1, n_bins)
                slot_max = ndimage.maximum_filter1d(log_p[i0:i1], size=2 * half + 1, mode="nearest")
                score[sel] += np.maximum(slot_max[centres - i0], 0.0)
        return score

    def prominence(self, nominal: float, f0: float) -> tuple[int, float]:
        """(bin, prominence dB) of the largest bin in the slot around ``nominal`` Hz."""
        df = self.df
        half = _slot_half_width_hz(nominal, df, f0)
        i_lo = max(int(math.floor((nominal - half) / df)), 1)
        i_hi = min(int(math.ceil((nominal + half) / df)), self.n_bins - 2)
        if i_hi < i_lo:
            return -1, -np.inf
        i = i_lo + int(np.argmax(self.log_a[i_lo : i_hi + 1]))
        return i, float(20.0 / np.log(10.0) * self.log_p[i])

    def discernible(self, multiples: list[float], f0: float) -> list[bool]:
        return [self.prominence(m * f0, f0)[1] >= DISCERNIBLE_DB for m in multiples]

    def octave_checked(self, f0: float, hi: float, subharmonic_min_hz: float) -> float:
        """``f0`` after the subharmonic and octave checks (:func:`find_orders`)."""
        for _ in range(3):
            if f0 / 2 >= subharmonic_min_hz and sum(self.discernible([0.5, 1.5, 2.5], f0)) >= 2:
                f0 /= 2
            elif (
                2 * f0 <= hi
                and not any(self.discernible([1, 3, 5], f0))
                and all(self.discernible([2, 4], f0))
            ):
                f0 *= 2
            else:
                break
        return f0

    def order(self, k: int, f0: float) -> Order:
        """Order ``k`` of ``f0``: the slot's peak, interpolated."""
        nominal = k * f0
        i, prom = self.prominence(nominal, f0)
        if i < 0:
            return Order(k, nominal, float("nan"), float("nan"), float("nan"), False)
        offset, log_peak = parabolic_peak(self.log_a, i)
        value = float(np.exp(log_peak))
        level = float(level_db(value**2 / 2.0)) if self.sound_pressure else None
        return Order(k, nominal, (i + offset) * self.df, value, prom, prom >= DISCERNIBLE_DB, level)


# -- the stick-slip fundamental: narrowband lines or the impulse train ------------
def frame_spectra(
    frames: np.ndarray,
    fs_hz: float,
    n_fft: int,
    max_hz: float,
    *,
    unit: str = "",
    transform: np.ndarray | None = None,
) -> list[Spectrum]:
    """Narrowband spectra (as :func:`narrowband`) of the rows of ``frames``, up to ``max_hz``.

    One batched FFT for many short records of equal length (the waterfall's
    frames), or ``transform``, their Hann-windowed rfft of length ``n_fft``
    when already computed; each Spectrum holds the bins 0..``max_hz`` only,
    scaled as :func:`narrowband`'s (``mean_square`` is the window-weighted one).
    """
    frames = np.atleast_2d(np.asarray(frames, dtype=float))
    n = frames.shape[1]
    window = signal.get_window("hann", n, fftbins=False)
    keep = min(n_fft // 2, int(max_hz * n_fft / fs_hz) + 1) + 1
    if transform is None:
        transform = sp_fft.rfft(frames * window, n=n_fft, axis=1)
    magnitude = np.abs(transform[:, :keep])
    one_sided = np.full(keep, 2.0)
    one_sided[0] = 1.0
    if keep == n_fft // 2 + 1 and n_fft % 2 == 0:
        one_sided[-1] = 1.0
    w2 = float(np.sum(window**2))
    freqs = np.arange(keep) * (fs_hz / n_fft)
    return [
        Spectrum(
            freqs_hz=freqs,
            density=one_sided * m**2 / (fs_hz * w2),
            amplitude=one_sided * m / float(np.sum(window)),
            fs_hz=float(fs_hz),
            n_fft=n_fft,
            n_samples=n,
            mean_square=float(np.sum((window * row) ** 2) / w2),
            record_mean_square=float(np.mean(row**2)),
            unit=unit,
        )
        for m, row in zip(magnitude, frames, strict=True)
    ]


def envelope_spectrum(
    x: np.ndarray, fs_hz: float, *, resolution_hz: float | None = None, **labels
) -> Spectrum:
    """Narrowband spectrum of the envelope |x + i H(x)| (H: Hilbert transform) of ``x``.

    Impulses that repeat at a rate r and ring a resonance at kHz put their
    narrowband lines near the resonance (k r for k of 30-50), while the
    envelope repeats at r itself: its spectrum holds r, 2 r, 3 r ... as a
    clean series (the envelope analysis of bearing diagnostics).
    ``labels`` go to :func:`narrowband`.
    """
    x = np.asarray(x, dtype=float)
    envelope = np.abs(signal.hilbert(x - np.mean(x)))
    return narrowband(envelope - np.mean(envelope), fs_hz, resolution_hz=resolution_hz, **labels)


def _integer_related(a: float, b: float, tolerance: float = 0.02) -> bool:
    """True when a / b or b / a is within ``tolerance`` of an integer 1..4."""
    ratio = max(a, b) / min(a, b)
    m = round(ratio)
    return 1 <= m <= 4 and abs(ratio - m) <= tolerance * m


def _mean_prominence_db(orders: Orders, n: int) -> float:
    values = [o.prominence_db for o in orders.orders[:n] if np.isfinite(o.prominence_db)]
    return float(np.mean(values)) if values else -np.inf


def stick_slip_orders(
    x: np.ndarray,
    spectrum: Spectrum,
    *,
    search_hz: tuple[float, float] = DEFAULT_SEARCH_HZ,
    n_orders: int = 11,
    n_score: int = 6,
    rate_hz: float | None = None,
    envelope: Spectrum | None = None,
) -> Orders:
    """The stick-slip fundamental of a record: its narrowband series or its impulse train.

    The fundamental is the repetition rate of the stick-slip impulses. When
    the narrowband lines (:func:`find_orders` on ``spectrum``) form a clean
    series that the impulse train agrees with, that is it. The train's rate
    comes from the envelope spectrum (:func:`envelope_spectrum`, the same
    search), or is ``rate_hz`` when known (a detected groan's impulse rate).
    When the narrowband series is missing or disagrees with the train (not
    integer related within 2 %: impulses ringing kHz resonances, or a shaft's
    lines beside them), the train's rate is the fundamental (``method``
    ``"envelope spectrum"`` or ``"impulse train"``) and the orders are
    measured at its multiples in ``spectrum``; without a known rate the
    envelope wins only when its series stands out more (mean prominence of
    the first ``n_score`` orders).

    Parameters
    ----------
    x : (N,) array
        The record ``spectrum`` was computed from (physical units).
    spectrum : Spectrum
    search_hz, n_orders, n_score
        As :func:`find_orders`.
    rate_hz : float, optional
        The impulse train's rate (Hz) when known.
    envelope : Spectrum, optional
        :func:`envelope_spectrum` of ``x`` when already computed (the
        waterfall computes its frames' in one go); ``x`` is then not read.
    """
    # the running-median floor must be wide against a line's main lobe (4 / T for Hann)
    floor_hz = max(20.0, FLOOR_RESOLUTIONS * spectrum.resolution_hz)
    options = {"floor_hz": floor_hz}
    lines = find_orders(
        spectrum, search_hz=search_hz, n_orders=n_orders, n_score=n_score, **options
    )
    if rate_hz is not None and (
        lines.fundamental_hz is not None and _integer_related(lines.fundamental_hz, rate_hz)
    ):
        return lines
    if envelope is None:
        envelope = envelope_spectrum(x, spectrum.fs_hz, resolution_hz=spectrum.df_hz)
    if rate_hz is not None:
        env = find_orders(
            envelope,
            search_hz=(0.9 * rate_hz, 1.1 * rate_hz),
            n_orders=n_score,
            n_score=n_score,
            **options,
        )
        f0, method = rate_hz, "impulse train"
        if env.fundamental_hz is not None and abs(env.fundamental_hz / rate_hz - 1) < 0.05:
            f0, method = env.fundamental_hz, "envelope spectrum"
    else:
        env = find_orders(
            envelope, search_hz=search_hz, n_orders=n_score, n_score=n_score, **options
        )
        if env.fundamental_hz is None:
            return lines
        if lines.fundamental_hz is not None and (
            _integer_related(lines.fundamental_hz, env.fundamental_hz)
            or _mean_prominence_db(lines, n_score) >= _mean_prominence_db(env, n_score)
        ):
            return lines
        f0, method = env.fundamental_hz, "envelope spectrum"
    given = find_orders(
        spectrum, search_hz=search_hz, n_orders=n_orders, fundamental_hz=f0, **options
    )
    return Orders(f0, given.orders, lines.search_hz, method, spectrum.unit)


# -- per-recording report (what ``groanmeter spectrum`` prints) -------------------
@dataclass(frozen=True)
class ChannelSpectrum:
    """Everything the spectrum command reports for one channel."""

    spectrum: Spectrum
    bands: BandSpectrum
    orders: Orders

    @property
    def area_50_250(self) -> float:
        """:func:`area_50_250` of the spectrum, unit^2."""
        return area_50_250(self.spectrum)

    @property
    def band_levels_db(self) -> np.ndarray | None:
        """Band levels dB re (20 uPa)^2 for sound pressure, else None."""
        return level_db(self.bands.mean_square) if self.spectrum.is_sound_pressure else None

    @property
    def area_level_db(self) -> float | None:
        """Level of the 50-250 Hz mean square, dB re (20 uPa)^2, for sound pressure."""
        return level_db(self.area_50_250) if self.spectrum.is_sound_pressure else None

    def to_dict(self, *, bands_max_hz: float | None = None) -> dict:
        s, b = self.spectrum, self.bands
        keep = slice(None)
        if bands_max_hz is not None:
            keep = b.upper_hz <= bands_max_hz + 1e-9
        levels = self.band_levels_db
        area = self.area_50_250
        return {
            "channel": s.channel,
            "quantity": s.quantity,
            "unit": s.unit,
            "start_s": s.start_s,
            "record_s": s.record_s,
            "df_hz": s.df_hz,
            "resolution_hz": s.resolution_hz,
            "n_fft": s.n_fft,
            "mean_square": s.mean_square,
            "record_mean_square": s.record_mean_square,
            **self.orders.to_dict(),
            "bands": {
                "m_bins": b.m_bins,
                "band_hz": b.band_hz,
                "centre_hz": b.centre_hz[keep],
                "psi_ms": b.psi_ms[keep],
                "mean_square": b.mean_square[keep],
                "level_db": None if levels is None else levels[keep],
                "total_mean_square": float(b.mean_square.sum()),
            },
            "area_50_250": {
                "mean_square": area,
                "rms": area**0.5,
                "level_db": self.area_level_db,
            },
        }


@dataclass(frozen=True)
class SpectraReport:
    """Spectra of several channels over one window of a recording."""

    label: str
    sample_rate_hz: float
    window: Window
    channels: list[ChannelSpectrum]

    def to_dict(self, *, bands_max_hz: float | None = None) -> dict:
        return {
            "recording": self.label,
            "sample_rate_hz": self.sample_rate_hz,
            "window": self.window.to_dict(),
            "channels": [c.to_dict(bands_max_hz=bands_max_hz) for c in self.channels],
        }


def spectra_report(
    recording: Recording,
    *,
    channels: list[str | int] | None = None,
    event: int | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    m_bins: int | None = None,
    n_orders: int = 11,
    search_hz: tuple[float, float] = DEFAULT_SEARCH_HZ,
    resolution_hz: float | None = None,
    detection: Detection | None = None,
) -> SpectraReport:
    """Narrowband spectrum, bands and orders of each channel over one window.

    The window is chosen by :func:`select_window` (event, bounds, or the
    first 1 s); each channel reads only that slice. ``event`` is an id of
    ``detection`` when given, else of a default detection.
    """
    window = select_window(
        recording, event=event, start_s=start_s, end_s=end_s, detection=detection
    )
    keys = list(range(len(recording.channels))) if channels is None else channels
    rows = []
    for key in keys:
        x, spec = read_spectrum(recording, key, window.start_s, window.end_s, resolution_hz)
        rows.append(
            ChannelSpectrum(
                spec,
                band_mean_square(spec, m_bins=m_bins),
                stick_slip_orders(
                    x, spec, search_hz=search_hz, n_orders=n_orders, rate_hz=window.rate_hz
                ),
            )
        )
    return SpectraReport(recording.label, recording.sample_rate_hz, window, rows)
