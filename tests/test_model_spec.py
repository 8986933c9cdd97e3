"""model.spec: ModelSpec and ForcingSpec - load precedence, values by name, forcing aliases,
the parameter file round trip, one-line errors naming the file, limits, and the CLI
builder's known (fixed) names."""

import math

import numpy as np
import pytest

from groanmeter.cli.model_options import spec_from_options
from groanmeter.effects.registry import get_effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI, CaseII, Constant
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import (
    CASE_DT,
    CASE_I_TAIL_S,
    DEFAULT_DT,
    FORCING_DEFAULTS,
    ForcingSpec,
    ModelSpec,
)


def _write(tmp_path, text, name="model.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- load precedence ------------------------------------------------------------------
def test_defaults_take_dt_from_the_forcing_kind():
    assert ModelSpec.load().params == ModelParams(dt=DEFAULT_DT)
    assert ModelSpec().params.dt == DEFAULT_DT == 200.0
    case_i = ModelSpec.load(forcing=ForcingSpec.create("case_I"))
    case_ii = ModelSpec.load(forcing=ForcingSpec.create("case_II"))
    assert (case_i.params.dt, case_ii.params.dt) == (CASE_DT["case_I"], CASE_DT["case_II"])
    assert case_i.params.dt == 600.0
    # default_dt applies without a forcing kind that has its own
    assert ModelSpec.load(default_dt=350.0).params.dt == 350.0
    assert ModelSpec.load(default_dt=350.0, forcing=ForcingSpec.create("I")).params.dt == 600.0
    # everything else at the paper's values
    assert case_i.params.replace(dt=DEFAULT_DT) == ModelParams(dt=DEFAULT_DT)


def test_file_overrides_the_defaults_and_values_override_the_file(tmp_path):
    path = _write(
        tmp_path,
        "[model]\nmu_k = 0.41\ndt = 450.0\nkb = 61000.0\n\n[effects.stribeck]\nvs = 0.04\n\n"
        '[forcing]\nkind = "case_I"\ngamma = 250.0\n\n[simulation]\nfs_hz = 16000.0\n'
        'solver = "paper-rk23"\nduration_s = 1.5\n',
    )
    from_file = ModelSpec.load(params_file=path)
    # the file's dt beats Case I's 600, its other values beat the defaults
    assert from_file.params == ModelParams(dt=450.0, mu_k=0.41, kb=61000.0)
    assert from_file.effects == (get_effect("stribeck")(vs=0.04),)
    assert from_file.forcing == ForcingSpec.create("case_I", gamma=250.0)
    assert (from_file.fs_hz, from_file.solver, from_file.duration_s) == (16000.0, "paper-rk23", 1.5)
    given = ModelSpec.load(
        params_file=path,
        values={"mu_k": 0.38, "stribeck.delta": 0.5, "forcing.gamma": 200.0},
        effects=["pad_viscous:c_v=3"],
        forcing=None,
        fs_hz=24000.0,
        substeps=2,
    )
    assert given.params == ModelParams(dt=450.0, mu_k=0.38, kb=61000.0)
    # stribeck keeps the file's vs and takes the value's delta
    stribeck = get_effect("stribeck")(vs=0.04, delta=0.5)
    assert given.effects == (stribeck, get_effect("pad_viscous")(c_v=3.0))
    assert given.forcing.values["gamma"] == 200.0 and given.forcing.kind == "case_I"
    assert (given.fs_hz, given.substeps, given.solver) == (24000.0, 2, "paper-rk23")
    # a forcing given here replaces the file's (and takes its dt only without the file's)
    override = ModelSpec.load(params_file=path, forcing=ForcingSpec.create("constant", force_n=900))
    assert override.forcing.kind == "constant" and override.params.dt == 450.0


def test_an_effect_given_beats_the_files_table_of_the_same_effect(tmp_path):
    path = _write(tmp_path, "[effects.stribeck]\nvs = 0.04\ndelta = 0.8\n")
    spec = ModelSpec.load(params_file=path, effects=["stribeck:vs=0.1"])
    (effect,) = spec.effects
    assert effect == get_effect("stribeck")(vs=0.1)  # the given effect whole, delta default


def test_a_flat_file_is_the_model_table(tmp_path):
    path = _write(tmp_path, "mu_k = 0.39\nkt = 21000.0\n")
    assert ModelSpec.from_toml(path).params == ModelParams(dt=DEFAULT_DT, mu_k=0.39, kt=21000.0)


# -- values by name ---------------------------------------------------------------------
def test_with_values_changes_model_effect_and_forcing_values():
    stribeck = get_effect("stribeck")
    spec = ModelSpec(effects=(stribeck(vs=0.05),), forcing=ForcingSpec.create("case_II"))
    changed = spec.with_values({"mu_k": 0.38, "stribeck.vs": 0.02, "forcing.gamma": 150.0})
    assert changed.params == spec.params.replace(mu_k=0.38)
    assert changed.effects == (stribeck(vs=0.02, delta=stribeck().values["delta"]),)
    assert changed.forcing == ForcingSpec.create("case_II", gamma=150.0)
    assert changed.value("mu_k") == 0.38 and changed.value("stribeck.vs") == 0.02
    assert changed.value("forcing.gamma") == 150.0 and changed.value("forcing.tau_s") == 0.4
    # the original is unchanged (frozen values)
    assert spec.params.mu_k == 0.4 and spec.effects[0].values["vs"] == 0.05
    # the forcing takes its aliases by name too: Case II beta sets tau_s
    assert spec.with_values({"forcing.beta": 10.0}).value("forcing.tau_s") == pytest.approx(
        math.atanh(0.995) / 10.0
    )


def test_an_effect_named_in_values_but_absent_is_added_with_its_defaults():
    spec = ModelSpec(effects=(get_effect("pad_viscous")(),))
    added = spec.with_values({"caliper_mode.kc": 30000.0})
    mode = get_effect("caliper_mode")
    assert [e.name for e in added.effects] == ["pad_viscous", "caliper_mode"]
    assert added.effects[1] == mode(kc=30000.0)
    assert added.effects[1].values["Jc"] == mode().values["Jc"]
    loaded = ModelSpec.load(values={"stribeck.vs": 0.03})
    assert loaded.effects == (get_effect("stribeck")(vs=0.03),)


def test_unknown_names_are_model_errors():
    spec = ModelSpec()
    with pytest.raises(ModelError, match="unknown model parameter"):
        spec.with_values({"mu_x": 0.3})
    with pytest.raises(ModelError, match="no forcing to set it on"):
        spec.with_values({"forcing.gamma": 100.0})
    with pytest.raises(ModelError, match="unknown effect 'nosuch'"):
        spec.with_values({"nosuch.x": 1.0})
    with pytest.raises(ModelError, match="has no parameter"):
        spec.with_values({"stribeck.nope": 1.0})
    with pytest.raises(ModelError, match="unknown model value 'stribeck.vs'"):
        spec.value("stribeck.vs")  # not in this spec
    with pytest.raises(ModelError, match="forcing.gamma"):
        ModelSpec(forcing=ForcingSpec.create("case_I")).value("forcing.tau_s")  # an alias


# -- forcing --------------------------------------------------------------------------
def test_case_i_aliases_set_the_length_and_the_slope():
    slip = ModelParams().slip_line_force_n
    plain = ForcingSpec.create("case_I", beta=40.0, length_s=1.5)
    assert plain.values == {**FORCING_DEFAULTS["case_I"], "beta": 40.0, "length_s": 1.5}
    # L is the length
    assert ForcingSpec.create("I", beta=40.0, L=1.5) == plain
    # delay_s is the hold alpha: the built Case I holds exactly that long
    held = ForcingSpec.create("case_I", beta=40.0, delay_s=0.7)
    built = held.build(slip)
    assert isinstance(built, CaseI) and built.delay_s == pytest.approx(0.7, abs=1e-12)
    assert built.slip_line == slip and built.beta == 40.0
    # tau_s is the ramp time: beta = atanh(eps) / tau
    ramp = ForcingSpec.create("case_I", tau_s=0.1, eps=0.95)
    assert ramp.values["beta"] == pytest.approx(math.atanh(0.95) / 0.1)
    assert ramp.build(slip).tau_s == pytest.approx(0.1)
    assert ForcingSpec.create("case_I").default_duration_s() == 2.0 + CASE_I_TAIL_S
    with pytest.raises(ModelError, match="give L or length_s, not both"):
        ForcingSpec.create("case_I", L=1.0, length_s=1.2)
    with pytest.raises(ModelError, match="give tau_s or beta, not both"):
        ForcingSpec.create("case_I", tau_s=0.1, beta=20.0)


def test_case_ii_aliases_set_the_fall_time():
    slip = 1000.0
    by_beta = ForcingSpec.create("II", gamma=120.0, beta=10.0)
    assert by_beta.values == {"gamma": 120.0, "tau_s": math.atanh(0.995) / 10.0, "offset_n": 10.0}
    assert by_beta.build(slip) == CaseII(slip, gamma=120.0, tau_s=math.atanh(0.995) / 10.0)
    assert by_beta.build(slip).beta == pytest.approx(10.0)
    assert ForcingSpec.create("case_ii", tau=0.3) == ForcingSpec.create("case_II", tau_s=0.3)
    assert ForcingSpec.create("constant", force_n=800.0).build(slip) == Constant(800.0)


@pytest.mark.parametrize(
    "kind, values, message",
    [
        ("case_III", {}, "unknown forcing kind 'case_III'"),
        ("case_I", {"tau_h": 1.0}, "unknown value(s) tau_h; it takes"),
        ("case_II", {"length_s": 1.0}, "unknown value(s) length_s"),
        ("constant", {}, "constant needs force_n"),
        ("tabulated", {}, "made from its table"),
        ("case_I", {"gamma": -5.0}, "gamma > 0"),
        ("case_II", {"beta": 0.0}, "beta=0 must be a finite number > 0"),
        ("case_I", {"length_s": 0.01}, "shorter than its ramps allow"),
    ],
)
def test_bad_forcing_values_are_model_errors(kind, values, message):
    with pytest.raises(ModelError) as info:
        ForcingSpec.create(kind, **values)
    assert message in str(info.value) and "\n" not in str(info.value)


# -- the parameter file ----------------------------------------------------------------
def test_a_spec_survives_its_parameter_file(tmp_path):
    spec = ModelSpec(
        params=ModelParams(dt=321.5, mu_k=0.3712345678901234, kb=61234.5, Td=80.1),
        effects=(get_effect("stribeck")(vs=0.031, delta=0.77), get_effect("caliper_mode")(kc=3e4)),
        forcing=ForcingSpec.create("case_II", gamma=123.456, tau_s=0.3, offset_n=150.0),
        solver="paper-rk45",
        fs_hz=16000.0,
        substeps=3,
        duration_s=1.6,
    )
    path = _write(tmp_path, spec.to_toml(comment="a test\nof two lines"))
    assert path.read_text().startswith("# a test\n# of two lines\n")
    assert ModelSpec.from_toml(path) == spec
    # and one without forcing or duration, Case I, constant
    for other in (
        ModelSpec(),
        ModelSpec(forcing=ForcingSpec.create("case_I", delay_s=0.4), params=ModelParams(dt=600)),
        ModelSpec(forcing=ForcingSpec.create("constant", force_n=950.0), duration_s=0.5),
    ):
        assert ModelSpec.from_toml(_write(tmp_path, other.to_toml(), "other.toml")) == other


def test_a_tabulated_forcing_is_not_written_to_a_parameter_file():
    from groanmeter.model.forcing import Tabulated

    table = Tabulated(np.array([0.0, 1.0]), np.array([900.0, 800.0]), source="test")
    spec = ModelSpec(forcing=ForcingSpec.tabulated(table))
    assert spec.simulated_duration_s == 1.0 and spec.built_forcing() is table
    with pytest.raises(ModelError, match="cannot be written to a parameter file"):
        spec.to_toml()


@pytest.mark.parametrize(
    "text, message",
    [
        ("[bogus]\nx = 1\n", "unknown table(s) [bogus]; known: effects, forcing, model"),
        ("[model]\nmu_k = 0.4\nbogus = 1.0\n", "unknown model parameter(s) bogus"),
        ("[model]\nmu_k = 0.4\n[effects.no_such]\nx = 1.0\n", "unknown effect 'no_such'"),
        ("[effects.stribeck]\nnope = 1.0\n", "effect 'stribeck' has no parameter(s) nope"),
        ("[effects]\nstribeck = 1.0\n", "[effects.stribeck] must be a table"),
        ("[simulation]\nfs = 16000.0\n", "[simulation] has unknown key(s) fs"),
        ("[forcing]\ngamma = 100.0\n", "[forcing] needs kind"),
        ('[forcing]\nkind = "case_I"\nL = 1.0\nlength_s = 2.0\n', "give L or length_s"),
        ("[simulation]\nduration_s = 0.0\n", "duration 0 s must be a finite"),
        ('[simulation]\nsolver = "euler"\n', "unknown solver 'euler'"),
        ("fs_hz = 16000.0\n[model]\nmu_k = 0.4\n", "fs_hz"),  # a key outside every table
        ("[model\n", "unreadable parameter file"),
        # a value of the wrong TOML type: named, not a traceback from float()
        ('[model]\nmu_k = "0.4"\n', "[model] mu_k = '0.4' is not a number"),
        ("mu_k = [0.4]\n", "mu_k = [0.4] is not a number"),
        ("[model]\nmu_k = true\n", "[model] mu_k = True is not a number"),
        ('[forcing]\nkind = "case_I"\ngamma = "x"\n', "[forcing] gamma = 'x' is not a number"),
        ('[effects.stribeck]\nvs = "x"\n', "[effects.stribeck] vs = 'x' is not a number"),
        ('[simulation]\nfs_hz = "16k"\n', "[simulation] fs_hz = '16k' is not a number"),
        ("[simulation]\nsubsteps = 1.5\n", "[simulation] substeps = 1.5 is not whole"),
        ('[plugins]\neffect_files = "x.py"\n', "effect_files = 'x.py' is not a list of file"),
    ],
)
def test_a_bad_parameter_file_is_one_model_error_naming_the_file(tmp_path, text, message):
    path = _write(tmp_path, text, "bad.toml")
    with pytest.raises(ModelError) as info:
        ModelSpec.from_toml(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and text.count(str(path)) == 1
    assert message in text and "\n" not in text


def test_a_missing_parameter_file_is_named(tmp_path):
    with pytest.raises(ModelError, match=r"missing.toml: no such parameter file"):
        ModelSpec.from_toml(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"fs_hz": 0.0}, "sample rate 0 Hz"),
        ({"fs_hz": math.nan}, "sample rate nan Hz"),
        ({"duration_s": 0.0}, "duration 0 s"),
        ({"duration_s": math.inf}, "duration inf s"),
        ({"substeps": 0}, "substeps=0"),
        ({"substeps": 1.5}, "substeps=1.5"),
        ({"solver": "rk4"}, "unknown solver 'rk4'"),
    ],
)
def test_limits_of_the_simulation_settings(kw, message):
    with pytest.raises(ModelError, match=message.replace("(", r"\(")):
        ModelSpec(**kw)


def test_effects_once_and_a_duration_to_simulate():
    with pytest.raises(ModelError, match="an effect is named twice"):
        ModelSpec(effects=(get_effect("stribeck")(), get_effect("stribeck")(vs=0.1)))
    with pytest.raises(ModelError, match="needs a duration"):
        _ = ModelSpec().simulated_duration_s


def test_system_builds_the_forcing_on_the_models_slip_line():
    spec = ModelSpec(params=ModelParams(dt=200.0, mu_s=0.55), forcing=ForcingSpec.create("II"))
    system = spec.system()
    assert system.forcing == CaseII(spec.params.slip_line_force_n)
    assert system.forcing.slip_line == pytest.approx(76.8 / (0.12 * 0.55))
    assert system.duration_s == 2.0


# -- the CLI builder -------------------------------------------------------------------
def _opts(**kw):
    base = {
        "params_file": None,
        "param_sets": {},
        "param_flags": {},
        "effect_specs": (),
        "effect_files": (),
        "solver": None,
        "fs_hz": None,
        "substeps": None,
        "duration_s": None,
    }
    return {**base, **kw}


def test_the_cli_builder_names_what_the_user_fixed(tmp_path):
    path = _write(tmp_path, "[model]\nmu_k = 0.41\nkb = 61000.0\n[effects.stribeck]\nvs = 0.04\n")
    opts = _opts(
        params_file=str(path),
        param_sets={"dt": 500.0, "kt": 20000.0, "stribeck.delta": 0.5},
        param_flags={"kt": 21000.0},
    )
    spec, fixed = spec_from_options(opts, default_fs_hz=16000.0, forcing=False)
    # the file's [model] values, --set and the flags: not calibrated
    assert fixed == ["dt", "kb", "kt", "mu_k", "stribeck.delta"]
    # precedence: file < --set < one-parameter flag
    assert spec.params == ModelParams(dt=500.0, mu_k=0.41, kb=61000.0, kt=21000.0)
    assert spec.effects == (get_effect("stribeck")(vs=0.04, delta=0.5),)
    assert spec.fs_hz == 16000.0 and spec.forcing is None
    # nothing given: nothing fixed, the paper's model at the command's sample rate
    plain, none = spec_from_options(_opts(), default_fs_hz=16000.0, forcing=False)
    assert none == [] and plain == ModelSpec(fs_hz=16000.0)


def test_the_cli_builder_takes_the_forcing_options(tmp_path):
    opts = _opts(case="I", gamma=250.0, beta=None, length_s=None, delay_s=0.5, eps=None)
    opts.update(tau_s=None, force_n=None, force_from=None)
    spec, fixed = spec_from_options(opts)
    assert spec.forcing == ForcingSpec.create("case_I", gamma=250.0, delay_s=0.5)
    assert spec.params.dt == 600.0 and fixed == [] and spec.fs_hz == 48000.0
    # a file's [forcing] and [simulation] hold unless an option is given
    path = _write(
        tmp_path, '[forcing]\nkind = "case_II"\ngamma = 90.0\n[simulation]\nfs_hz = 16000.0\n'
    )
    none = {k: None for k in ("case", "gamma", "beta", "length_s", "delay_s", "eps", "tau_s")}
    opts = _opts(params_file=str(path), **none, force_n=None, force_from=None)
    spec, _ = spec_from_options(opts)
    assert spec.forcing == ForcingSpec.create("case_II", gamma=90.0) and spec.fs_hz == 16000.0
    spec, _ = spec_from_options({**opts, "gamma": 150.0, "case": "II", "fs_hz": 8000.0})
    assert spec.forcing.values["gamma"] == 150.0 and spec.fs_hz == 8000.0
