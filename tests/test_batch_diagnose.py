"""``batch --diagnose`` and the campaign report of its diagnoses.

The campaign: two short synth recordings with groan (the nominal family, 2
releases in 8 s) and the bundled idle record (no groan). Diagnose runs with
the tiny calibration of ``_tiny_calibration`` (16-entry banks in a
tmp cache, a few simulations per stage), for one module: these tests check
what batch stores, resumes and reports, not how well diagnose calibrates.
The slow test runs the held-out smoke set with the default settings.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from _tiny_calibration import apply_tiny_calibration
from click.testing import CliRunner

from groanmeter.batch.causes import answer_text, campaign_causes
from groanmeter.batch.diagnosis import (
    NO_GROAN_EVENT,
    DiagnoseOutcome,
    DiagnoseSettings,
    DiagnoseTask,
    run_diagnosis,
)
from groanmeter.batch.job import content_hash
from groanmeter.batch.store import Campaign, CampaignStore, StoredRecording, open_campaign
from groanmeter.cli.main import cli
from groanmeter.synth import write_synth

SAMPLES = Path(__file__).resolve().parents[1] / "data-samples"
#: Seeds of the two groan recordings (both give steady features on the nominal family).
SEEDS = (17230, 55107)
#: The verdicts a diagnosis may give: an effect's name, none or unexplained.
VERDICTS = {"none", "unexplained", "stribeck", "caliper_mode", "pad_viscous",
            "torque_ripple", "hydraulic_lag", "backlash"}  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """conftest's tiny_calibration for a whole module (the batch run is shared)."""
    with pytest.MonkeyPatch.context() as mp:
        yield apply_tiny_calibration(mp, tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, tiny):
    root = tmp_path_factory.mktemp("campaign")
    data = root / "data"
    data.mkdir()
    for i, seed in enumerate(SEEDS):
        write_synth(data / f"groan{i}.wav", seed=seed, n_events=2, duration_s=8.0,
                    fs_hz=16000.0, variation="nominal")  # fmt: skip
    for name in ("idle.wav", "idle.json"):
        shutil.copy(SAMPLES / name, data / name)
    store = root / "campaign.h5"
    result = CliRunner().invoke(
        cli, ["batch", str(data), "-o", str(store), "--jobs", "2", "--diagnose", "--json"]
    )
    return root, data, store, result


def _by_name(store: Path) -> dict[str, StoredRecording]:
    return {Path(r.path).name: r for r in open_campaign(store).recordings}


def test_batch_diagnose_stores_a_verdict_per_recording_and_no_groan(campaign, tiny):
    _, data, store, result = campaign
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    diagnosis = payload["diagnosis"]
    assert diagnosis["counts"]["n_diagnosed"] == 2 and diagnosis["counts"]["n_no_groan"] == 1
    assert diagnosis["counts"]["n_with_groan_event"] == 2
    assert diagnosis["n_diagnosed_now"] == 2 and diagnosis["n_skipped"] == 0
    assert set(diagnosis["banks_built"]) >= {"baseline", "stribeck"}
    stored = _by_name(store)
    idle = stored["idle.wav"].diagnosis
    assert idle.status == "no groan" and idle.reason == NO_GROAN_EVENT and not idle.summary
    for name in ("groan0.wav", "groan1.wav"):
        d = stored[name].diagnosis
        assert d.status == "ok" and d.verdict in VERDICTS
        assert d.summary["verdict"] == d.verdict and d.summary["settings"] == tiny.to_dict()
        assert set(d.summary["baseline"]["values"]) == {"mu_k", "kb", "kt", "dt", "forcing_level"}
        assert {c["effect"] for c in d.summary["candidates"]} >= {"stribeck", "caliper_mode"}
        assert d.fitted_error == d.summary["fitted_error"] > 0
        assert "wall_time_s" not in d.summary  # a store must not depend on timing
    # --json carries each recording's stored summary
    rows = {Path(r["recording"]).name: r for r in diagnosis["recordings"]}
    assert rows["groan1.wav"]["summary"] == stored["groan1.wav"].diagnosis.summary
    assert rows["idle.wav"]["status"] == "no groan" and rows["idle.wav"]["summary"] is None


def test_stored_summary_is_what_diagnose_gives(campaign, tiny):
    """The batch worker runs the library's diagnose unchanged (serially, in a forked worker)."""
    from groanmeter.compare.diagnose import diagnose
    from groanmeter.htmlreport import clean
    from groanmeter.io import open_recording

    _, data, store, _ = campaign
    with open_recording(data / "groan0.wav") as recording:
        direct = clean(diagnose(recording, settings=tiny).to_dict())
    direct.pop("wall_time_s")
    assert _by_name(store)["groan0.wav"].diagnosis.summary == direct


def test_rerun_skips_diagnosed_recordings_and_resumes_a_lost_one(campaign):
    root, data, store, _ = campaign
    before = _by_name(store)
    args = ["batch", str(data), "-o", str(store), "--jobs", "1", "--diagnose", "--json"]
    again = json.loads(CliRunner().invoke(cli, args).stdout)
    assert again["n_analysed"] == 0 and again["diagnosis"]["n_diagnosed_now"] == 0
    assert again["diagnosis"]["n_skipped"] == 2 and again["diagnosis"]["banks_built"] == []
    # a killed run leaves some diagnoses' parts and temporaries: only the missing one reruns
    parts = CampaignStore(store).diagnosis_dir
    key = before["groan1.wav"].diagnosis.key
    (parts / f"{key}.h5").unlink()
    (parts / f".{key}.h5.x1y2.part").write_bytes(b"half")
    resumed = json.loads(CliRunner().invoke(cli, args).stdout)
    assert resumed["diagnosis"]["n_diagnosed_now"] == 1 and resumed["diagnosis"]["n_skipped"] == 1
    assert not list(parts.glob(".*.part"))
    after = _by_name(store)
    for name in ("groan0.wav", "groan1.wav", "idle.wav"):
        assert after[name].diagnosis.summary == before[name].diagnosis.summary
    # without --diagnose the store shows no diagnoses, and the parts stay for the next one
    plain = CliRunner().invoke(cli, ["batch", str(data), "-o", str(store), "-j", "1"])
    assert plain.exit_code == 0 and campaign_causes(open_campaign(store)) is None
    assert (parts / f"{key}.h5").is_file()
    CliRunner().invoke(cli, args)
    assert campaign_causes(open_campaign(store)).counts["n_diagnosed"] == 2


def test_other_diagnosis_settings_rediagnose_without_reanalysing(campaign, tmp_path):
    _, data, store, _ = campaign
    other = tmp_path / "other.h5"
    shutil.copytree(f"{store}.parts", f"{other}.parts")
    config = tmp_path / "c.toml"
    config.write_text('[diagnose]\ncandidates = ["stribeck"]\nseed = 1\n')
    result = CliRunner().invoke(
        cli, ["batch", str(data), "-o", str(other), "-j", "2", "--diagnose", "--json",
              "--config", str(config)]
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["n_analysed"] == 0 and payload["n_skipped"] == 3
    assert payload["diagnosis"]["n_diagnosed_now"] == 2
    assert payload["diagnosis"]["settings"]["candidates"] == ["stribeck"]
    for rec in open_campaign(other).recordings:
        if rec.diagnosis.status == "ok":
            assert [c["effect"] for c in rec.diagnosis.summary["candidates"]] == ["stribeck"]
            assert rec.diagnosis.summary["settings"]["seed"] == 1


def test_report_shows_verdicts_effect_parameters_and_calibration_spread(campaign, tmp_path):
    _, _, store, _ = campaign
    html_path = tmp_path / "r.html"
    result = CliRunner().invoke(cli, ["report", str(store), "-o", str(html_path)])
    assert result.exit_code == 0, result.output
    document = html_path.read_text()
    # the campaign figures, the verdict bars and the calibration strips
    assert len(re.findall(r"data:image/png;base64,[A-Za-z0-9+/=]{100,}", document)) == 5
    assert "Diagnosis: which effect explains the groan" in document
    assert "Calibrated baseline across the campaign" in document
    stored = _by_name(store)
    for name in stored:
        assert name in document
    verdicts = [stored[n].diagnosis.verdict for n in ("groan0.wav", "groan1.wav")]
    as_json = json.loads(CliRunner().invoke(cli, ["report", str(store), "--json"]).stdout)
    diagnosis = as_json["diagnosis"]
    assert diagnosis["counts"]["verdicts"] == {v: verdicts.count(v) for v in set(verdicts)}
    for name in ("mu_k", "kb", "kt", "dt", "forcing_level"):
        values = [stored[n].diagnosis.summary["baseline"]["values"][name] for n in
                  ("groan0.wav", "groan1.wav")]  # fmt: skip
        spread = diagnosis["calibration"][name]
        assert spread["count"] == 2 and spread["p50"] == pytest.approx(np.median(values))
        assert spread["min"] == min(values) and spread["max"] == max(values)
        assert f"<td class=l>{name}</td>" in document
    assert diagnosis["calibration"]["kb"]["unit"] == "N m/rad"
    assert diagnosis["answer"] in document.replace("&#x27;", "'")
    text = CliRunner().invoke(cli, ["report", str(store)]).output
    assert "diagnosis: 2 diagnosed, 1 no groan, 0 failed, 0 not run" in text
    for verdict in set(verdicts):  # "1 recording", "2 recordings"
        n = verdicts.count(verdict)
        assert f"  {verdict}: {n} recording{'' if n == 1 else 's'} ({50 * n} %)" in text
    assert diagnosis["answer"] in text


def test_summary_file_has_the_verdicts(campaign, tmp_path):
    _, data, store, _ = campaign
    summary = tmp_path / "s.json"
    result = CliRunner().invoke(
        cli, ["batch", str(data), "-o", str(store), "-j", "1", "--diagnose",
              "--summary", str(summary)]
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    rows = {Path(r["recording"]).name: r for r in json.loads(summary.read_text())["recordings"]}
    assert rows["idle.wav"]["diagnosis"] == "no groan" and rows["idle.wav"]["verdict"] is None
    stored = _by_name(store)
    assert rows["groan0.wav"]["verdict"] == stored["groan0.wav"].diagnosis.verdict
    assert "verdicts:" in result.output and "diagnosis: 2 diagnosed" in result.output


def test_a_failed_diagnosis_is_listed_exits_1_and_is_retried(campaign, tmp_path):
    _, data, _, _ = campaign
    store = tmp_path / "c.h5"
    args = ["batch", str(data), "-o", str(store), "-j", "1", "--diagnose",
            "--diagnose-channel", "rotor"]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1, result.output
    failed = [line for line in result.output.splitlines() if line.startswith("FAILED diagnose")]
    assert len(failed) == 2 and all("rotor" in line for line in failed)
    stored = _by_name(store)
    assert stored["groan0.wav"].status == "ok" and stored["groan0.wav"].diagnosis.status == "failed"
    assert stored["idle.wav"].diagnosis.status == "no groan"
    assert not list(CampaignStore(store).diagnosis_dir.glob("*.h5"))  # not cached: retried
    assert CliRunner().invoke(cli, args).output.count("FAILED diagnose") == 2


def test_worker_says_no_groan_for_a_channel_without_groan_and_fails_on_a_missing_one(tiny):
    path = SAMPLES / "idle.wav"
    settings = DiagnoseSettings()
    task = DiagnoseTask(str(path), content_hash(path), settings, settings.settings_hash)
    outcome = run_diagnosis(task)
    assert outcome.status == "no groan" and "no groan on channel 'caliper'" in outcome.reason
    missing = DiagnoseSettings(channel="nosuch")
    outcome = run_diagnosis(DiagnoseTask(str(path), "0" * 64, missing, missing.settings_hash))
    assert outcome.status == "failed" and outcome.reason.startswith(str(path))
    assert "nosuch" in outcome.reason and not outcome.cached


def test_bad_diagnose_options_are_refused_before_the_run(campaign, tmp_path):
    _, data, _, _ = campaign
    store = tmp_path / "c.h5"
    runner = CliRunner()
    usage = runner.invoke(cli, ["batch", str(data), "-o", str(store), "--candidate", "stribeck"])
    assert usage.exit_code == 2 and "need --diagnose" in usage.output
    unknown = runner.invoke(
        cli, ["batch", str(data), "-o", str(store), "--diagnose", "--candidate", "nosuch"]
    )
    assert unknown.exit_code == 1 and "nosuch" in unknown.output
    config = tmp_path / "c.toml"
    config.write_text("[diagnose]\nbaseline_budgett = 3\n")
    typo = runner.invoke(
        cli, ["batch", str(data), "-o", str(store), "--diagnose", "--config", str(config)]
    )
    assert typo.exit_code == 1 and "baseline_budgett" in typo.output and str(config) in typo.output
    config.write_text("[diagnose]\ncandidates = 3\n")
    wrong = runner.invoke(
        cli, ["batch", str(data), "-o", str(store), "--diagnose", "--config", str(config)]
    )
    assert wrong.exit_code == 1 and "not a list of names" in wrong.output
    assert not store.exists()


def _diagnosed(index: int, verdict: str, params: dict, values: dict) -> StoredRecording:
    candidates = [{"effect": verdict, "params": {**params, "model": {"kb": 1.0}}}]
    summary = {"verdict": verdict, "fitted_error": 0.05, "candidates": candidates,
               "baseline": {"error": 0.2, "values": values, "fixed": []}}  # fmt: skip
    outcome = DiagnoseOutcome(f"r{index}.wav", "k", "c", "ok", verdict, "why", summary)
    events = [{"id": 1, "kind": "groan"}]
    return StoredRecording(index, f"r{index}.wav", "ok", "", tables={"events": events},
                           diagnosis=outcome)  # fmt: skip


def test_causes_count_verdicts_and_spread_the_fitted_parameters():
    recordings = [
        _diagnosed(0, "stribeck", {"vs": 0.01, "delta": 0.3}, {"kb": 60000.0, "dt": 200.0}),
        _diagnosed(1, "stribeck", {"vs": 0.03, "delta": 0.5}, {"kb": 70000.0, "dt": 400.0}),
        _diagnosed(2, "stribeck", {"vs": 0.02, "delta": 0.4}, {"kb": 65000.0, "dt": 300.0}),
        _diagnosed(3, "none", {}, {"kb": 80000.0, "dt": 600.0}),
        StoredRecording(4, "r4.wav", "ok", "", tables={"events": []},
                        diagnosis=DiagnoseOutcome("r4.wav", "k", "c", "no groan",
                                                  reason=NO_GROAN_EVENT)),
        StoredRecording(5, "r5.wav", "failed", "r5.wav: unreadable"),
    ]  # fmt: skip
    causes = campaign_causes(Campaign(Path("c.h5"), {"diagnose_settings": "{}"}, recordings))
    assert causes.counts["verdicts"] == {"stribeck": 3, "none": 1}
    assert causes.counts["n_diagnosed"] == 4 and causes.counts["n_no_groan"] == 1
    assert causes.counts["n_with_groan_event"] == 4
    vs = causes.effect_parameters["stribeck"]["vs"]
    assert vs["count"] == 3 and vs["p50"] == pytest.approx(0.02) and vs["unit"] == "rad/s"
    assert vs["min"] == 0.01 and vs["max"] == 0.03 and "model" not in causes.effect_parameters
    assert list(causes.effect_parameters) == ["stribeck"]  # none names no effect
    assert causes.calibration["dt"]["p50"] == pytest.approx(350.0)
    assert causes.calibration_by_verdict["stribeck"]["kb"] == pytest.approx(65000.0)
    assert causes.calibration_by_verdict["none"]["dt"] == 600.0
    assert causes.answer.startswith("Several causes over 4 diagnosed recordings: stribeck on 3")
    assert "none (the calibrated baseline model explains it) on 1 (25 %)" in causes.answer
    reduction = causes.verdicts[0]["reduction"]["p50"]
    assert reduction == pytest.approx(0.75)
    assert campaign_causes(Campaign(Path("c.h5"), {}, recordings[4:])) is not None
    assert campaign_causes(Campaign(Path("c.h5"), {}, [recordings[5]])) is None


def test_answer_for_one_cause_and_for_none():
    assert answer_text([("caliper_mode", 7)], 7) == (
        "One cause: caliper_mode on all 7 diagnosed recordings."
    )
    assert answer_text([], 0).startswith("No recording was diagnosed")


def test_dask_scheduler_diagnoses_like_local_workers(campaign, tmp_path):
    """A run on a Dask cluster resumes the local run's store: the one diagnosis it runs
    (its part removed) equals the local one."""
    distributed = pytest.importorskip("distributed")
    _, data, store, _ = campaign
    local = _by_name(store)
    other = tmp_path / "d.h5"
    shutil.copytree(f"{store}.parts", f"{other}.parts")
    (CampaignStore(other).diagnosis_dir / f"{local['groan1.wav'].diagnosis.key}.h5").unlink()
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        result = CliRunner().invoke(
            cli, ["batch", str(data), "-o", str(other), "--diagnose", "--json",
                  "--scheduler", cluster.scheduler_address]
        )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["diagnosis"]["n_diagnosed_now"] == 1
    remote = _by_name(other)
    for name in ("groan0.wav", "groan1.wav"):
        assert remote[name].diagnosis.verdict == local[name].diagnosis.verdict
        assert remote[name].diagnosis.fitted_error == pytest.approx(
            local[name].diagnosis.fitted_error, rel=1e-9
        )


@pytest.mark.slow
def test_heldout_smoke_campaign_with_default_settings(tmp_path):
    """The held-out smoke set (3 recordings made outside groanmeter, 8 s, 2 releases) with
    diagnose's default settings and banks: a diagnosis per recording, resumable, reported."""
    from tests.heldout.generator import generate_set

    data = tmp_path / "smoke"
    generate_set("smoke", data, jobs=2)
    store = tmp_path / "c.h5"
    args = ["batch", str(data), "-o", str(store), "-j", "2", "--diagnose", "--json"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    diagnosis = json.loads(result.stdout)["diagnosis"]
    assert diagnosis["counts"]["n_recordings"] == 3
    assert diagnosis["counts"]["n_diagnosed"] + diagnosis["counts"]["n_no_groan"] == 3
    for rec in open_campaign(store).recordings:
        assert rec.diagnosis.status in ("ok", "no groan")
        if rec.diagnosis.status == "ok":
            assert rec.diagnosis.verdict in VERDICTS
            assert rec.diagnosis.summary["settings"] == DiagnoseSettings().settings.to_dict()
    again = json.loads(CliRunner().invoke(cli, args).stdout)["diagnosis"]
    assert again["n_diagnosed_now"] == 0
    report = CliRunner().invoke(cli, ["report", str(store), "-o", str(tmp_path / "r.html")])
    assert report.exit_code == 0 and "Diagnosis per recording" in (tmp_path / "r.html").read_text()
