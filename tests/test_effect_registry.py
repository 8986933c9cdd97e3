"""The effect registry: built-ins, user files and entry points under one case-insensitive name."""

from __future__ import annotations

import importlib.metadata
import json
import sys
import textwrap
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.effects import registry
from groanmeter.effects.base import Effect
from groanmeter.effects.caliper_mode import CaliperMode
from groanmeter.effects.registry import (
    ENTRY_POINT_GROUP,
    available_effects,
    get_effect,
    load_effect_file,
    parse_effect,
)
from groanmeter.errors import ModelError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_effect.py"

PLUGIN_SOURCE = textwrap.dedent(
    '''
    """A tiny installed plug-in effect for the registry tests."""

    from groanmeter.effects.base import Effect, EffectParam


    class RotorRunout(Effect):
        """Normal force modulated once per wheel revolution by rotor thickness variation."""

        name = "{name}"
        parameters = {{"depth": EffectParam(0.02, 0.0, 0.2, "-", "relative force modulation")}}
        signature = "a slow modulation of the groan level at the wheel rotation rate"

        def normal_force(self, time_s, force_n):
            """Fn (N) times (1 + depth sin(2 pi t / 2 s))."""
            import numpy as np

            return force_n * (1.0 + self.depth * np.sin(np.pi * time_s))
    '''
)


@pytest.fixture
def clean_user_registry(monkeypatch):
    """Isolate the user-file registry so one test's files do not leak into another."""
    monkeypatch.setattr(registry.EFFECTS, "_registered", {})


@pytest.fixture(autouse=True)
def rescan_entry_points():
    """Plug-ins installed by a test are found by a fresh scan, and gone after it."""
    registry.EFFECTS.refresh()
    yield
    registry.EFFECTS.refresh()


def _install_plugin(root: Path, name: str, monkeypatch, value: str | None = None) -> None:
    """A minimal installed distribution in ``root`` with one ``groanmeter.effects`` entry point."""
    module = f"{name}_plugin"
    (root / f"{module}.py").write_text(PLUGIN_SOURCE.format(name=name))
    info = root / f"{module}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 1.0\n")
    target = value or f"{module}:RotorRunout"
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{name} = {target}\n")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.delitem(sys.modules, module, raising=False)
    registry.EFFECTS.refresh()  # installed into a running interpreter


def test_lookup_is_case_insensitive():
    assert get_effect("caliper_mode") is CaliperMode
    assert get_effect("Caliper_Mode") is CaliperMode
    assert get_effect("  CALIPER_MODE ") is CaliperMode
    assert type(parse_effect("CALIPER_MODE:kc=60000")) is CaliperMode


def test_unknown_name_lists_the_choices():
    with pytest.raises(ModelError) as info:
        get_effect("flux_capacitor")
    message = str(info.value)
    assert "flux_capacitor" in message
    for name in ("caliper_mode", "hydraulic_lag", "torque_ripple"):
        assert name in message


def test_parse_effect_reads_values_and_rejects_bad_text():
    effect = parse_effect("hydraulic_lag: tau_h = 0.1")
    assert effect.tau_h == 0.1
    with pytest.raises(ModelError, match="not key=value"):
        parse_effect("hydraulic_lag:tau_h")
    with pytest.raises(ModelError, match="not a number"):
        parse_effect("hydraulic_lag:tau_h=fast")
    with pytest.raises(ModelError, match="outside"):
        parse_effect("hydraulic_lag:tau_h=5")


def test_user_file_registers_its_effects(clean_user_registry):
    assert "pad_temperature" not in available_effects()
    classes = load_effect_file(EXAMPLE)
    assert [cls.name for cls in classes] == ["pad_temperature"]
    cls = get_effect("Pad_Temperature")
    assert cls is classes[0] and issubclass(cls, Effect)
    hot = parse_effect("pad_temperature:temperature_c=220,fade_per_100c=0.1")
    assert float(hot.friction_coefficient(0.5, 0.4, 0.6)) == pytest.approx(0.4 * 0.8)
    cold = parse_effect("pad_temperature:temperature_c=-40,fade_per_100c=0.5")
    assert float(cold.friction_coefficient(0.5, 0.4, 0.6)) == pytest.approx(0.52)  # 0.4 (1 + 0.3)
    capped = parse_effect("pad_temperature:temperature_c=-40,fade_per_100c=0.5")
    assert float(capped.friction_coefficient(0.5, 0.5, 0.55)) == 0.55  # never above mu_s


def test_user_file_errors_name_the_file(tmp_path, clean_user_registry):
    with pytest.raises(ModelError, match="no such effect file"):
        load_effect_file(tmp_path / "missing.py")
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ModelError, match=r"broken\.py: effect file failed to import.*boom"):
        load_effect_file(broken)
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(ModelError, match=r"empty\.py: defines no Effect subclass"):
        load_effect_file(empty)


def test_entry_point_effect_is_found(tmp_path, monkeypatch):
    _install_plugin(tmp_path, "rotor_runout", monkeypatch)
    assert "rotor_runout" in available_effects()
    cls = get_effect("Rotor_Runout")
    assert cls.__name__ == "RotorRunout" and issubclass(cls, Effect)
    effect = parse_effect("rotor_runout:depth=0.1")
    assert effect.depth == 0.1
    assert repr(effect) == "rotor_runout:depth=0.1"


def test_the_example_effect_loads_by_entry_point(tmp_path, monkeypatch, clean_user_registry):
    """examples/my_effect.py as an installed package would declare it in pyproject.toml."""
    info = tmp_path / "my_effect-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-effect\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\npad_temperature = my_effect:PadTemperature\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLE.parent))
    monkeypatch.delitem(sys.modules, "my_effect", raising=False)
    registry.EFFECTS.refresh()
    cls = get_effect("PAD_TEMPERATURE")
    assert cls.__module__ == "my_effect" and cls.name == "pad_temperature"
    assert parse_effect("pad_temperature:temperature_c=20").kinetic_factor() == 1.0


def test_entry_point_disappears_with_its_distribution(tmp_path, monkeypatch):
    with monkeypatch.context() as patch:
        _install_plugin(tmp_path, "transient_plugin", patch)
        assert "transient_plugin" in available_effects()
    registry.EFFECTS.refresh()
    assert "transient_plugin" not in available_effects()


def test_broken_entry_point_warns_once_and_the_others_still_work(tmp_path, monkeypatch, caplog):
    _install_plugin(tmp_path, "broken_ep", monkeypatch, value="no_such_module_xyz:Effect")
    _install_plugin(tmp_path, "rotor_runout", monkeypatch)
    with caplog.at_level("WARNING", logger="groanmeter.registry"):
        assert get_effect("rotor_runout").__name__ == "RotorRunout"
        assert get_effect("stribeck").name == "stribeck"
        assert "broken_ep" not in available_effects()
        assert type(parse_effect("caliper_mode:kc=60000")) is CaliperMode
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1, warnings
    assert "broken_ep" in warnings[0] and "ModuleNotFoundError" in warnings[0]
    with pytest.raises(ModelError, match="unknown effect 'broken_ep'; choose from .*rotor_runout"):
        get_effect("broken_ep")


def test_entry_point_that_is_not_an_effect_is_skipped(tmp_path, monkeypatch, caplog):
    _install_plugin(tmp_path, "not_effect", monkeypatch, value="textwrap:dedent")
    with caplog.at_level("WARNING", logger="groanmeter.registry"):
        effects = available_effects()
    assert "not_effect" not in effects and "caliper_mode" in effects
    assert "not an Effect subclass" in caplog.text


class _EntryPoint:
    """The part of importlib.metadata.EntryPoint the registry uses."""

    def __init__(self, name, value, load):
        self.name, self.value, self.load = name, value, load


def test_a_plugin_that_raises_on_load_is_skipped(monkeypatch, caplog, clean_user_registry):
    def explode():
        raise RuntimeError("plug-in import crashed")

    broken = _EntryPoint("exploding", "exploding_pkg:Effect", explode)
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group: [broken] if group == ENTRY_POINT_GROUP else [],
    )
    registry.EFFECTS.refresh()
    with caplog.at_level("WARNING", logger="groanmeter.registry"):
        assert get_effect("Stribeck").name == "stribeck"
        assert sorted(available_effects()) == sorted(registry.BUILTIN)
    assert [r.getMessage() for r in caplog.records] == [
        "effect plug-in 'exploding' (exploding_pkg:Effect) skipped: "
        "RuntimeError: plug-in import crashed"
    ]


def test_lookups_do_not_rescan(monkeypatch):
    calls = []
    real = importlib.metadata.entry_points

    def counting(**kwargs):
        calls.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(importlib.metadata, "entry_points", counting)
    registry.EFFECTS.refresh()
    scans = registry.EFFECTS.n_scans
    for _ in range(50):
        get_effect("stribeck")
        parse_effect("hydraulic_lag:tau_h=0.1")
        available_effects()
    assert len(calls) == 1 and registry.EFFECTS.n_scans == scans + 1


def test_cli_simulate_loads_the_example_with_effect_file(tmp_path, clean_user_registry):
    args = ["simulate", "--case", "ii", "--duration", "0.1", "--fs", "8192"]
    effect = ["--effect", "Pad_Temperature:temperature_c=200"]
    missing = CliRunner().invoke(cli, [*args, *effect])
    assert missing.exit_code == 1 and "unknown effect 'Pad_Temperature'" in missing.output
    out = tmp_path / "hot.h5"
    result = CliRunner().invoke(
        cli, [*args, "--effect-file", str(EXAMPLE), *effect, "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    with h5py.File(out) as store:
        model = json.loads(store.attrs["model"])
    assert model["effects"] == [
        {"effect": "pad_temperature", "params": {"temperature_c": 200.0, "fade_per_100c": 0.08}}
    ]


def test_no_effect_file_stays_registered_from_another_module():
    """Every test module is imported before any test runs: one that registered an effect
    file at import gave every later diagnose one more candidate (the CI held-out run)."""
    loaded = [name for name, cls in available_effects().items() if cls.source_file]
    assert loaded == []
