"""``ladjax record``: record a (simulated) demonstration session, in which the LAD model
learns, or import a log, to MCAP."""

from __future__ import annotations

import click

from ladjax.commands._paths import check_output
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
    from ladjax.io.importers import import_can_log, import_rosbag

    if from_can_log and from_rosbag:
        raise click.UsageError("give at most one of --from-can-log and --from-rosbag")
    force = options["force"]
    check_output(out, force, "--out")
    if from_can_log or from_rosbag:
        # the output is created only when the whole log was read: a failure leaves
        # whatever was at --out as it was
        try:
            if from_can_log:
                counts = import_can_log(from_can_log, out, overwrite=force)
            else:
                counts = import_rosbag(from_rosbag, out, overwrite=force)
        except (ImportError, OSError, ValueError) as err:
            raise click.ClickException(str(err)) from err
        except Exception as err:  # a parser's own error on a file it cannot read
            name = from_can_log or from_rosbag
            raise click.ClickException(f"{name}: cannot be imported: {err!r}") from err
        if from_can_log:
            click.echo(f"imported {counts['frames']} frames ({counts['accepted']} valid) to {out}")
        else:
            click.echo(f"imported {counts} messages to {out}")
        return
    summary = run_session("demonstrate", out, record_hint="--out", **options)
    click.echo(session_report(summary))
    click.echo(f"recorded to {out}")
    if summary.get("saved_model"):
        click.echo(f"saved the model to {summary['saved_model']}")
