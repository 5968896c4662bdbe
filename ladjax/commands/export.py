"""``ladjax export``: a recording in another format (a ROS 2 bag with standard types)."""

from __future__ import annotations

import click


@click.command("export")
@click.argument("recording", type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--ros2",
    "bag",
    type=click.Path(),
    required=True,
    help="Write a ROS 2 bag (a folder) with standard message types to this path.",
)
@click.option(
    "--storage",
    type=click.Choice(["sqlite3", "mcap"]),
    default="sqlite3",
    show_default=True,
    help="The bag's storage plugin (sqlite3 is read by every ROS 2 release).",
)
@click.option("--force", is_flag=True, help="Replace an existing bag.")
def command(recording, bag, storage, force):
    """Export RECORDING's samples to a ROS 2 bag: LaserScan, TwistStamped (user, assistant,
    executed), Bool (h), Odometry, and ladjax's FalconState and ModelStep."""
    from ladjax.io.ros2_bag import export_ros2_bag
    from ladjax.io.ros2_messages import MissingRosbags

    try:
        counts = export_ros2_bag(recording, bag, storage=storage, overwrite=force)
    except (MissingRosbags, FileExistsError, ValueError) as err:
        raise click.ClickException(str(err)) from None
    total = sum(counts.values())
    click.echo(f"wrote {total} messages on {len(counts)} topics to {bag}")
    for topic, n in sorted(counts.items()):
        click.echo(f"  {topic}: {n}")
