"""``groanmeter report``: campaign statistics of a batch store, as HTML and/or JSON."""

from __future__ import annotations

from pathlib import Path

import click

from groanmeter.cli.options import echo_json, json_option


@click.command("report")
@click.argument("store", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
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
    """
    from groanmeter.batch.report import render_html
    from groanmeter.batch.stats import campaign_stats
    from groanmeter.batch.store import open_campaign
    from groanmeter.io.atomic import atomic_path
    from groanmeter.io.outputs import check_output_path

    if output is not None:
        check_output_path(output, inputs=[store])
    campaign = open_campaign(store)
    stats = campaign_stats(
        campaign, metric=metric, channel=channel, releases_per_recording=releases_per_recording
    )
    if output is not None:
        document = render_html(stats, title=title or f"Campaign {store.name}")
        with atomic_path(output) as tmp:
            tmp.write_text(document, encoding="utf-8")
        click.echo(f"report -> {output}", err=True)
    if as_json:
        echo_json(stats.to_dict())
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
