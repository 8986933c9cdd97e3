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
