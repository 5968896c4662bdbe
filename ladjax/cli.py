"""The ``ladjax`` command. Argument parsing and output only; the work lives in the library.

Each subcommand is a click command in its own module under :mod:`ladjax.commands`, imported
only when it runs (so ``ladjax --help`` is fast and a subcommand's optional dependencies —
MuJoCo, python-can — are needed only by that subcommand). To add one, write
``ladjax/commands/<name>.py`` defining ``command`` and add a line to ``SUBCOMMANDS``.
"""

from __future__ import annotations

import importlib

import click

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    # name: (module defining `command`, one-line help)
    "reproduce": (
        "ladjax.commands.reproduce",
        "The paper's §5 simulation experiment (the main job).",
    ),
    "experiment": (
        "ladjax.commands.experiment",
        "Beyond the paper: latent h, blended control, cross-course generalisation.",
    ),
    "study": ("ladjax.commands.study", "The §5 experiment over a grid or sample of settings."),
    "demo": ("ladjax.commands.demo", "Online learning on a synthetic stream (the first job)."),
    "simulate": ("ladjax.commands.simulate", "Simulated wheelchair demonstrations (MJX)."),
    "record": ("ladjax.commands.record", "Record a demonstration (or import a log) to MCAP."),
    "replay": (
        "ladjax.commands.replay",
        "Replay a recording through the LAD step; check it bitwise.",
    ),
    "train": (
        "ladjax.commands.train",
        "Train a LAD model offline on recorded demonstrations; save it.",
    ),
    "export": (
        "ladjax.commands.export",
        "Export a recording to a ROS 2 bag with standard message types.",
    ),
    "run": (
        "ladjax.commands.run",
        "Run a paired-haptic session with the LAD model (simulated or real devices).",
    ),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in SUBCOMMANDS:
            return None
        module, _ = SUBCOMMANDS[name]
        try:
            mod = importlib.import_module(module)
        except ImportError as err:  # an optional extra is missing
            raise click.ClickException(
                f"`ladjax {name}` needs a dependency that is not installed ({err}). "
                "Install the matching extra, e.g. `pip install 'ladjax[sim,plot]'`."
            ) from err
        return mod.command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, SUBCOMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ladjax")
def main() -> None:
    """ladjax: Learning Assistance by Demonstration in JAX."""


if __name__ == "__main__":
    main()
