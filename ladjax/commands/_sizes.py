"""The experiment-size options that ``ladjax reproduce`` and ``ladjax study`` share."""

from __future__ import annotations

import click

_OPTIONS = (
    click.option("--demos", type=click.IntRange(min=2), default=None, help="Demonstrations [10]."),
    click.option(
        "--permutations", type=click.IntRange(min=1), default=None, help="Random orders [15]."
    ),
    click.option(
        "--laps",
        type=click.IntRange(min=1),
        default=None,
        help="Closed-loop laps per condition [20].",
    ),
    click.option(
        "--seconds",
        type=click.FloatRange(min=1.0),
        default=None,
        help="Episode horizon [s] (default: 4 s per metre of course + 10 s).",
    ),
    click.option(
        "--k-max", type=click.IntRange(min=1), default=None, help="Experts per mixture [50]."
    ),
    click.option(
        "--capacity", type=click.IntRange(min=1), default=None, help="BVs per expert [50]."
    ),
    click.option(
        "--adapt/--no-adapt", default=None, help="Adapt hyper-parameters online (OIESGP) [adapt]."
    ),
)


def size_options(command):
    """``--demos --permutations --laps --seconds --k-max --capacity --adapt/--no-adapt``."""
    for option in reversed(_OPTIONS):
        command = option(command)
    return command
