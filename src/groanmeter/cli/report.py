"""``groanmeter report``: campaign statistics of a batch store, as HTML and/or JSON."""

from __future__ import annotations

from pathlib import Path

import click

from groanmeter.cli.options import HTML_NAME, echo_json, json_option


@click.command("report")
@click.argument("store", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    callback=HTML_NAME,
    default=None,
    help="Write a self-contained HTML report (figures embedded).",
)
@click.option(
    "--metric", default="sqrt_Q4", show_default=True, help="Severity metric of each event."
)
@click.option(
    "--channel", default=None, metavar="NAME", help="Severity channel. Default: most rated."
)
@click.option(
    "--releases-per-recording",
    type=click.IntRange(min=1),
    default=None,
    help="Brake releases per test (procedure) for the release occurrence; "
    "default: detected event windows.",
)
@click.option("--title", default=None, help="Report title. Default: the store's name.")
@json_option
def command(store, output, metric, channel, releases_per_recording, title, as_json):
    """Occurrence, events per recording, frequency and severity of a campaign STORE.

    STORE is the HDF5 file written by ``groanmeter batch``. Occurrence is the
    fraction of recordings with a groan event and the fraction of brake
    releases (detected event windows, or --releases-per-recording) with groan.

    A store of ``batch --diagnose`` also gets the diagnoses across the
    campaign: which effect explains the groan, on how many recordings, with
    what parameters; how the calibrated baseline (mu_k, kb, kt, dt, level)
    spreads; the verdict of every recording.
    """
    from groanmeter.batch.causes import campaign_causes
    from groanmeter.batch.report import build_report
    from groanmeter.batch.stats import campaign_stats
    from groanmeter.batch.store import open_campaign
    from groanmeter.io.outputs import check_output_path

    if output is not None:
        check_output_path(output, inputs=[store])
    campaign = open_campaign(store)
    stats = campaign_stats(
        campaign, metric=metric, channel=channel, releases_per_recording=releases_per_recording
    )
    causes = campaign_causes(campaign)
    if output is not None:
        build_report(stats, title=title or f"Campaign {store.name}", causes=causes).write(output)
        click.echo(f"report -> {output}", err=True)
    if as_json:
        echo_json({**stats.to_dict(), "diagnosis": None if causes is None else causes.to_dict()})
        return
    t, occ = stats.totals, stats.occurrence
    sev = stats.severity
    frac = occ["fraction_of_recordings"]
    frac_rel = occ["fraction_of_releases"]
    click.echo(
        f"recordings {t['n_recordings']} (ok {t['n_ok']}, failed {t['n_failed']}, "
        f"not run {t['n_pending']})"
    )
    click.echo(f"events {t['n_events']} (groan {t['n_groan_events']}, creak {t['n_creak_events']})")
    click.echo(
        "occurrence: "
        + ("-" if frac is None else f"{100 * frac:.1f} %")
        + " of recordings, "
        + ("-" if frac_rel is None else f"{100 * frac_rel:.1f} %")
        + f" of {t['n_releases']} brake releases ({occ['release_definition']})"
    )
    for name, dist in stats.distributions.items():
        if dist.get("count"):
            click.echo(
                f"{name}: n={dist['count']} median {dist['p50']:.4g} "
                f"p10 {dist['p10']:.4g} p90 {dist['p90']:.4g} max {dist['max']:.4g}"
            )
    click.echo(f"severity: {sev['metric']} on {sev['channel']} {sev['unit']}".rstrip())
    if causes is not None:
        _echo_causes(causes)


def _echo_causes(causes) -> None:
    """The diagnoses in text: counts, verdicts, named effects' parameters, calibration."""
    c = causes.counts
    click.echo(
        f"diagnosis: {c['n_diagnosed']} diagnosed, {c['n_no_groan']} no groan, "
        f"{c['n_failed']} failed, {c['n_pending']} not run"
    )
    for v in causes.verdicts:
        n = v["n_recordings"]
        click.echo(
            f"  {v['verdict']}: {n} recording{'' if n == 1 else 's'} ({100 * v['fraction']:.0f} %)"
        )
    for effect, params in causes.effect_parameters.items():
        for name, d in params.items():
            if d.get("count") == 1:  # one recording: its value, not a spread
                click.echo(f"  {effect}.{name}: {d['p50']:.4g} {d['unit']}".rstrip())
            elif d.get("count"):
                click.echo(
                    f"  {effect}.{name}: median {d['p50']:.4g} p10 {d['p10']:.4g} "
                    f"p90 {d['p90']:.4g} {d['unit']}".rstrip()
                )
    for name, d in causes.calibration.items():
        if d.get("count"):
            click.echo(
                f"calibrated {name}: n={d['count']} median {d['p50']:.4g} p10 {d['p10']:.4g} "
                f"p90 {d['p90']:.4g} {d['unit']}".rstrip()
            )
    click.echo(causes.answer)
