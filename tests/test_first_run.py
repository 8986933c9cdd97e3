"""The fast solver's kernels: one specialization each, compiled once, and timed apart.

``benchmarks/first_run_bench.py`` measures the first run after installing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import pytest
from test_effect_registry import EXAMPLE

from groanmeter.effects.registry import load_effect_file, parse_effect
from groanmeter.model.forcing import CaseI, CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate
from groanmeter.sim.fast import load_kernels


def _system(effects=(), case="II", duration_s=0.3):
    p = ModelParams().replace(dt=200.0 if case == "II" else 600.0)
    forcing = CaseII(p.slip_line_force_n) if case == "II" else CaseI(p.slip_line_force_n)
    return ModelSystem(
        p, forcing, effects=[parse_effect(e) for e in effects], duration_s=duration_s
    )


def test_every_kernel_has_one_specialization_whatever_the_effects():
    load_effect_file(EXAMPLE)  # a Python-hook effect: the uncompiled march calls the kernels too
    runs = [(), ("stribeck", "backlash"), ("caliper_mode", "pad_viscous"), ("pad_temperature",)]
    for effects in runs:
        for fs_hz in (48000.0, 3000.0):
            simulate(_system(effects), fs_hz=fs_hz)
    simulate(_system(case="I", duration_s=0.05), fs_hz=8000.0, substeps=3)
    from groanmeter.sim import _kernels

    dispatchers = {
        name: obj
        for name, obj in vars(_kernels).items()
        if isinstance(obj, numba.core.registry.CPUDispatcher)
    }
    assert {"march", "series", "effect_forces", "expm_small"} <= set(dispatchers)
    assert {name: len(d.signatures) for name, d in dispatchers.items()} == dict.fromkeys(
        dispatchers, 1
    )


def test_wall_time_excludes_the_kernel_set_up():
    load_kernels()
    result = simulate(_system(duration_s=0.05), fs_hz=8000.0)
    assert result.quality["kernel_setup_s"] == 0.0  # already loaded in this process
    assert result.wall_time_s > 0


@pytest.mark.slow
def test_first_run_says_once_that_it_compiles_and_times_it_apart(tmp_path):
    """A fresh numba cache, as after installing: compile once, say so, report it separately."""
    command = [sys.executable, "-m", "groanmeter", "simulate", "--case", "I", "--duration",
               "0.02", "--json"]  # fmt: skip
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    assert first.stderr.count("compiling the fast solver's kernels") == 1
    assert "compiling" not in second.stderr
    run1, run2 = json.loads(first.stdout), json.loads(second.stdout)
    assert run1["wall_time_s"] < 0.5 < run1["kernel_setup_s"]  # a 0.02 s run, not the compile
    assert run2["kernel_setup_s"] < run1["kernel_setup_s"] / 3  # loaded from the cache
