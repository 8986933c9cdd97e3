"""Bounded least squares in the unit box with an exact budget of simulations.

Every evaluation of a calibration is a simulation, so the budget counts
them and nothing else. :class:`Search` keeps the trials, the best point, the
best-so-far history (for progress bars and plots) and stops cleanly when
the budget is spent: :meth:`Search.scan` evaluates given points (through an ordered map),
:meth:`Search.local` runs a projected Levenberg-Marquardt descent from one
point.

Levenberg-Marquardt (Marquardt 1963, with the diagonal scaling of
Fletcher 1971): the Jacobian of the residual vector by forward differences
of :data:`DIFF_STEP` of the box (a large step on purpose: coexisting
stick-slip orbits and band edges make the residual jump at small scales,
docs/model.md section 2.6), the step solves (J^T J + lambda diag(J^T J)) d = -J^T r and is
projected onto the box; an accepted step divides lambda by 3, a rejected
one multiplies it by 4 and re-solves with the same Jacobian. The descent
stops on the budget, when a step gains less than :data:`MIN_GAIN` of the
error, when lambda exceeds :data:`MAX_LAMBDA`, or after ``max_jacobians``
Jacobians.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

#: Forward-difference step of the Jacobian, fraction of each parameter's box.
DIFF_STEP = 0.02
#: Starting damping of Levenberg-Marquardt.
START_LAMBDA = 1e-2
#: Damping beyond which the descent gives up (the step has shrunk to nothing).
MAX_LAMBDA = 1e4
#: A step that removes less than this fraction of the error ends the descent.
MIN_GAIN = 1e-3


@dataclass
class Trial:
    """One evaluated point: unit coordinates, overall error, residual and payload."""

    u: np.ndarray
    error: float
    residual: np.ndarray
    payload: object = None


@dataclass
class Search:
    """Evaluations of ``objective`` over the unit box of ``n`` parameters.

    ``objective(u)`` returns ``(residual vector, payload)``; the error is the
    residual's norm, and ``payload`` (the comparison, or None for a failed
    simulation) is kept for the best trial. ``progress(n_done, budget,
    best_error)`` is called after every evaluation. ``map_fn`` (an ordered map,
    e.g. an executor's) evaluates the points of a scan or of a Jacobian, which
    do not depend on each other; they are recorded in order, so the search is
    the same with any map.
    """

    objective: Callable[[np.ndarray], tuple[np.ndarray, object]]
    n: int
    budget: int
    progress: Callable[[int, int, float], None] | None = None
    map_fn: Callable = map
    trials: list[Trial] = field(default_factory=list)
    history: list[float] = field(default_factory=list)
    best: Trial | None = None

    @property
    def used(self) -> int:
        return len(self.history)

    @property
    def exhausted(self) -> bool:
        return self.used >= self.budget

    def evaluate(self, u: np.ndarray) -> Trial | None:
        """One simulation at ``u`` (clipped to the box), or None when the budget is spent."""
        if self.exhausted:
            return None
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        return self._record(u, *self.objective(u))

    def scan(self, points: Iterable[np.ndarray]) -> list[Trial]:
        """The ``points`` (clipped) while the budget lasts, through ``map_fn``, in order."""
        us = [np.clip(np.asarray(u, dtype=float), 0.0, 1.0) for u in points]
        us = us[: max(0, self.budget - self.used)]
        outcomes = self.map_fn(self.objective, us) if len(us) > 1 else map(self.objective, us)
        return [self._record(u, *outcome) for u, outcome in zip(us, outcomes, strict=True)]

    def _record(self, u: np.ndarray, residual: np.ndarray, payload: object) -> Trial:
        trial = Trial(u, float(np.sqrt(np.sum(residual**2))), residual, payload)
        self.trials.append(trial)
        if payload is not None and (self.best is None or trial.error < self.best.error):
            self.best = trial
        best = self.best.error if self.best is not None else trial.error
        self.history.append(min(best, self.history[-1]) if self.history else best)
        if self.progress is not None:
            self.progress(self.used, self.budget, self.history[-1])
        return trial

    def best_trials(self, k: int, *, min_distance: float = 0.05) -> list[Trial]:
        """The ``k`` best successful trials at least ``min_distance`` apart (unit box)."""
        chosen: list[Trial] = []
        for trial in sorted(
            (t for t in self.trials if t.payload is not None), key=lambda t: t.error
        ):
            if all(np.max(np.abs(trial.u - c.u)) >= min_distance for c in chosen):
                chosen.append(trial)
            if len(chosen) == k:
                break
        return chosen

    def descent_trials(
        self, first: list[Trial], k: int, *, min_distance: float = 0.05
    ) -> list[Trial]:
        """Where descents start: the trials ``first`` that simulated, then up to ``k`` of
        the best successful trials at least ``min_distance`` apart (:meth:`best_trials`)
        and at least that far from each of ``first``."""
        chosen = [t for t in first if t.payload is not None]
        others = self.best_trials(k + len(chosen), min_distance=min_distance)
        far = [t for t in others if all(np.max(np.abs(t.u - c.u)) >= min_distance for c in chosen)]
        return chosen + far[:k]

    def local(self, start: Trial | np.ndarray, *, max_jacobians: int = 6) -> Trial | None:
        """Projected Levenberg-Marquardt from ``start`` (module docstring); its best trial."""
        current = start if isinstance(start, Trial) else self.evaluate(start)
        if current is None or self.n == 0:
            return current
        lam = START_LAMBDA
        for _ in range(max_jacobians):
            jacobian = self._jacobian(current)
            if jacobian is None:
                break
            jtj = jacobian.T @ jacobian
            gradient = jacobian.T @ current.residual
            scale = np.maximum(np.diag(jtj), 1e-12)
            improved = False
            while lam <= MAX_LAMBDA and not self.exhausted:
                step = np.linalg.solve(jtj + lam * np.diag(scale), -gradient)
                u_new = np.clip(current.u + step, 0.0, 1.0)
                if np.max(np.abs(u_new - current.u)) < 1e-6:
                    lam = MAX_LAMBDA * 10
                    break
                trial = self.evaluate(u_new)
                if trial is not None and trial.payload is not None and trial.error < current.error:
                    gain = 1.0 - trial.error / current.error
                    current, lam, improved = trial, lam / 3.0, True
                    if gain < MIN_GAIN:
                        return current
                    break
                lam *= 4.0
            if not improved:
                break
        return current

    def _jacobian(self, at: Trial) -> np.ndarray | None:
        """Forward differences of the residual at ``at`` (steps into the box); None when
        the budget ends inside it."""
        steps = np.where(at.u + DIFF_STEP <= 1.0, DIFF_STEP, -DIFF_STEP)
        trials = self.scan(at.u + np.diag(steps))
        if len(trials) < self.n:
            return None
        return np.array(
            [(t.residual - at.residual) / h for t, h in zip(trials, steps, strict=True)]
        ).T
