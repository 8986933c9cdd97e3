"""compare.optimize.Search: the exact simulation budget, the history, projected LM, best_trials.

The objectives are known linear least-squares problems r(u) = A u - b, so the
minimum in the box is known exactly; a "failed simulation" is an objective
that returns the payload None.
"""

import numpy as np
import pytest

from groanmeter.compare.optimize import Search


class Linear:
    """r(u) = A u - b, counting calls and recording every point it was asked for."""

    def __init__(self, a, b, *, fail=None):
        self.a, self.b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        self.fail = fail or (lambda u: False)
        self.points = []

    def __call__(self, u):
        self.points.append(np.array(u, dtype=float))
        residual = self.a @ u - self.b
        return residual, None if self.fail(u) else {"u": u.copy()}


def _coupled(u_star):
    """A well-conditioned coupled 3-parameter problem whose minimum is ``u_star``."""
    a = np.array([[2.0, 0.5, 0.0], [0.3, 1.5, 0.4], [0.0, 0.2, 1.0], [1.0, 1.0, 1.0]])
    return Linear(a, a @ np.asarray(u_star))


def test_the_budget_is_never_exceeded_and_every_simulation_is_one_history_entry():
    objective = _coupled([0.3, 0.7, 0.55])
    calls = []
    search = Search(objective, 3, budget=9, progress=lambda *c: calls.append(c))
    rng = np.random.default_rng(0)
    scanned = search.scan(rng.random((5, 3)))
    assert len(scanned) == 5 and search.used == 5 and not search.exhausted
    search.local(search.best, max_jacobians=10)  # would need far more than 4 simulations
    assert search.used == search.budget == 9 and search.exhausted
    assert len(objective.points) == 9 == len(search.history) == len(search.trials)
    assert search.evaluate(np.full(3, 0.5)) is None and search.scan(rng.random((3, 3))) == []
    assert len(objective.points) == 9
    assert [c[0] for c in calls] == list(range(1, 10)) and {c[1] for c in calls} == {9}
    assert [c[2] for c in calls] == search.history


def test_history_is_the_running_best_of_the_successful_simulations():
    # every third point "fails" (no stick-slip): it is counted but never the best
    objective = _coupled([0.3, 0.7, 0.55])
    count = iter(range(1, 1000))
    objective.fail = lambda u: next(count) % 3 == 0
    search = Search(objective, 3, budget=24)
    search.scan(np.random.default_rng(1).random((24, 3)))
    assert search.used == 24
    ok = [t.error if t.payload is not None else np.inf for t in search.trials]
    np.testing.assert_array_equal(search.history, np.minimum.accumulate(ok))
    assert all(b <= a for a, b in zip(search.history, search.history[1:], strict=False))
    assert search.best.payload is not None and search.best.error == search.history[-1]
    failed = [t for t in search.trials if t.payload is None]
    assert len(failed) == 8 and all(t is not search.best for t in failed)


def test_levenberg_marquardt_finds_the_minimum_of_a_linear_problem_in_the_box():
    u_star = np.array([0.3, 0.7, 0.55])
    objective = _coupled(u_star)
    search = Search(objective, 3, budget=60)
    best = search.local(np.full(3, 0.5))
    np.testing.assert_allclose(best.u, u_star, atol=1e-4)
    assert best.error < 1e-4 and search.best is best
    # one Jacobian (3 simulations) and one step already land near a linear minimum
    assert search.used < 20


def test_levenberg_marquardt_respects_the_bounds():
    """The unconstrained minimum lies outside the box: every simulation stays inside it
    and the descent ends at the projection of the minimum onto the box (a separable
    problem, where the projected step is exact)."""
    u_star = np.array([1.4, -0.3, 0.6])
    objective = Linear(np.diag([1.0, 2.0, 0.5]), np.diag([1.0, 2.0, 0.5]) @ u_star)
    search = Search(objective, 3, budget=60)
    best = search.local(np.array([0.5, 0.5, 0.1]))
    points = np.array(objective.points)
    assert points.min() >= 0.0 and points.max() <= 1.0
    np.testing.assert_allclose(best.u, [1.0, 0.0, 0.6], atol=1e-4)
    # the constrained minimum's error: what the box leaves of the first two residuals
    assert best.error == pytest.approx(np.hypot(0.4, 2 * 0.3), rel=1e-3)


def test_local_without_free_parameters_is_one_simulation():
    objective = Linear(np.zeros((2, 0)), np.array([0.3, 0.4]))
    search = Search(objective, 0, budget=5)
    best = search.local(np.zeros(0))
    assert search.used == 1 and best.error == pytest.approx(0.5)


def test_best_trials_are_the_best_distinct_successful_points():
    objective = _coupled([0.3, 0.7, 0.55])
    objective.fail = lambda u: u[0] > 0.9  # the points at u0 = 0.95 "fail"
    search = Search(objective, 3, budget=20)
    near = [0.3, 0.7, 0.55]
    points = [
        near,
        [0.31, 0.7, 0.55],  # within 0.05 of the best: not distinct
        [0.36, 0.7, 0.55],  # 0.06 away: distinct
        [0.6, 0.2, 0.1],
        [0.95, 0.7, 0.55],
        [0.95, 0.69, 0.55],
    ]
    search.scan(np.array(points, dtype=float))
    chosen = search.best_trials(3)
    assert [list(t.u) for t in chosen] == [near, [0.36, 0.7, 0.55], [0.6, 0.2, 0.1]]
    assert all(t.payload is not None for t in chosen)
    errors = [t.error for t in chosen]
    assert errors == sorted(errors)
    for i, a in enumerate(chosen):
        for b in chosen[i + 1 :]:
            assert np.max(np.abs(a.u - b.u)) >= 0.05
    assert len(search.best_trials(10)) == 3  # the two failed points are never chosen
    assert len(search.best_trials(10, min_distance=0.0)) == 4


def _reversed_map(fn, items):
    """An ordered map that evaluates its items last-first, as a pool may finish them."""
    items = list(items)
    return reversed([fn(u) for u in reversed(items)])


@pytest.mark.parametrize("budget", [60, 11])
def test_a_search_through_another_map_is_the_same_search(budget):
    """Scans and Jacobians go through ``map_fn``; the trials, history and best point
    are those of the serial search, also when the budget ends inside a Jacobian."""
    rng = np.random.default_rng(2)
    start = rng.random((6, 3))
    outcomes = []
    for map_fn in (map, _reversed_map):
        search = Search(_coupled([0.3, 0.7, 0.55]), 3, budget=budget, map_fn=map_fn)
        search.scan(start)
        search.local(search.best, max_jacobians=4)
        outcomes.append(search)
    serial, other = outcomes
    assert serial.used == other.used == len(serial.trials)
    np.testing.assert_array_equal([t.u for t in serial.trials], [t.u for t in other.trials])
    assert serial.history == other.history and serial.best.error == other.best.error


def test_descent_trials_are_the_given_ones_that_simulated_then_the_best_others_apart():
    objective = _coupled([0.3, 0.7, 0.55])
    objective.fail = lambda u: u[0] > 0.95
    search = Search(objective, 3, budget=20)
    given = search.scan([[0.9, 0.1, 0.1], [0.99, 0.5, 0.5], [0.1, 0.9, 0.9]])
    near_best = search.scan([[0.3, 0.7, 0.55], [0.31, 0.7, 0.55], [0.5, 0.5, 0.5]])
    chosen = search.descent_trials(given, 2)
    # the failed given point is skipped; the best scan point, then the next one 0.05 apart
    assert chosen[:2] == [given[0], given[2]]
    assert chosen[2:] == [near_best[0], near_best[2]]
    assert search.descent_trials([], 2) == search.best_trials(2)
