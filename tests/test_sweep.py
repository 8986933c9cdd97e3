"""Parameter sweeps: Case II motion types and stick-slip frequencies, parallel == serial, CLI."""

import numpy as np
import pytest

from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ForcingSpec, ModelSpec
from groanmeter.model.system import ModelSystem
from groanmeter.sim.sweep import MOTION_CODES, SweepSpec, parse_values, run_sweep

GAMMAS = [30.0, 80.0, 200.0, 300.0, 700.0]


def paper(case="II", *, effects=(), duration_s=None, **forcing):
    """The SweepSpec of the paper's model under a Case I/II forcing, at the CLI's 8 kHz."""
    model = ModelSpec.load(
        forcing=ForcingSpec.create(case, **forcing),
        effects=effects,
        fs_hz=8000.0,
        duration_s=duration_s,
    )
    return SweepSpec(model)


@pytest.fixture(scope="module")
def case_ii_map():
    """Case II (tau 0.4 s, dt 200), 2 s per point so the orbits have settled."""
    return run_sweep(paper("II", duration_s=2.0), {"gamma": GAMMAS}, jobs=1)


def test_case_ii_regimes(case_ii_map):
    motion = dict(zip(GAMMAS, case_ii_map.motion, strict=True))
    freq = dict(zip(GAMMAS, case_ii_map.frequency_hz, strict=True))
    assert motion[30.0] == motion[80.0] == motion[200.0] == motion[300.0] == "stick-slip"
    assert motion[700.0] == "steady sliding"  # docs/model.md section 3.5: sliding from about 600 N
    assert np.isnan(freq[700.0])
    # docs/model.md section 3.5: orbits near 38 Hz for gamma <= 100 N ...
    assert 35.0 < freq[30.0] < 40.0 and 35.0 < freq[80.0] < 40.0
    # ... and 85-93 Hz higher up (the fast orbit of the brake mode)
    assert 85.0 < freq[300.0] < 94.0
    # at 200 N the grazing breakaways lead to a third, slower orbit (~31 Hz), see docs
    assert 28.0 < freq[200.0] < 34.0
    assert set(case_ii_map.stick_phases_per_period[:4]) == {1}
    assert case_ii_map.slip_rate_hz[-1] == 0.0  # no slip onset in the sliding window


def test_parallel_equals_serial(case_ii_map):
    parallel = run_sweep(paper("II", duration_s=2.0), {"gamma": GAMMAS}, jobs=2)
    assert parallel.jobs == 2
    assert list(parallel.motion) == list(case_ii_map.motion)
    np.testing.assert_array_equal(parallel.frequency_hz, case_ii_map.frequency_hz)
    for a, b in zip(parallel.transitions, case_ii_map.transitions, strict=True):
        np.testing.assert_array_equal(a, b)


def test_two_parameter_grid_and_progress(tmp_path):
    calls = []
    result = run_sweep(
        paper("II", duration_s=1.0),
        {"gamma": [50.0, 700.0], "tau": [0.1, 0.2, 0.3]},
        jobs=1,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert result.shape == (2, 3)
    assert calls[-1] == (6, 6) and len(calls) == 6
    assert (result.motion[1] == "steady sliding").all()
    assert (result.motion[0] != "steady sliding").all()
    assert result.motion_codes.dtype == np.int8
    assert result.motion_codes[1, 0] == MOTION_CODES["steady sliding"]
    from groanmeter.plots.sweep_map import plot_sweep_map

    out = plot_sweep_map(result, tmp_path / "map.svg")
    assert b"steady sliding" in out.read_bytes()  # the legend names the types present


def test_every_kind_of_parameter_reaches_the_model():
    spec = paper("II", effects=("stribeck",))
    system = spec.build({"mu_k": 0.35, "tau": 0.2, "stribeck.vs": 0.1, "kb": 60000.0})
    assert system.params.mu_k == 0.35 and system.params.kb == 60000.0
    assert system.params.dt == 200.0  # the paper's Case II damping unless given
    assert system.forcing.tau_s == 0.2
    (stribeck,) = system.effects
    assert stribeck.vs == 0.1
    added = paper("II").build({"pad_viscous.c_v": 5.0})
    assert [e.name for e in added.effects] == ["pad_viscous"]
    beta = paper("II").build({"beta": 10.0})
    assert beta.forcing.beta == pytest.approx(10.0)
    case_i = paper("I").build({"L": 1.5, "gamma": 250.0})
    assert case_i.forcing.length_s == 1.5 and case_i.params.dt == 600.0


def test_bad_sweep_parameters():
    with pytest.raises(ModelError, match="unknown sweep parameter 'foo'"):
        run_sweep(paper(), {"foo": [1.0]})
    with pytest.raises(ModelError, match="tau or beta, not both"):
        run_sweep(paper(), {"tau": [0.2], "beta": [3.0]})
    with pytest.raises(ModelError, match="jobs"):
        run_sweep(paper(duration_s=0.1), {"gamma": [10.0]}, jobs=0)
    with pytest.raises(ModelError, match="unknown sweep parameter 'length_s' for case II"):
        paper("II").build({"length_s": 1.0})
    with pytest.raises(ModelError, match="measured .* cannot be swept"):
        SweepSpec(ModelSpec.load(forcing=ForcingSpec.tabulated(_table())))
    with pytest.raises(ModelError, match="needs a forcing"):
        SweepSpec(ModelSpec())


def _table():
    from groanmeter.model.forcing import Tabulated

    return Tabulated(np.array([0.0, 1.0]), np.array([1000.0, 1000.0]))


def test_a_swept_value_replaces_the_base_value_it_stands_for():
    """The base Case II forcing holds tau_s; sweeping beta (or Case I delay) replaces it."""
    beta = paper("II", tau=0.2).build({"beta": 3.0})
    assert beta.forcing.beta == pytest.approx(3.0)
    delay = paper("I", beta=20.0).build({"delay_s": 0.5, "eps": 0.9})
    assert delay.forcing.beta == 20.0 and delay.forcing.eps == 0.9
    assert delay.forcing.delay_s == pytest.approx(0.5)  # from the point's eps, set first


def test_parse_values():
    np.testing.assert_allclose(parse_values("20:600:30"), np.arange(20, 601, 30))
    np.testing.assert_allclose(parse_values("0:1:0.25"), [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(parse_values("0.1, 0.4"), [0.1, 0.4])
    for bad in ("1:0:1", "a,b", "1:2:0", ","):
        with pytest.raises(ModelError):
            parse_values(bad)


def factory(values):
    """A module-level (picklable) system factory for run_sweep."""
    p = ModelParams(dt=200.0)
    return ModelSystem(p, CaseII(p.slip_line_force_n, gamma=values["g"]), duration_s=1.0)


def test_factory_spec_in_processes():
    result = run_sweep(factory, {"g": [30.0, 700.0]}, jobs=2)
    assert list(result.motion)[1] == "steady sliding"
    assert result.transitions[0].size > 4


# -- the command ----------------------------------------------------------------------------


def test_cli_json_png_and_hdf5(tmp_path):
    import json

    import h5py
    from click.testing import CliRunner

    from groanmeter.cli.main import cli

    out, data = tmp_path / "map.png", tmp_path / "map.h5"
    args = ["sweep", "--case", "II", "--vary", "gamma=30,700", "--duration", "1.2"]
    args += ["--jobs", "2", "-o", str(out), "--data", str(data), "--json"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert payload["units"] == {"gamma": "N"}
    motions = [p["motion"] for p in payload["points"]]
    assert motions == ["stick-slip", "steady sliding"]
    assert 35 < payload["points"][0]["frequency_hz"] < 40
    assert payload["points"][1]["frequency_hz"] is None  # NaN -> null
    assert out.read_bytes()[:4] == b"\x89PNG"
    with h5py.File(data) as h5:
        np.testing.assert_array_equal(h5["axes/gamma"][()], [30.0, 700.0])
        assert list(h5["motion_code"][()]) == [MOTION_CODES[m] for m in motions]
        offsets = h5["transition_offsets"][()]
        assert (
            offsets[-1]
            == len(h5["transitions"])
            == sum(p["transitions"] for p in payload["points"])
        )
        assert json.loads(h5.attrs["spec"])["case"] == "II"


def test_cli_table_and_errors(tmp_path):
    from click.testing import CliRunner

    from groanmeter.cli.main import cli

    runner = CliRunner()
    ok = runner.invoke(cli, ["sweep", "--case", "II", "--gamma", "30", "--vary", "mu_k=0.3,0.4",
                             "--set", "kb=60000", "--jobs", "1"])  # fmt: skip
    assert ok.exit_code == 0, ok.output
    lines = ok.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["mu_k", "motion"]
    assert len(lines) == 3
    assert all(line.split()[1] == "stick-slip" for line in lines[1:])
    tabulated = runner.invoke(cli, ["sweep", "--vary", "mu_k=0.3", "--force-from", "nofile.csv"])
    assert tabulated.exit_code != 0
    bad_name = runner.invoke(cli, ["sweep", "--vary", "foo=1,2", "-o", str(tmp_path / "x.png")])
    assert bad_name.exit_code == 1
    assert "unknown sweep parameter 'foo'" in bad_name.output
    assert not (tmp_path / "x.png").exists()
    bad_range = runner.invoke(cli, ["sweep", "--vary", "gamma=5:1:1"])
    assert bad_range.exit_code == 2
    bad_jobs = runner.invoke(cli, ["sweep", "--vary", "gamma=5", "--jobs", "0"])
    assert bad_jobs.exit_code == 2
    three = runner.invoke(cli, ["sweep", "--case", "II", "--vary", "gamma=30", "--vary", "tau=0.4",
                                "--vary", "mu_k=0.4", "--duration", "0.2", "-o",
                                str(tmp_path / "m.png")])  # fmt: skip
    assert three.exit_code == 2 and "1 or 2 swept parameters" in three.output


def _sweep_model_file(tmp_path, text: str, vary: str):
    """(invoke, args) of ``sweep --params FILE --vary VARY --json`` on a model file: invoke(*more)
    runs it (with more options) and returns the JSON spec."""
    import json

    from click.testing import CliRunner

    from groanmeter.cli.main import cli

    model = tmp_path / "model.toml"
    model.write_text(text)
    args = ["sweep", "--params", str(model), "--vary", vary, "--jobs", "1", "--json"]

    def invoke(*more: str):
        result = CliRunner().invoke(cli, [*args, *more])
        assert result.exit_code == 0, result.output
        return json.loads(result.stdout)["spec"]

    return invoke, args


def test_cli_sweeps_the_model_file_and_a_value_standing_for_another(tmp_path):
    """--params runs its [forcing] and [simulation] (as simulate does); --vary beta on Case II
    replaces the base tau (the sweep refused it: 'takes tau or beta, not both')."""
    from click.testing import CliRunner

    from groanmeter.cli.main import cli

    invoke, args = _sweep_model_file(
        tmp_path,
        '[model]\nmu_k = 0.38\n[forcing]\nkind = "case_II"\ngamma = 30.0\n'
        "[simulation]\nduration_s = 0.5\n",
        "beta=3,10",
    )
    spec = invoke()
    assert spec["case"] == "II" and spec["forcing"]["gamma"] == 30.0
    assert spec["params"]["mu_k"] == 0.38 and spec["params"]["dt"] == 200.0
    assert spec["duration_s"] == 0.5 and spec["fs_hz"] == 8000.0
    both = CliRunner().invoke(cli, [*args[:3], "--vary", "beta=3", "--vary", "tau=0.2"])
    assert both.exit_code == 1 and "sweep beta or tau, not both" in both.output


def test_cli_sweep_takes_the_model_files_sample_rate_and_solver_unless_given(tmp_path):
    """A model file's [simulation] fs_hz and solver set every point (sweep held 8 kHz and
    the fast solver whatever the file said); --fs and --solver still override it."""
    invoke, _ = _sweep_model_file(
        tmp_path,
        '[forcing]\nkind = "case_II"\ngamma = 30.0\n'
        '[simulation]\nduration_s = 0.05\nfs_hz = 4000.0\nsolver = "paper-rk23"\n',
        "gamma=30",
    )
    spec = invoke()
    assert spec["fs_hz"] == 4000.0 and spec["solver"] == "paper-rk23"
    spec = invoke("--fs", "2000", "--solver", "fast")
    assert spec["fs_hz"] == 2000.0 and spec["solver"] == "fast"
