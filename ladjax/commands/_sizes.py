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


def size_changes(
    *,
    course: str,
    seed: int,
    single: bool,
    demos: int | None,
    permutations: int | None,
    laps: int | None,
    seconds: float | None,
    k_max: int | None,
    capacity: int | None,
    adapt: bool | None,
) -> tuple[dict, dict]:
    """The ``ReproduceConfig`` and model changes the size options ask for.

    Returns ``(changes, model)``: keyword changes for ``ReproduceConfig.replace`` and for
    its ``model.replace``. An option left unset (``None``) keeps the base config's value, so
    ``--quick`` and the full defaults both stay the starting point.
    """
    changes: dict = {"course": course, "seed": seed, "single_expert": single}
    for key, value in (
        ("n_demos", demos),
        ("n_permutations", permutations),
        ("n_laps", laps),
        ("seconds", seconds),
    ):
        if value is not None:
            changes[key] = value
    model = {
        k: v
        for k, v in (("k_max", k_max), ("capacity", capacity), ("adapt", adapt))
        if v is not None
    }
    return changes, model
