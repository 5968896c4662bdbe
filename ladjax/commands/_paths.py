"""Checks shared by the subcommands, made before any work starts: output paths (an existing
file is refused unless ``--force``), finite numbers, and the one-line user errors."""

from __future__ import annotations

import math
import os

import click

from ladjax.data.atomic import write_atomic

force_option = click.option(
    "--force",
    is_flag=True,
    help="Replace existing output files (each only once its new content is complete).",
)


def check_output(path, force: bool, hint: str) -> None:
    """Refuse an output path before the work: a missing folder, a folder in its place, or
    an existing file without ``--force`` (usage errors, exit status 2)."""
    if path is None:
        return
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise click.BadParameter(f"{path}: no such folder ({parent})", param_hint=hint)
    if os.path.isdir(path):
        raise click.BadParameter(f"{path}: is a folder, expected a file", param_hint=hint)
    if os.path.lexists(path) and not force:
        raise click.BadParameter(
            f"{path}: exists; pass --force to replace it (the old file stays until the new "
            "one is complete)",
            param_hint=hint,
        )


def positive_finite(ctx: click.Context, param: click.Parameter, value):
    """Click callback: a finite number > 0 (``nan`` and ``inf`` parse as floats)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"expected a finite number > 0, got {value!r}")
    return value


def nonnegative_finite(ctx: click.Context, param: click.Parameter, value):
    """Click callback: a finite number >= 0."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"expected a finite number >= 0, got {value!r}")
    return value


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename,
    so an interrupted write leaves the old file (or none), never a half-written one."""
    write_atomic(path, lambda f: f.write(text), binary=False, suffix=".tmp")
