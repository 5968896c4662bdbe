"""``ladjax experiment``: the beyond-the-paper experiments (argument parsing and output only;
the protocols are in :mod:`ladjax.experiments.beyond`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

EXPECTED = {
    "latent-h": lambda c: [
        f"latent_h_{c}.json",
        f"latent_h_{c}_estimate.png",
        f"latent_h_{c}_auc.png",
    ],
    "blend": lambda cs: ["blend.json", *[f"blend_{c}.png" for c in cs]],
    "cross-course": lambda _: ["cross_course.json", "cross_course.png"],
    "experts": lambda c: [f"experts_{c}.json", f"experts_{c}.png"],
}


def _common(f):
    f = click.option("--quick", is_flag=True, help="Small settings: minutes on a 2-core CPU.")(f)
    f = click.option(
        "--demos", type=click.IntRange(min=2), default=None, help="Demonstrations [10]."
    )(f)
    f = click.option(
        "--permutations", type=click.IntRange(min=1), default=None, help="Random orders [15]."
    )(f)
    f = click.option(
        "--laps", type=click.IntRange(min=1), default=None, help="Closed-loop laps [20]."
    )(f)
    f = click.option(
        "--k-max", type=click.IntRange(min=1), default=None, help="Experts per mixture [50]."
    )(f)
    f = click.option("--seed", default=0, show_default=True, type=int)(f)
    f = click.option(
        "--output", "-o", default="out/beyond", show_default=True, type=click.Path(file_okay=False)
    )(f)
    f = click.option(
        "--plot/--no-plot", default=True, show_default=True, help="Write the figures."
    )(f)
    f = click.option("--overwrite", is_flag=True, help="Replace existing outputs in OUTPUT.")(f)
    return f


def _config(cls, quick, demos, permutations, laps, k_max, seed, **extra):
    base = cls.quick() if quick else cls()
    changes = {"seed": seed, **extra}
    for key, value in (("n_demos", demos), ("n_permutations", permutations), ("n_laps", laps)):
        if value is not None:
            changes[key] = value
    try:
        if k_max is not None:
            changes["model"] = base.model.replace(k_max=k_max)
        return dataclasses.replace(base, **changes)
    except (TypeError, ValueError) as err:
        raise click.BadParameter(str(err)) from err


def _check_free(out: Path, names: list[str], overwrite: bool, plot: bool) -> None:
    """Refuse to start when an output would replace an existing file (unless asked)."""
    if overwrite:
        return
    names = names if plot else [n for n in names if n.endswith(".json")]
    taken = [n for n in names if (out / n).exists()]
    if taken:
        raise click.ClickException(
            f"{out}: {', '.join(taken)} exist(s); pass --overwrite or another --output"
        )


def _progress(desc, total):
    from tqdm.auto import tqdm

    return tqdm(desc=desc, total=total, dynamic_ncols=True, leave=True)


def _finish(name, module, summary, arrays, out: Path, plot: bool, overwrite: bool):
    from ladjax.experiments.beyond.common import write_json

    path = write_json(out / f"{name}.json", summary, overwrite=True)  # before the figures
    files = []
    if plot:
        try:
            files = [str(p) for p in module.write_figures(summary, arrays, out)]
        except ImportError:
            click.echo(
                "matplotlib not installed: no figures (pip install 'ladjax[plot]')", err=True
            )
        summary["figures"] = [Path(f).name for f in files]
        write_json(path, summary, overwrite=True)
    m = summary["machine"]
    click.echo(
        f"\nladjax experiment {name.replace('_', '-')} — {m['backend']} ({m['device']}), "
        f"{summary['timing_s']:.0f} s"
    )
    click.echo(module.format_table(summary))
    click.echo(f"\n  wrote {path}")
    for f in files:
        click.echo(f"  wrote {f}")


@click.group("experiment")
def command() -> None:
    """Experiments beyond the paper: latent h, blended control, cross-course generalisation.

    Each writes a JSON summary and figures to OUTPUT (an existing file there is an error
    unless --overwrite) and prints a table.
    """


@command.command("latent-h")
@click.option("--course", type=click.Choice(["fig3a", "fig3b"]), default="fig3a", show_default=True)
@_common
def latent_h(course, quick, demos, permutations, laps, k_max, seed, output, plot, overwrite):
    """When/How-to-Help learned without the button: p(h) estimated from the rig."""
    from ladjax.experiments.beyond import latent_h as mod

    cfg = _config(mod.LatentConfig, quick, demos, permutations, laps, k_max, seed, course=course)
    out = Path(output)
    _check_free(out, EXPECTED["latent-h"](course), overwrite, plot)
    out.mkdir(parents=True, exist_ok=True)
    summary, arrays = mod.run_latent_h(cfg, progress=_progress)
    _finish(f"latent_h_{course}", mod, summary, arrays, out, plot, overwrite)


@command.command("blend")
@click.option(
    "--course",
    "courses",
    type=click.Choice(["fig3a", "fig3b"]),
    multiple=True,
    help="Course(s) to drive [both].",
)
@_common
def blend(courses, quick, demos, permutations, laps, k_max, seed, output, plot, overwrite):
    """Blended policies (probability, confidence) against the paper's switch, closed loop."""
    from ladjax.experiments.beyond import blend as mod

    extra = {"courses": tuple(courses)} if courses else {}
    cfg = _config(mod.BlendConfig, quick, demos, permutations, laps, k_max, seed, **extra)
    out = Path(output)
    _check_free(out, EXPECTED["blend"](cfg.courses), overwrite, plot)
    out.mkdir(parents=True, exist_ok=True)
    summary, arrays = mod.run_blend(cfg, progress=_progress)
    _finish("blend", mod, summary, arrays, out, plot, overwrite)


@command.command("cross-course")
@click.option(
    "--pair",
    "pairs",
    multiple=True,
    metavar="TRAIN:TEST",
    help="A (train, test) pair, e.g. fig3a:fig3b or fig3a+variants:fig3b (repeatable) "
    "[both directions, in-course references, and with variants].",
)
@click.option(
    "--variants/--no-variants",
    default=True,
    show_default=True,
    help="Also train on each course with variant courses of our own making.",
)
@_common
def cross_course(
    pairs, variants, quick, demos, permutations, laps, k_max, seed, output, plot, overwrite
):
    """Train on one course, test on the other (both directions), with the reproduction's
    metrics."""
    from ladjax.experiments.beyond import cross_course as mod

    extra = {}
    if pairs:
        bad = [p for p in pairs if p.count(":") != 1]
        if bad:
            raise click.BadParameter(f"expected TRAIN:TEST, got {bad[0]!r}", param_hint="--pair")
        extra["pairs"] = tuple(tuple(p.split(":")) for p in pairs)
    cfg = _config(mod.CrossConfig, quick, demos, permutations, laps, k_max, seed, **extra)
    if not variants:
        cfg = dataclasses.replace(
            cfg, pairs=tuple(p for p in cfg.pairs if not p[0].endswith("+variants"))
        )
    out = Path(output)
    _check_free(out, EXPECTED["cross-course"](None), overwrite, plot)
    out.mkdir(parents=True, exist_ok=True)
    summary, arrays = mod.run_cross_course(cfg, progress=_progress)
    _finish("cross_course", mod, summary, arrays, out, plot, overwrite)


@command.command("experts")
@click.option("--course", type=click.Choice(["fig3a", "fig3b"]), default="fig3a", show_default=True)
@_common
def experts(course, quick, demos, permutations, laps, k_max, seed, output, plot, overwrite):
    """The expert count at Table 1's w_gen: the paper's spawn test against a spread-aware one
    (the full reproduction once per test)."""
    from ladjax.experiments.beyond import experts as mod
    from ladjax.experiments.reproduce import default_model

    extra = {"course": course}
    if k_max is not None or quick:
        extra["model"] = default_model(k_max=k_max or 10)
    cfg = _config(mod.ExpertsConfig, quick, demos, permutations, laps, None, seed, **extra)
    out = Path(output)
    _check_free(out, EXPECTED["experts"](course), overwrite, plot)
    out.mkdir(parents=True, exist_ok=True)
    summary, arrays = mod.run_experts(cfg, progress=_progress)
    _finish(f"experts_{course}", mod, summary, arrays, out, plot, overwrite)
