"""A user's own effect: loaded from a file, carried to worker processes, and the worked
example of docs/guide/unknown-effect.md (examples/rotor_mode.py)."""

import pickle
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from groanmeter.effects.registry import load_effect_file, parse_effect
from groanmeter.model.forcing import CaseII
from groanmeter.model.matrices import modes
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate

ROTOR_MODE = Path(__file__).parent.parent / "examples" / "rotor_mode.py"


def _rotor_mode_name(effect):
    return type(effect).__module__, effect.name


def test_effect_from_a_file_pickles_to_worker_processes():
    load_effect_file(ROTOR_MODE)
    effect = parse_effect("rotor_mode:Je=0.12,ke=90000,ce=1.5")
    again = pickle.loads(pickle.dumps(effect))
    assert type(again) is type(effect) and again == effect
    with ProcessPoolExecutor(max_workers=1) as pool:  # forked after the load
        module, name = pool.submit(_rotor_mode_name, effect).result()
    assert (module, name) == (type(effect).__module__, "rotor_mode")


def test_effect_from_a_file_runs_in_a_spawned_worker_that_never_loaded_it():
    """A spawned (or Dask) worker has not imported the user's file: the effect pickles as
    (file, class, values) and the worker loads the file, then simulates exactly the same."""
    import multiprocessing

    load_effect_file(ROTOR_MODE)
    p = ModelParams(dt=200)
    effect = parse_effect("rotor_mode:Je=0.12,ke=90000,ce=1.5")
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), [effect], duration_s=0.3)
    here = simulate(system, fs_hz=8000.0)
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
        there = pool.submit(simulate, system, fs_hz=8000.0).result()
    assert type(there.system.effects[0]) is type(system.effects[0])
    assert len(here.transitions) > 5
    np.testing.assert_array_equal(there.theta, here.theta)
    np.testing.assert_array_equal(there.accel, here.accel)


def test_a_forked_worker_uses_the_loaded_file_even_when_it_is_gone(tmp_path, monkeypatch):
    """A forked worker inherits the module: unpickling the effect does not read the file again
    (a test that deleted its effect file broke later forked diagnoses)."""
    import multiprocessing

    from groanmeter.effects import registry

    monkeypatch.setattr(registry.EFFECTS, "_registered", dict(registry.EFFECTS._registered))
    gone = tmp_path / "forked_effect.py"
    gone.write_text(ROTOR_MODE.read_text().replace('name = "rotor_mode"', 'name = "rotor_forked"'))
    load_effect_file(gone)
    gone.unlink()
    p = ModelParams(dt=200)
    effect = parse_effect("rotor_forked:Je=0.12,ke=90000,ce=1.5")
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), [effect], duration_s=0.2)
    fork = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=1, mp_context=fork) as pool:
        there = pool.submit(simulate, system, fs_hz=8000.0).result()
    np.testing.assert_array_equal(there.accel, simulate(system, fs_hz=8000.0).accel)


def test_loading_a_file_twice_keeps_its_classes():
    first = load_effect_file(ROTOR_MODE)
    assert load_effect_file(ROTOR_MODE) == first


def test_rotor_mode_frequencies_match_the_slipping_system():
    (cls,) = load_effect_file(ROTOR_MODE)
    p = ModelParams()
    effect = cls(Je=0.12, ke=90000.0, ce=0.0)
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=200), [effect])
    assert system.coordinates == ("d", "r", "b", "t", "e")
    found = sorted(m.natural_frequency_hz for m in modes(system.J, 0 * system.C, system.K))
    for f in effect.slip_frequencies_hz(p):  # d and t held: within 1 % of the full system
        assert min(abs(g / f - 1) for g in found) < 0.01, (f, found)
    # the search starts put the upper slipping mode where the residual peaks
    for start in cls.search_starts(p, 160.0):
        assert cls(**start).slip_frequencies_hz(p)[1] == pytest.approx(160.0, rel=1e-9)


def test_rotor_mode_runs_on_the_exact_linear_path_and_changes_the_groan():
    (cls,) = load_effect_file(ROTOR_MODE)
    p = ModelParams(dt=200)
    plain = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), duration_s=0.6)
    extra = ModelSystem(
        p, CaseII(p.slip_line_force_n, gamma=300), [cls(Je=0.12, ke=90000.0)], duration_s=0.6
    )
    assert extra.linear_phases and not extra.state_effects
    a, b = simulate(plain, fs_hz=16000), simulate(extra, fs_hz=16000)
    assert b.quality["effects_path"] == "none"
    n = min(len(a.transitions), len(b.transitions))
    assert n > 10
    assert np.max(np.abs(a.transition_times()[:n] - b.transition_times()[:n])) > 1e-4


def test_rotor_mode_agrees_with_the_held_out_generators_independent_one():
    """tests/heldout writes its rotor_mode from the physics on its own (DOP853 with dense
    guards): Case I over 3 s, the same transitions to 1e-9 s and the same orbit."""
    from tests.heldout.forcing import case_i_force
    from tests.heldout.model import EnginePhase, Model
    from tests.heldout.solver import STICK, cycles, integrate

    (cls,) = load_effect_file(ROTOR_MODE)
    values = {"Je": 0.2, "ke": 80000.0, "ce": 1.0}
    model = Model({"dt": 400.0}, [{"name": "rotor_mode", **values}], engine=EnginePhase(24.0))
    force = case_i_force(model.slip_line_n, gamma_n=300.0, beta_per_s=50.0, length_s=1.5)
    y0 = model.rest_state(force(0.0), drive_torque_nm=float(model.drive_torque(0.0)))
    theirs = integrate(model, force, 0.0, y0, STICK, 3.0)[0].transitions
    system = ModelSystem(ModelParams(**model.params), force, [cls(**values)], duration_s=3.0)
    ours = simulate(system, fs_hz=48000.0).transitions
    assert len(ours) == len(theirs) > 50
    assert [t.kind for t in ours] == [t.kind for t in theirs]
    assert max(abs(a.time_s - b.time_s) for a, b in zip(ours, theirs, strict=True)) < 1e-8
    f_ours = 1 / np.median(np.diff(cycles(ours, 0.5, 1.5)[:, 0]))
    f_theirs = 1 / np.median(np.diff(cycles(theirs, 0.5, 1.5)[:, 0]))
    assert f_ours == pytest.approx(f_theirs, rel=1e-6)


def test_a_spawned_worker_that_cannot_load_an_effect_file_says_so(tmp_path, monkeypatch):
    """Where workers are spawned (no fork: macOS, Windows) a worker loads the user's effect
    file itself; a file gone from disk fails the task with the reason, not as "a worker
    process died" (the items go pickled, as to Dask)."""
    import multiprocessing

    from groanmeter.effects import registry
    from groanmeter.executors import ProcessExecutor, TaskLoadError

    monkeypatch.setattr(registry.EFFECTS, "_registered", dict(registry.EFFECTS._registered))
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    gone = tmp_path / "spawn_gone_effect.py"
    gone.write_text(ROTOR_MODE.read_text().replace('name = "rotor_mode"', 'name = "rotor_spawn"'))
    load_effect_file(gone)
    p = ModelParams(dt=200)
    effect = parse_effect("rotor_spawn:Je=0.12,ke=90000,ce=1.5")
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), [effect], duration_s=0.1)
    with ProcessExecutor(2) as executor:  # the file there: the same run as in this process
        (there,) = executor.map(simulate, [system])
    np.testing.assert_array_equal(there.accel, simulate(system).accel)
    gone.unlink()
    with ProcessExecutor(2) as executor:
        with pytest.raises(TaskLoadError, match=r"spawn_gone_effect.py: no such effect file"):
            list(executor.map(simulate, [system, system]))
    assert executor._pickled
