"""``ladjax reproduce``: the paper's §5 simulation experiment end to end (argument parsing and
output only; the protocol is :mod:`ladjax.experiments.reproduce`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ladjax.commands._sizes import size_changes, size_options


class GateParam(click.ParamType):
    """``auto`` (from the demonstrations), ``off`` (also ``none``: no gate) or a fixed
    fraction in ``(0, 1]``."""

    name = "auto|off|FRACTION"
    AUTO, OFF = "auto", "off"

    def convert(self, value, param, ctx):
        if isinstance(value, float) or value in (self.AUTO, self.OFF):
            return value
        text = str(value).strip().lower()
        if text in ("off", "none"):
            return self.OFF
        if text == self.AUTO:
            return self.AUTO
        try:
            x = float(text)
        except ValueError:
            self.fail(f"{value!r}: expected 'auto', 'off' or a fraction in (0, 1]", param, ctx)
        if not 0.0 < x <= 1.0:
            self.fail(f"{value!r}: expected 'auto', 'off' or a fraction in (0, 1]", param, ctx)
        return x


def sized_config(*, quick: bool, assist_max_var, model=None, **sizes):
    """The ``ReproduceConfig`` that ``--quick``, the size options
    (:func:`~ladjax.commands._sizes.size_changes`), ``--assist-max-var`` and the ``model``
    changes ask for; a bad value is a ``click.BadParameter``. Imports JAX: call it after
    :func:`~ladjax.experiments.cache.fast_gpu_compiles`."""
    from ladjax.experiments.reproduce import ReproduceConfig

    base = ReproduceConfig.quick() if quick else ReproduceConfig()
    changes, model_changes = size_changes(**sizes)
    model_changes.update(model or {})
    if assist_max_var != GateParam.AUTO:  # a fixed gate or none
        changes["gate_quantile"] = None
        off = assist_max_var == GateParam.OFF
        model_changes["assist_max_var"] = None if off else assist_max_var
    try:
        return base.replace(model=base.model.replace(**model_changes), **changes)
    except (TypeError, ValueError) as err:
        raise click.BadParameter(str(err)) from err


class CourseParam(click.ParamType):
    """A shipped course's name (or alias) or the path of an existing MJCF file."""

    name = "sim|real|fig3a|fig3b|PATH"

    def convert(self, value, param, ctx):
        from ladjax.experiments.reproduce import COURSES

        text = str(value)
        if text in COURSES or Path(text).is_file():
            return text
        self.fail(
            f"{value!r}: expected one of {', '.join(sorted(COURSES))} or an existing MJCF file",
            param,
            ctx,
        )


@click.command("reproduce")
@click.option(
    "--course",
    type=CourseParam(),
    default="sim",
    show_default=True,
    help="sim (fig3a) = the Fig. 3a simulation course; real (fig3b) = the Fig. 3b course of "
    "the haptic trials; or the path of a course's MJCF file.",
)
@click.option(
    "--quick",
    is_flag=True,
    help="Small settings (4 demonstrations, 3 permutations, 6 laps, K_max 10): "
    "a few minutes on a 2-core CPU.",
)
@size_options
@click.option(
    "--rebuild",
    type=click.Choice(["bvs", "sites"]),
    default=None,
    help="How adaptive experts follow a hyper-parameter step [bvs].",
)
@click.option(
    "--how-l-user",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="How-to-Help initial length-scale of the user features [1.0; Table 1: 0.1].",
)
@click.option(
    "--assist-max-var",
    type=GateParam(),
    default="auto",
    show_default=True,
    help="Confidence gate (not in the paper): the model assists only where V[f] < this "
    "fraction of the How-to-Help sigma_f^2. auto: the 99% quantile of V[f] / sigma_f^2 over "
    "the demonstrator's assisted steps in the demonstrations each model did not learn; off: "
    "the paper's rule; or a fixed fraction in (0, 1].",
)
@click.option(
    "--single/--no-single",
    default=True,
    show_default=True,
    help="Also run the single-expert comparison (K_max = 1).",
)
@click.option("--seed", default=0, show_default=True, type=int)
@click.option(
    "--output", "-o", default="out/reproduce", show_default=True, type=click.Path(file_okay=False)
)
@click.option("--plot/--no-plot", default=True, show_default=True, help="Write the figures.")
def command(
    course,
    quick,
    demos,
    permutations,
    laps,
    seconds,
    k_max,
    capacity,
    adapt,
    rebuild,
    how_l_user,
    assist_max_var,
    single,
    seed,
    output,
    plot,
):
    """Reproduce the paper's simulation experiment (§5: Figs. 4, 5, 6, 12).

    Records demonstrations with the scripted demonstrator in MJX, trains and tests the LAD
    model over random permutations of them (online over all but one, then test only on the
    last), runs closed-loop laps under four conditions (the last one driven by the learned
    model after a single demonstration) and prints our numbers beside the paper's. Writes
    <course>_results.json and the figures to OUTPUT.
    """
    from tqdm.auto import tqdm

    from ladjax.experiments.cache import enable_compilation_cache, fast_gpu_compiles

    fast_gpu_compiles()  # before JAX starts its backend
    from ladjax.experiments.reproduce import (
        format_table,
        run_reproduce,
        to_jsonable,
    )

    model = {k: v for k, v in (("rebuild", rebuild), ("how_l_user", how_l_user)) if v is not None}
    cfg = sized_config(
        quick=quick,
        assist_max_var=assist_max_var,
        model=model,
        course=course,
        seed=seed,
        single=single,
        demos=demos,
        permutations=permutations,
        laps=laps,
        seconds=seconds,
        k_max=k_max,
        capacity=capacity,
        adapt=adapt,
    )

    def progress(desc, total):
        return tqdm(desc=desc, total=total, dynamic_ncols=True, leave=True)

    enable_compilation_cache()
    try:
        result = run_reproduce(cfg, progress=progress)
    except (FileNotFoundError, ValueError) as err:
        if "course" not in str(err).lower():
            raise
        raise click.ClickException(str(err).splitlines()[0]) from err
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    name = result.summary["course"]
    files = []
    if plot:
        try:
            from ladjax.experiments.figures import write_figures

            files = [str(p) for p in write_figures(result, out)]
        except ImportError:
            click.echo(
                "matplotlib not installed: no figures (pip install 'ladjax[plot]')", err=True
            )
    result.summary["figures"] = [Path(f).name for f in files]  # inside OUTPUT
    path = out / f"{name}_results.json"
    path.write_text(json.dumps(to_jsonable(result.summary), indent=2))
    t = result.summary["timing"]
    m = result.summary["machine"]
    click.echo(f"\nladjax reproduce — Soh & Demiris 2015 §5, course {name}")
    click.echo(
        f"  {cfg.n_demos} demonstrations, {cfg.n_permutations} permutations, {cfg.n_laps} laps "
        f"per condition; K_max {cfg.model.k_max}, capacity {cfg.model.capacity}; "
        f"{m['backend']} ({m['device']}), {t['total_s']:.0f} s"
    )
    click.echo(format_table(result.summary))
    click.echo(f"\n  wrote {path}")
    for f in files:
        click.echo(f"  wrote {f}")
