"""A batch on a Dask distributed.LocalCluster gives the same store (groanmeter[dask])."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_batch import assert_same_store

from groanmeter.cli.main import cli

distributed = pytest.importorskip("distributed")

SAMPLES = Path(__file__).resolve().parents[1] / "data-samples"


def test_scheduler_run_matches_local_run(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for name in ("groan-run.wav", "groan-run.json", "idle.wav", "idle.json"):
        shutil.copy(SAMPLES / name, data / name)
    (data / "broken.flac").write_bytes(b"fLaC but not really")
    local = CliRunner().invoke(
        cli, ["batch", str(data), "-o", str(tmp_path / "local.h5"), "-j", "1"]
    )
    assert local.exit_code == 1, local.output
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = CliRunner().invoke(
            cli,
            [
                "batch",
                str(data),
                "-o",
                str(tmp_path / "dask.h5"),
                "--scheduler",
                cluster.scheduler_address,
            ],
        )
    assert remote.exit_code == 1, remote.output
    assert "FAILED" in remote.output and "broken.flac" in remote.output
    assert_same_store(tmp_path / "local.h5", tmp_path / "dask.h5")


def test_unreachable_scheduler_is_one_line_error(tmp_path):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        result = CliRunner().invoke(
            cli,
            [
                "batch",
                str(SAMPLES / "idle.wav"),
                "-o",
                str(tmp_path / "c.h5"),
                "--scheduler",
                "tcp://127.0.0.1:9",
            ],
        )
    assert result.exit_code == 1
    assert "cannot connect to Dask scheduler" in result.output


def test_an_effect_from_a_users_file_runs_on_dask_workers():
    """Dask workers never import the user's effect file: the effect pickles as its file and
    the worker loads it (it was a known limit), giving the same simulation as here."""
    import numpy as np

    from groanmeter.effects.registry import load_effect_file, parse_effect
    from groanmeter.executors import DaskExecutor
    from groanmeter.model.forcing import CaseII
    from groanmeter.model.parameters import ModelParams
    from groanmeter.model.system import ModelSystem
    from groanmeter.sim import simulate

    load_effect_file(Path(__file__).resolve().parents[1] / "examples" / "rotor_mode.py")
    p = ModelParams(dt=200)
    effect = parse_effect("rotor_mode:Je=0.12,ke=90000,ce=1.5")
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), [effect], duration_s=0.3)
    here = simulate(system)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with DaskExecutor(cluster.scheduler_address) as executor:
            (there,) = executor.map(simulate, [system])
    assert len(here.transitions) > 5
    np.testing.assert_array_equal(there.accel, here.accel)


def test_a_worker_that_cannot_load_its_task_is_a_one_line_error_not_a_hang(tmp_path, monkeypatch):
    """The effect file is gone by the time the worker loads it: the map raises, naming the
    file (Dask drops the worker's connection on such a failure and the run hung)."""
    from groanmeter.effects import registry

    # this process keeps the module: its effect must not stay registered for later tests
    monkeypatch.setattr(registry.EFFECTS, "_registered", dict(registry.EFFECTS._registered))
    from groanmeter.effects.registry import load_effect_file, parse_effect
    from groanmeter.executors import DaskExecutor, TaskLoadError
    from groanmeter.model.forcing import CaseII
    from groanmeter.model.parameters import ModelParams
    from groanmeter.model.system import ModelSystem
    from groanmeter.sim import simulate

    gone = tmp_path / "gone_effect.py"
    source = (Path(__file__).resolve().parents[1] / "examples" / "rotor_mode.py").read_text()
    gone.write_text(source.replace('name = "rotor_mode"', 'name = "rotor_mode_gone"'))
    load_effect_file(gone)
    gone.unlink()
    p = ModelParams(dt=200)
    effect = parse_effect("rotor_mode_gone")
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=300), [effect], duration_s=0.1)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with DaskExecutor(cluster.scheduler_address) as executor:
            with pytest.raises(TaskLoadError, match="gone_effect.py: no such effect file"):
                list(executor.map(simulate, [system]))
