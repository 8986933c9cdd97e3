"""compare.comparison: every event accounted for, what the overall E covers, the modes.

The recording is assembled from the paper's model: a settled groan on the 38 Hz orbit
(released 60 N below the slip line, 29 cycles), a creak (two decaying 300 Hz impulses)
and a shorter groan on the 31 Hz orbit (released 200 N below, 17 cycles), between quiet
stretches with a little noise.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import entry
from groanmeter.compare.features import extract_features
from groanmeter.compare.simulation import steady_spec
from groanmeter.errors import GroanmeterError
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ForcingSpec, ModelSpec
from groanmeter.sim import simulate

FS = 16000.0
BASE = ModelSpec(params=ModelParams(dt=200.0))


def _settled_groan(level_n, length_s):
    """``length_s`` of the settled caliper signal of a steady release at ``level_n``."""
    spec = steady_spec(BASE, level_n, fs_hz=FS)
    x = simulate(spec.system(), fs_hz=FS).to_recording().read("caliper")
    start = int(0.8 * FS)
    return x[start : start + int(length_s * FS)]


@pytest.fixture(scope="module")
def three_events():
    quiet = lambda s: np.zeros(int(s * FS))  # noqa: E731
    t = np.arange(int(0.15 * FS)) / FS
    ring = 2.0 * np.exp(-t / 0.01) * np.sin(2 * np.pi * 300.0 * t)
    creak = ring.copy()
    creak[int(0.05 * FS) :] += ring[: creak.size - int(0.05 * FS)]
    x = np.concatenate(
        [quiet(0.6), _settled_groan(60.0, 0.8), quiet(0.8), creak, quiet(0.8)]
        + [_settled_groan(200.0, 0.6), quiet(0.6)]
    )
    x += 0.01 * np.random.default_rng(0).standard_normal(x.size)
    return ArrayRecording(x[:, None], FS, [Channel("caliper", "acceleration", "g")])


def test_every_event_is_listed_and_e_says_what_it_covers(three_events):
    model = steady_spec(BASE, 60.0, fs_hz=FS)
    result = entry.run(three_events, model)
    assert result.mode == "steady" and result.error_basis == "pooled"
    groan, creak, other = result.events
    assert [e.event_id for e in result.events] == [1, 2, 3]
    assert [e.kind for e in result.events] == ["groan", "creak", "groan"]
    assert [e.start_s for e in result.events] == sorted(e.start_s for e in result.events)
    # the pooled groan: compared and in E
    assert groan.compared and groan.in_overall and groan.reason == ""
    assert groan.error == pytest.approx(result.error) and groan.error < 0.01
    # the creak: not compared, with the reason
    assert not creak.compared and not creak.in_overall and creak.error is None
    assert "a creak" in creak.reason and "not stick-slip" in creak.reason
    # the groan on the other orbit: compared with its own E, left out of the overall E
    assert other.compared and not other.in_overall and other.error > 0.3
    assert other.reason.startswith("on another orbit (31.")
    assert "the pooled events are at 37.8 Hz" in other.reason
    assert result.covers == [1]
    assert result.error_text == (
        "pooled steady features of events 1 against the model's settled window"
    )
    payload = result.to_dict()
    assert payload["error_covers"] == [1] and len(payload["events"]) == 3
    assert [e["compared"] for e in payload["events"]] == [True, False, True]


def test_one_event_is_compared_alone(three_events):
    model = steady_spec(BASE, 200.0, fs_hz=FS)
    result = entry.run(three_events, model, event_id=3)
    (only,) = result.events
    assert only.event_id == 3 and only.in_overall and result.covers == [3]
    assert result.error == only.error < 0.05  # its own orbit's model
    with pytest.raises(GroanmeterError, match="event 2 has no features .a creak"):
        entry.run(three_events, model, event_id=2)
    with pytest.raises(GroanmeterError, match="no event 7; events with features: 1, 3"):
        entry.run(three_events, model, event_id=7)


def test_the_cli_prints_every_event_with_its_e_or_why_not(three_events, tmp_path, monkeypatch):
    from groanmeter.compare import report

    monkeypatch.setattr(report, "comparison_figures", lambda comparison, measured: {})
    path = tmp_path / "three.h5"
    write_hdf5_recording(path, three_events.read_channels(), FS, list(three_events.channels))
    params = tmp_path / "model.toml"
    params.write_text(steady_spec(BASE, 60.0, fs_hz=FS).to_toml())
    args = ["compare", str(path), "--params", str(params), "-o", str(tmp_path / "r.html")]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stdout.splitlines() if line.startswith("  event ")]
    assert len(lines) == 3
    assert lines[0].startswith("  event 1") and "E = " in lines[0] and "(" not in lines[0]
    assert "not compared: a creak" in lines[1]
    assert "E = " in lines[2] and "(on another orbit" in lines[2]
    assert "(pooled steady features of events 1 against" in result.stdout
    report_json = json.loads((tmp_path / "r.json").read_text())
    assert [e["in_overall"] for e in report_json["events"]] == [True, False, False]


def test_three_lines_of_python_give_what_the_cli_prints(three_events, tmp_path, monkeypatch):
    """The notebook recipe of the module docstring gives the CLI's numbers."""
    from groanmeter.compare import report

    monkeypatch.setattr(report, "comparison_figures", lambda comparison, measured: {})
    path = tmp_path / "three.h5"
    write_hdf5_recording(path, three_events.read_channels(), FS, list(three_events.channels))
    params = tmp_path / "fitted.toml"
    params.write_text(steady_spec(BASE, 60.0, fs_hz=FS).to_toml())
    args = ["compare", str(path), "--params", str(params), "-o", str(tmp_path / "r.html")]
    printed = json.loads(CliRunner().invoke(cli, [*args, "--json"]).stdout)

    from groanmeter import compare, io, model

    with io.open_recording(str(path)) as rec:
        result = compare.run(rec, model.ModelSpec.from_toml(str(params)))
    assert result.error == printed["error"]
    assert [e.error for e in result.events] == [e["error"] for e in printed["events"]]


def test_choose_mode():
    """Default: the spec's own forcing (steady for a Case II release, else forcing),
    else steady without a usable brake input; a requested mode is checked."""
    features = _features_without_brake()
    steady = steady_spec(BASE, 60.0)
    case_i = ModelSpec(forcing=ForcingSpec.create("case_I"), params=BASE.params)
    assert entry.choose_mode(features, BASE, None) == "steady"
    assert entry.choose_mode(features, steady, None) == "steady"
    assert entry.choose_mode(features, case_i, None) == "forcing"
    with pytest.raises(GroanmeterError, match="no usable brake input"):
        entry.choose_mode(features, BASE, "measured")
    with pytest.raises(GroanmeterError, match="forcing mode needs a spec with a Case I"):
        entry.choose_mode(features, steady, "forcing")
    with pytest.raises(GroanmeterError, match="comparison mode 'settled'"):
        entry.choose_mode(features, steady, "settled")


def _features_without_brake():
    spec = steady_spec(BASE, 60.0, fs_hz=FS)
    rec = simulate(spec.system(), fs_hz=FS).to_recording()
    caliper = rec.read("caliper")[:, None]
    only = ArrayRecording(caliper, FS, [Channel("caliper", "acceleration", "g")])
    return extract_features(only)


def test_compare_takes_detects_event_ids_on_a_multichannel_recording(three_events):
    """``detect`` numbers events over all channels (one id per release); ``compare --event``
    and the features name the same ids (issue 13: compare refused detect's ids)."""
    from groanmeter.analysis.events import detect_events

    x = three_events.read("caliper")
    lead = 0.5 * x  # another channel sees the same releases, and a creak of its own first
    t = np.arange(int(0.1 * FS)) / FS
    lead[int(0.1 * FS) : int(0.2 * FS)] += 3.0 * np.exp(-t / 0.01) * np.sin(2 * np.pi * 300 * t)
    rec = ArrayRecording(
        np.column_stack([lead, x]),
        FS,
        [Channel("strut", "acceleration", "g"), Channel("caliper", "acceleration", "g")],
    )
    detected = detect_events(rec)
    caliper_ids = [e.id for e in detected.events_on("caliper")]
    assert caliper_ids[0] == 2  # the strut's own creak is event 1
    features = extract_features(rec)
    assert [a.event_id for a in features.accounting] == caliper_ids
    groan = next(a for a in features.accounting if a.kind == "groan")
    one = entry.run(rec, steady_spec(BASE, 60.0, fs_hz=FS), event_id=groan.event_id)
    assert [e.event_id for e in one.events] == [groan.event_id]
