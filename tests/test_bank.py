"""compare.bank: tiny calibration banks (16 entries) - build/save/read, nearest, the cache.

Every test caches in its own tmp directory (``GROANMETER_CACHE``).
"""

import numpy as np
import pytest

from groanmeter.compare import bank, starts
from groanmeter.compare.bank import Bank, BankSpec, build, cache_dir, load, nearest
from groanmeter.compare.discrepancy import residual_matrix
from groanmeter.compare.features import extract_features
from groanmeter.compare.simulation import COMPARE_FS_HZ, run_release, steady_spec, steady_window
from groanmeter.compare.space import LEVEL, ParameterSpace, split_values
from groanmeter.effects.registry import get_effect
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.sim import simulate

SIZE = 16
NAMES = ["mu_k", LEVEL]


def _spec(names=NAMES, *, size=SIZE, seed=0, params=None):
    base = ModelSpec(params=params or ModelParams(dt=200.0), fs_hz=COMPARE_FS_HZ)
    return BankSpec(base, ParameterSpace.create(base, names), size, seed)


class CountingMap:
    """An ordered map that counts the simulations it runs."""

    def __init__(self):
        self.calls = 0

    def __call__(self, fn, items):
        for item in items:
            self.calls += 1
            yield fn(item)


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def tiny():
    spec = _spec()
    return spec, build(spec)


def test_a_bank_holds_its_entries_and_survives_its_file(tiny, tmp_path):
    spec, built = tiny
    assert 0 < len(built) <= SIZE and built.names == NAMES
    assert built.values.shape == (len(built), 2) and built.shapes.shape == (len(built), 2)
    # every entry inside the space, on one of the release shapes
    for row in built.values:
        for p, v in zip(spec.space.parameters, row, strict=True):
            assert p.lo <= v <= p.hi
    points = {i: values for i, values, _ in spec.points()}
    assert len(points) == SIZE and len({tuple(v.values()) for v in points.values()}) == SIZE
    path = tmp_path / "bank.npz"
    built.save(path)
    read = Bank.read(path)
    assert read.names == built.names
    np.testing.assert_array_equal(read.values, built.values)
    np.testing.assert_array_equal(read.shapes, built.shapes)
    # cycles and band shares are stored as float16 (screening needs no more)
    np.testing.assert_array_equal(read.stack.cycle, built.stack.cycle.astype(np.float16))
    np.testing.assert_array_equal(read.stack.band_centre_hz, built.stack.band_centre_hz)
    for key, values in built.stack.scalars.items():
        np.testing.assert_array_equal(read.stack.scalars[key], values)


def _recording_of(spec, built, i, fs_hz):
    """Features of a recording of bank entry ``i``'s model and release at ``fs_hz``."""
    values = dict(zip(built.names, built.values[i], strict=True))
    model, forcing = split_values(values)
    offset_n, fall_s = built.shapes[i]
    truth = steady_spec(spec.base.with_values(model), forcing[LEVEL], fall_s, offset_n, fs_hz=fs_hz)
    recording = simulate(truth.system(), fs_hz=fs_hz).to_recording()
    return values, extract_features(recording, window=steady_window(truth)).overall


def test_nearest_is_the_entry_a_recording_was_simulated_from(tiny):
    spec, built = tiny
    for i in range(len(built)):
        values, measured = _recording_of(spec, built, i, spec.base.fs_hz)
        (found,) = nearest(built, measured, 1)
        assert found == values
        # k distinct entries, the first the same
        three = nearest(built, measured, 3, space=spec.space)
        assert three[0] == values and len({tuple(v.values()) for v in three}) == 3


def test_nearest_finds_the_entry_of_a_recording_at_another_rate(tiny):
    """At 48 kHz a release can land on another orbit than the bank's 16 kHz simulation
    (entry 0 here: a 191 Hz orbit of another shape, E 0.50 against its own entry; "the
    transient decides", docs/model.md section 2.6). The entries a 48 kHz recording
    reproduces (E < 0.05, the noise floor) are nearest their own recording."""
    spec, built = tiny
    reproduced = 0
    for i in range(min(6, len(built))):
        values, measured = _recording_of(spec, built, i, 48000.0)
        own = residual_matrix(measured, built.stack).error[i]
        if own > 0.05:
            continue
        reproduced += 1
        assert nearest(built, measured, 1) == [values]
    assert reproduced >= 4


def test_nearest_keeps_the_chosen_entries_apart(tiny):
    spec, built = tiny
    measured = run_release(spec.base, 100.0, fs_hz=COMPARE_FS_HZ).features.overall
    chosen = nearest(built, measured, len(built), min_distance=0.3, space=spec.space)
    units = np.array([spec.space.unit(v) for v in chosen])
    for a in range(len(units)):
        for b in range(a):
            assert np.max(np.abs(units[a] - units[b])) >= 0.3
    assert len(chosen) < len(built)  # 16 Sobol points in 2-D are not all 0.3 apart


def test_a_cached_bank_is_not_simulated_again(cache):
    spec = _spec(seed=1)
    first = CountingMap()
    built = load(spec, map_fn=first)
    assert first.calls == SIZE
    (path,) = cache.glob("*.npz")
    assert path.name == f"bank-baseline-{spec.key()}.npz"
    again = CountingMap()
    cached = load(spec, map_fn=again)
    assert again.calls == 0
    np.testing.assert_array_equal(cached.values, built.values)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "missing array"])
def test_a_damaged_cache_file_is_rebuilt(tiny, cache, damage):
    spec, built = tiny
    path = cache / f"bank-baseline-{spec.key()}.npz"
    built.save(path)
    content = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(content[: len(content) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a bank" * 20)
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files if k != "cycle"}
        with open(path, "wb") as handle:
            np.savez_compressed(handle, **arrays)
    counter = CountingMap()
    rebuilt = load(spec, map_fn=counter)
    assert counter.calls == SIZE
    np.testing.assert_array_equal(rebuilt.values, built.values)
    np.testing.assert_array_equal(Bank.read(path).values, built.values)  # rewritten whole


def test_the_key_changes_with_the_space_and_the_model():
    key = _spec().key()
    assert _spec().key() == key  # deterministic
    others = [
        _spec(["mu_k", "kb", LEVEL]),
        _spec(size=32),
        _spec(seed=1),
        _spec(params=ModelParams(dt=200.0, mu_s=0.62)),
        _spec(params=ModelParams(dt=600.0)),
    ]
    base = _spec().base
    narrower = ParameterSpace.create(base, NAMES, bounds={LEVEL: (5.0, 300.0)})
    others.append(BankSpec(base, narrower, SIZE))
    others.append(BankSpec(base.with_effects([get_effect("stribeck")()]), _spec().space, SIZE))
    keys = [s.key() for s in others]
    assert key not in keys and len(set(keys)) == len(keys)


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "a"))
    assert cache_dir() == tmp_path / "a"
    monkeypatch.delenv("GROANMETER_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "groanmeter"


def test_bank_starts_of_an_effect_sample_it_with_the_calibrated_names(monkeypatch, tmp_path):
    """An effect's bank samples its search box jointly with the calibrated names; the
    start points name both and lie in the box."""
    monkeypatch.setattr(bank, "EFFECT_SIZE", SIZE)
    cls = get_effect("pad_viscous")
    base = ModelSpec(fs_hz=COMPARE_FS_HZ)
    measured = run_release(base, 100.0).features
    counter = CountingMap()
    box = starts.search_bounds(cls)
    points = starts.bank_starts(measured, [*NAMES, *box], 2, effect=cls, map_fn=counter)
    assert counter.calls == SIZE
    assert len(points) == 2 and points[0] != points[1]
    for point in points:
        assert set(point) == {*NAMES, *box}
        for name, (lo, hi) in box.items():
            assert lo <= point[name] <= hi
    (path,) = (tmp_path / "cache").glob("bank-pad_viscous-*.npz")
    assert len(Bank.read(path)) <= SIZE


# -- the banks shipped with the package ---------------------------------------------------
SHIPPED_EFFECTS = [None, "caliper_mode", "pad_viscous", "stribeck"]


def test_every_built_in_bank_is_shipped_under_its_current_key():
    """A change of BANK_VERSION, the ranges or a search box without re-running
    scripts/build_banks.py would make every install build the banks on first use."""
    from groanmeter.effects.registry import available_effects

    wanted = [None] + sorted(  # built-ins only: other tests register effects of their own
        n
        for n, cls in available_effects().items()
        if cls.identifiable_from_acceleration and cls.__module__.startswith("groanmeter.effects.")
    )
    assert wanted == SHIPPED_EFFECTS
    expected = {bank.file_name(starts.bank_spec(e and get_effect(e))) for e in wanted}
    assert {p.name for p in bank.SHIPPED_DIR.glob("bank-*.npz")} == expected


@pytest.mark.parametrize("effect", SHIPPED_EFFECTS)
def test_shipped_entries_are_what_the_live_code_simulates(effect):
    """Three entries of each shipped bank, simulated again now, give the stored features
    (to their float16 storage), so a shipped bank cannot silently disagree with the code."""
    spec = starts.bank_spec(effect and get_effect(effect))
    shipped = Bank.read(bank.SHIPPED_DIR / bank.file_name(spec))
    assert len(shipped) >= 0.5 * spec.size  # entries without steady stick-slip are left out
    points = spec.points()
    rng = np.random.default_rng(7)
    for row in rng.choice(len(shipped), size=3, replace=False):
        (index,) = [
            i
            for i, values, _ in points
            if np.allclose([values[n] for n in shipped.names], shipped.values[row], rtol=1e-12)
        ]
        _, segment = bank.entry((spec, index, points[index][1], points[index][2]))
        assert segment is not None
        live = type(shipped.stack).of([segment])
        assert np.allclose(live.cycle[0], shipped.stack.cycle[row], atol=2e-3 * np.ptp(live.cycle))
        for name, column in shipped.stack.scalars.items():
            assert live.scalars[name][0] == pytest.approx(
                column[row], rel=1e-6, abs=1e-9, nan_ok=True
            )
        assert np.allclose(live.band_share[0], shipped.stack.band_share[row], atol=1e-3)
