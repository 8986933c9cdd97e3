"""Brake normal force histories Fn(t) in N (paper eqs. 11-12, docs/model.md section 2.6).

Every forcing is a callable ``force(t_s) -> Fn_N`` on arrays, with a
``describe()`` dict stored with simulation results. ``slip_line`` is
Fn_hat = Td/(rb mu_s) of the model it drives.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from groanmeter.errors import ModelError

#: A tabulated force may dip below 0 N by this fraction of its peak (sensor noise
#: around a released brake); lower is a sign error and is refused.
NEGATIVE_FORCE_TOLERANCE = 0.01


class Forcing:
    """A normal force history Fn(t) (N); subclasses implement ``__call__``."""

    kind: str = "forcing"

    def __call__(self, t_s: np.ndarray | float) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": self.kind, **asdict(self)}  # type: ignore[call-overload]


@dataclass(frozen=True)
class CaseI(Forcing):
    """Case I: the brake is released below the slip line and re-applied (eqs. 11-12).

    Fn1 = Fn_hat - gamma tanh(beta (t - tau))           0 <= t < 2 tau
    Fn2 = Fn_hat - gamma eps                            2 tau <= t < 2 tau + alpha
    Fn3 = Fn_hat + gamma - 2 gamma tanh(beta (3 tau + alpha - t))   t >= 2 tau + alpha
    with tau = atanh(eps)/beta. ``length_s`` L (time between slip-line
    crossings) fixes alpha = L - 2 tau + atanh(0.5)/beta.
    """

    slip_line: float
    gamma: float = 300.0
    beta: float = 50.0
    length_s: float = 2.0
    eps: float = 0.99
    kind: str = "case_I"

    def __post_init__(self) -> None:
        if self.gamma <= 0 or self.beta <= 0:
            raise ModelError(
                f"Case I needs gamma > 0 and beta > 0 (got {self.gamma=}, {self.beta=})"
            )
        if not 0 < self.eps < 1:
            raise ModelError(f"Case I needs 0 < eps < 1 (got {self.eps=})")
        if self.delay_s < 0:
            raise ModelError(
                f"Case I length {self.length_s:g} s is shorter than its ramps allow "
                f"(minimum {self.length_s - self.delay_s:g} s at beta={self.beta:g})"
            )

    @property
    def tau_s(self) -> float:
        return float(np.arctanh(self.eps) / self.beta)

    @property
    def delay_s(self) -> float:
        """alpha (s), from L = 2 tau + alpha - atanh(0.5)/beta."""
        return self.length_s - 2 * self.tau_s + float(np.arctanh(0.5)) / self.beta

    @property
    def end_s(self) -> float:
        """Time by which Fn has risen back to within 1 % of Fn_hat + gamma."""
        return 2 * self.tau_s + self.delay_s + 2 * self.tau_s

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float)
        tau, alpha, g, b = self.tau_s, self.delay_s, self.gamma, self.beta
        fn1 = self.slip_line - g * np.tanh(b * (t - tau))
        fn2 = np.full_like(t, self.slip_line - g * self.eps)
        fn3 = self.slip_line + g - 2 * g * np.tanh(b * (3 * tau + alpha - t))
        return np.where(t < 2 * tau, fn1, np.where(t < 2 * tau + alpha, fn2, fn3))


@dataclass(frozen=True)
class CaseII(Forcing):
    """Case II: Fn falls once through the slip line and settles below it.

    *Reconstructed* (docs/model.md section 2.6): Fn = F0 - (F0 - (Fn_hat - gamma)) tanh(beta t),
    F0 = Fn_hat + 10 N, beta = atanh(0.995)/tau_s; the fall takes about tau_s.
    """

    slip_line: float
    gamma: float = 200.0
    tau_s: float = 0.4
    offset_n: float = 10.0
    kind: str = "case_II"

    def __post_init__(self) -> None:
        if self.tau_s <= 0:
            raise ModelError(f"Case II needs tau_s > 0 (got {self.tau_s=})")

    @property
    def beta(self) -> float:
        return float(np.arctanh(0.995) / self.tau_s)

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float)
        f0 = self.slip_line + self.offset_n
        return f0 - (f0 - (self.slip_line - self.gamma)) * np.tanh(self.beta * t)


@dataclass(frozen=True)
class Constant(Forcing):
    """A constant normal force (N)."""

    force_n: float
    kind: str = "constant"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.force_n) and self.force_n >= 0):
            raise ModelError(f"constant normal force {self.force_n!r} N must be finite and >= 0")

    def __call__(self, t_s):
        return np.full_like(np.asarray(t_s, dtype=float), self.force_n)


class Tabulated(Forcing):
    """A measured or tabulated force history, linearly interpolated (held at the ends)."""

    kind = "tabulated"

    def __init__(self, time_s: np.ndarray, force_n: np.ndarray, source: str = ""):
        time_s = np.asarray(time_s, dtype=float)
        force_n = np.asarray(force_n, dtype=float)
        if time_s.ndim != 1 or time_s.shape != force_n.shape or time_s.size < 2:
            raise ModelError(
                f"{source or 'force history'}: needs matching 1-D time and force, >= 2 points"
            )
        if not np.all(np.diff(time_s) > 0):
            raise ModelError(f"{source or 'force history'}: time must increase strictly")
        if not np.all(np.isfinite(force_n)):
            raise ModelError(f"{source or 'force history'}: NaN/inf force values")
        lowest = float(force_n.min())
        if lowest < -NEGATIVE_FORCE_TOLERANCE * max(float(np.abs(force_n).max()), 1.0):
            raise ModelError(
                f"{source or 'force history'}: normal force {lowest:.4g} N at "
                f"{time_s[np.argmin(force_n)]:.4g} s; a normal force cannot be negative"
            )
        self.time_s, self.force_n, self.source = time_s, force_n, source

    def __call__(self, t_s):
        return np.interp(np.asarray(t_s, dtype=float), self.time_s, self.force_n)

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "source": self.source,
            "start_s": float(self.time_s[0]),
            "end_s": float(self.time_s[-1]),
            "points": int(self.time_s.size),
        }

    @classmethod
    def from_text(cls, path: str | Path) -> Tabulated:
        """Two columns ``time_s, force_n`` (CSV or whitespace, '#' comments, and a first
        line of column names is skipped: ``time_s,force_n`` as a logger writes it)."""
        path = Path(path)
        delimiter = "," if path.suffix.lower() == ".csv" else None
        try:
            lines = path.read_text().splitlines()
            first = next((i for i, line in enumerate(lines) if line.split("#")[0].strip()), 0)
            fields = lines[first].split("#")[0].split(delimiter) if lines else []
            try:
                [float(f) for f in fields]
                header = 0
            except ValueError:
                header = first + 1  # a line of names: the data start after it
            table = np.loadtxt(lines[header:], delimiter=delimiter, comments="#", ndmin=2)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ModelError(f"{path}: unreadable force history ({exc})") from None
        if table.shape[1] < 2:
            raise ModelError(f"{path}: force history needs two columns, time_s and force_n")
        return cls(table[:, 0], table[:, 1], source=str(path))
