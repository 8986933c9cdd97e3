"""spectrum / waterfall --events: event ids are those of the detect run that wrote the JSON."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from groanmeter.analysis.events import EVENT_FIELDS, Event
from groanmeter.batch.analysis import EVENT_COLUMNS as BATCH_COLUMNS
from groanmeter.cli.detect import EVENT_COLUMNS as DETECT_COLUMNS
from groanmeter.cli.main import cli

GROAN_RUN = Path(__file__).resolve().parent.parent / "data-samples" / "groan-run.wav"


@pytest.fixture(scope="module")
def custom_events(tmp_path_factory) -> tuple[Path, dict]:
    """detect on the caliper only: its own windows under the event ids."""
    result = CliRunner().invoke(cli, ["detect", str(GROAN_RUN), "--channel", "caliper", "--json"])
    assert result.exit_code == 0, result.output
    path = tmp_path_factory.mktemp("events") / "ev.json"
    path.write_text(result.output)
    return path, json.loads(result.output)


def _event(payload: dict, event_id: int) -> dict:
    return next(e for e in payload["events"] if e["id"] == event_id)


def test_spectrum_events_file_uses_detects_ids(custom_events):
    path, payload = custom_events
    runner = CliRunner()
    args = ["spectrum", str(GROAN_RUN), "--channel", "caliper", "--event", "3", "--json"]
    result = runner.invoke(cli, [*args, "--events", str(path)])
    assert result.exit_code == 0, result.output
    window = json.loads(result.output)["window"]
    want = _event(payload, 3)
    assert (window["start_s"], window["end_s"]) == (want["start_s"], want["end_s"])
    assert window["channel"] == want["channel"] == "caliper"
    # without --events event 3 is the default detection's: the same creak, seen on more
    # channels, so its window is the union of their detections
    default = json.loads(runner.invoke(cli, args).output)["window"]
    assert default["channel"].startswith("strut+caliper")
    assert (default["start_s"], default["end_s"]) != (want["start_s"], want["end_s"])


def test_waterfall_events_on_stdin_uses_detects_ids(custom_events):
    path, payload = custom_events
    result = CliRunner().invoke(
        cli,
        ["waterfall", str(GROAN_RUN), "--events", "-", "--event", "4", "--json"],
        input=path.read_text(),
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    want = _event(payload, 4)
    assert want["kind"] == "groan"
    assert (out["window"]["start_s"], out["window"]["end_s"]) == (want["start_s"], want["end_s"])
    assert out["channel"] == "caliper"


@pytest.mark.parametrize("command", ["spectrum", "waterfall"])
def test_events_of_another_recording_is_a_one_line_error(command, custom_events, tmp_path):
    path, _ = custom_events
    copy = tmp_path / "copy.wav"
    shutil.copy(GROAN_RUN, copy)
    shutil.copy(GROAN_RUN.with_suffix(".json"), copy.with_suffix(".json"))
    result = CliRunner().invoke(cli, [command, str(copy), "--events", str(path), "--event", "2"])
    assert result.exit_code == 1
    message = result.output.strip()
    assert "\n" not in message
    assert str(GROAN_RUN) in message and str(copy.resolve()) in message


def test_events_without_event_is_a_usage_error(custom_events):
    path, _ = custom_events
    result = CliRunner().invoke(cli, ["spectrum", str(GROAN_RUN), "--events", str(path)])
    assert result.exit_code == 2 and "--events needs --event" in result.output


def test_event_fields_defined_once():
    sample = Event(1, "strut", 0.0, 1.0, 0, "creak", (), None, 1.0).to_dict()
    assert set(EVENT_FIELDS) == set(sample) - {"impulse_times_s"}
    assert BATCH_COLUMNS == EVENT_FIELDS and DETECT_COLUMNS == (*EVENT_FIELDS, "unit")
