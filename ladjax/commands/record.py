"""``ladjax record``: record a (simulated) demonstration session, in which the LAD model
learns, or import a log, to MCAP."""

from __future__ import annotations

import click

from ladjax.commands.run import run_session, session_options, session_report


@click.command("record")
@session_options
@click.option(
    "--out", "out", type=click.Path(dir_okay=False), required=True, help="Output MCAP file."
)
@click.option(
    "--from-can-log",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Import a python-can log (.blf/.asc/candump .log) instead of recording.",
)
@click.option(
    "--from-rosbag",
    type=click.Path(exists=True),
    default=None,
    help="Import a ROS bag (needs rosbags) instead of recording.",
)
def command(out, from_can_log, from_rosbag, **options):
    """Record a demonstration session (simulated devices; the LAD model learns from the
    demonstrator) to an MCAP file, or import a log."""
    from ladjax.io import record as rec

    if from_can_log and from_rosbag:
        raise click.UsageError("give at most one of --from-can-log and --from-rosbag")
    if from_can_log:
        counts = rec.import_can_log(from_can_log, out)
        click.echo(f"imported {counts['frames']} frames ({counts['accepted']} valid) to {out}")
        return
    if from_rosbag:
        try:
            counts = rec.import_rosbag(from_rosbag, out)
        except ImportError as err:
            raise click.ClickException(str(err)) from err
        click.echo(f"imported {counts} messages to {out}")
        return
    summary = run_session("demonstrate", out, **options)
    click.echo(session_report(summary))
    click.echo(f"recorded to {out}")
    if summary.get("saved_model"):
        click.echo(f"saved the model to {summary['saved_model']}")
