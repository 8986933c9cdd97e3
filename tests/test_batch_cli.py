"""``groanmeter batch`` and ``groanmeter report`` end to end, with the real analysis.

The campaign is the bundled samples (a groan run with 2 creaks and 3 groans
at ~76 Hz, and an idle record) plus one broken file. The first batch run is
shared (module fixture); later runs hit the resume cache and only redo the
gate and summary.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from groanmeter.batch.store import CampaignStore, open_campaign
from groanmeter.cli.batch import EXIT_GATE
from groanmeter.cli.main import cli

SAMPLES = Path(__file__).resolve().parents[1] / "data-samples"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    data = root / "data"
    (data / "day2").mkdir(parents=True)
    for name in ("groan-run.wav", "groan-run.json"):
        shutil.copy(SAMPLES / name, data / name)
    for name in ("idle.wav", "idle.json"):
        shutil.copy(SAMPLES / name, data / "day2" / name)
    (data / "day2" / "broken.wav").write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunk")
    store = root / "campaign.h5"
    result = CliRunner().invoke(
        cli, ["batch", str(data), "-o", str(store), "--jobs", "2", "--json"]
    )
    return root, data, store, result


def _batch(campaign, *args):
    root, data, store, _ = campaign
    return CliRunner().invoke(cli, ["batch", str(data), "-o", str(store), "--jobs", "1", *args])


def test_batch_isolates_bad_file_and_exits_1(campaign):
    _, _, store, result = campaign
    assert result.exit_code == 1, result.output
    payload = json.loads(result.output)
    assert payload["n_recordings"] == 3 and payload["n_failed"] == 1
    assert payload["failed"][0]["recording"].endswith("broken.wav")
    assert "broken.wav" in payload["failed"][0]["error"]
    stored = open_campaign(store)
    by_name = {Path(r.path).name: r for r in stored.recordings}
    groan, idle = by_name["groan-run.wav"], by_name["idle.wav"]
    assert by_name["broken.wav"].status == "failed"
    kinds = [e["kind"] for e in groan.table("events")]
    assert kinds.count("groan") >= 3 and idle.table("events") == []
    f0 = [s["fundamental_hz"] for s in groan.table("spectrum") if s["fundamental_hz"]]
    assert f0 and all(abs(f - 76.0) < 2.0 for f in f0)
    assert {"Q1", "Q2", "Q3", "Q4", "sqrt_Q4"} <= set(groan.table("metrics")[0])
    assert groan.arrays["spectrum_band_offsets"][-1] == groan.arrays["spectrum_band_ms"].size
    assert stored.settings["band_hz"] is None


def test_rerun_skips_done_and_gate_exit_code(campaign):
    root, data, store, _ = campaign
    (data / "day2" / "broken.wav").rename(root / "broken.wav.away")
    try:
        ok = _batch(campaign, "--json", "--fail-if", "sqrt_Q4 > 1000")
        assert ok.exit_code == 0, ok.output
        assert json.loads(ok.output)["n_skipped"] == 2
        assert json.loads(ok.output)["n_analysed"] == 0
        gated = _batch(campaign, "--json", "--fail-if", "sqrt_Q4 > 0.3 and kind == 'groan'")
        assert gated.exit_code == EXIT_GATE, gated.output
        violations = json.loads(gated.output)["violations"]
        assert violations and all(v["recording"].endswith("groan-run.wav") for v in violations)
        # one violation per groan (C, F, H), whichever channels it trips on
        assert [v["event_id"] for v in violations] == [2, 4, 5]
        assert all(values["sqrt_Q4"] > 0.3 for v in violations for values in v["values"].values())
        assert all("strut" in v["channels"] for v in violations)
        text = _batch(campaign, "--fail-if", "sqrt_Q4 > 0.3")
        assert text.exit_code == EXIT_GATE
        assert re.search(r"GATE .*groan-run.wav: event \d+: \w+ sqrt_Q4=", text.output)
        assert len(re.findall(r"^GATE ", text.output, flags=re.M)) == 3
        # a limit in g on the caliper only: once per event, no microphone row (Pa)
        one = _batch(campaign, "--json", "--fail-if", "caliper.sqrt_Q4 > 0.1")
        assert one.exit_code == EXIT_GATE, one.output
        on_caliper = json.loads(one.output)["violations"]
        assert on_caliper and {tuple(v["channels"]) for v in on_caliper} == {("caliper",)}
        ids = [(v["recording"], v["event_id"]) for v in on_caliper]
        assert len(ids) == len(set(ids))
    finally:
        (root / "broken.wav.away").rename(data / "day2" / "broken.wav")


def test_gate_shows_with_a_failed_file_in_distinct_bits(campaign):
    """broken.wav fails (bit 1) and the gate trips (bit 4): exit 5, not just 1."""
    from groanmeter.cli.batch import EXIT_FAILED

    assert (EXIT_FAILED, EXIT_GATE) == (1, 4)
    both = _batch(campaign, "--json", "--fail-if", "sqrt_Q4 > 0.3")
    assert both.exit_code == EXIT_FAILED | EXIT_GATE == 5, both.output
    payload = json.loads(both.stdout)
    assert payload["n_failed"] == 1 and payload["violations"] and payload["exit_code"] == 5
    assert _batch(campaign, "--fail-if", "sqrt_Q4 > 1000").exit_code == EXIT_FAILED


def test_every_name_a_run_writes_is_known_before_the_run(campaign):
    from groanmeter.batch.gate import default_analysis_names
    from groanmeter.batch.stats import event_rows, known_names

    _, _, store, _ = campaign
    written = set(known_names(event_rows(open_campaign(store))))
    assert written and written <= set(default_analysis_names())


def test_summary_csv_and_json(campaign):
    root, _, _, _ = campaign
    result = _batch(campaign, "--summary", str(root / "summary.csv"))
    assert result.exit_code == 1
    rows = list(csv.DictReader((root / "summary.csv").open()))
    # campaign order is sorted path order: data/day2/... before data/groan-run.wav
    assert [Path(r["recording"]).name for r in rows] == ["broken.wav", "idle.wav", "groan-run.wav"]
    assert rows[0]["status"] == "failed" and "broken.wav" in rows[0]["error"]
    assert rows[2]["has_groan"] == "True" and rows[1]["n_events"] == "0"
    _batch(campaign, "--summary", str(root / "summary.json"), "--fail-if", "Q1 > 0")
    summary = json.loads((root / "summary.json").read_text())
    assert summary["totals"]["n_failed"] == 1 and summary["violations"]


def test_config_toml_gate_and_settings(campaign, tmp_path):
    root, data, _, _ = campaign
    config = tmp_path / "groan.toml"
    config.write_text('[batch]\nband = "50-250"\njobs = 1\n[gate]\nfail_if = ["sqrt_Q4 > 0.05"]\n')
    store = tmp_path / "banded.h5"
    only_good = [str(data / "groan-run.wav"), str(data / "day2" / "idle.wav")]
    result = CliRunner().invoke(
        cli, ["batch", *only_good, "-o", str(store), "--config", str(config), "--json"]
    )
    assert result.exit_code == EXIT_GATE, result.output
    assert open_campaign(store).settings["band_hz"] == [50.0, 250.0]
    config.write_text("[batch]\nbnad = 1\n")
    bad = CliRunner().invoke(cli, ["batch", *only_good, "-o", str(store), "--config", str(config)])
    assert bad.exit_code == 1 and "unknown [batch] key" in bad.output


@pytest.mark.parametrize(
    "text, message",
    [
        ('[batch]\njobs = "2"\n', "[batch] jobs = '2' is not a whole number >= 1"),
        ('[batch]\nchannels = "strut"\n', "[batch] channels = 'strut' is not a list of channel"),
        ('[batch]\ncutoff_fraction = "x"\n', "[batch] cutoff_fraction = 'x' is not a number"),
        ('[batch]\nkeep_going = "yes"\n', "[batch] keep_going = 'yes' is not true or false"),
        ("[batch]\nband = [250, 50]\n", "[batch] band: '250-50' needs 0 <= LO < HI"),
        ('[batch]\nband = ["a", "b"]\n', "[batch] band = ['a', 'b'] is not [LO, HI] in Hz"),
        ("batch = 3\n", "batch and gate must be tables"),
        ('[batch]\noutput = "c.csv"\n', "[batch] output = 'c.csv' is not a .h5 file name"),
        ('[batch]\nsummary = "s.txt"\n', "[batch] summary = 's.txt' is not a .csv or .json"),
        ("[gate]\nfail_if = [3]\n", "[gate] fail_if = [3] is not a list of expressions"),
    ],
)
def test_a_config_value_of_the_wrong_type_is_one_line_naming_the_file(
    campaign, tmp_path, text, message
):
    """Each was a traceback from int(), tuple() or str.rstrip; nothing runs."""
    config = tmp_path / "bad.toml"
    config.write_text(text)
    result = _batch(campaign, "--config", str(config))
    assert result.exit_code == 1, result.output
    assert f"Error: {config}: {message}" in result.output and "Traceback" not in result.output


def test_bad_usage(campaign, tmp_path, monkeypatch):
    import groanmeter.batch.run

    def no_run(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(groanmeter.batch.run, "run_batch", no_run)
    syntax = _batch(campaign, "--fail-if", "sqrt_Q4 >")
    assert syntax.exit_code == 2 and "--fail-if" in syntax.output
    # an unknown name is refused before the run, as a usage error naming --fail-if
    unknown = _batch(campaign, "--fail-if", "sqrtQ4 > 1")
    assert unknown.exit_code == 2 and "unknown name(s) sqrtQ4" in unknown.output
    assert "for --fail-if: condition" in unknown.output and "the run started" not in unknown.output
    qualified = _batch(campaign, "--fail-if", "caliper.sqrtQ4 > 1")
    assert qualified.exit_code == 2 and "unknown name(s) caliper.sqrtQ4" in qualified.output
    other = _batch(campaign, "--channel", "strut", "--fail-if", "caliper.Q1 > 1")
    assert other.exit_code == 2 and "no channel 'caliper'" in other.output
    config = tmp_path / "gate.toml"
    config.write_text('[gate]\nfail_if = ["nosuch > 1"]\n')
    from_config = _batch(campaign, "--config", str(config))
    assert from_config.exit_code == 1 and f"{config}: [gate] fail_if: " in from_config.output
    # a band no filter can apply at the files' 48 kHz is refused before the run too
    for band, problem in (
        ("0-30000", "covers 0 Hz to the Nyquist frequency 24000 Hz"),
        ("30000-40000", "starts at or above the Nyquist frequency"),
        ("0.000001-1", "a band edge must be 0 or at least"),
    ):
        bad_band = _batch(campaign, "--band", band)
        assert bad_band.exit_code == 1, bad_band.output
        (line,) = bad_band.output.strip().splitlines()
        assert line.startswith("Error: ") and ": band: band " in line and problem in line
    missing = CliRunner().invoke(cli, ["batch", str(tmp_path / "nothing*.wav")])
    assert missing.exit_code == 1 and "no such file" in missing.output


def test_second_concurrent_batch_fails_fast_and_writes_nothing(campaign):
    root, _, store, _ = campaign
    lock = CampaignStore(store)
    summary = root / "locked-summary.csv"

    def state():
        parts = sorted(p.name for p in lock.parts_dir.iterdir())
        return store.stat().st_ino, store.read_bytes(), parts, sorted(root.iterdir())

    before = state()
    fd = os.open(lock.lock_path, os.O_RDWR | os.O_CREAT)  # another run (own open file)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        second = _batch(campaign, "--summary", str(summary))
        assert second.exit_code == 1
        assert second.output == (
            f"Error: {store}: another groanmeter batch run holds this store; "
            "try again when it has finished\n"
        )
        assert state() == before and not summary.exists()
        read = CliRunner().invoke(cli, ["report", str(store), "--json"])  # readers need no lock
        assert read.exit_code == 0 and json.loads(read.output)["totals"]["n_ok"] == 2
    finally:
        os.close(fd)
    after = _batch(campaign)  # the holder is gone: the next run works and releases the lock
    assert after.exit_code == 1 and "3 recordings" in after.output
    assert store.stat().st_ino != before[0]
    fd = os.open(lock.lock_path, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)


def test_report_html_and_json(campaign, tmp_path):
    _, _, store, _ = campaign
    html_path = tmp_path / "report.html"
    result = CliRunner().invoke(cli, ["report", str(store), "-o", str(html_path)])
    assert result.exit_code == 0, result.output
    document = html_path.read_text()
    assert len(re.findall(r"data:image/png;base64,[A-Za-z0-9+/=]{100,}", document)) == 3
    assert "broken.wav" in document and "Frequency vs severity" in document
    assert "<script" not in document and "http" not in document
    as_json = CliRunner().invoke(cli, ["report", str(store), "--json"])
    stats = json.loads(as_json.output)
    assert stats["totals"]["n_ok"] == 2 and stats["totals"]["n_failed"] == 1
    assert stats["occurrence"]["fraction_of_recordings"] == pytest.approx(0.5)
    assert 0 < stats["occurrence"]["fraction_of_releases"] <= 1
    assert abs(stats["distributions"]["fundamental_hz"]["p50"] - 76.0) < 2.0
    assert stats["history"] and all(h["recording_index"] == 2 for h in stats["history"])
    text = CliRunner().invoke(cli, ["report", str(store), "--releases-per-recording", "15"])
    assert "of 30 brake releases (procedure)" in text.output
    not_store = CliRunner().invoke(cli, ["report", str(SAMPLES / "idle.json")])
    assert not_store.exit_code == 1
