"""``ladjax study``: the §5 experiment over a grid or a random sample of settings (argument
parsing and output only; the work is :mod:`ladjax.experiments.study`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ladjax.commands._sizes import size_options
from ladjax.commands.reproduce import CourseParam, GateParam, sized_config

OUTPUTS = ("study.csv", "study.json", "study_pareto.png")


def parse_axis(text: str) -> tuple[str, float, float, int | None]:
    """``field=a:b:n`` (``n`` values from ``a`` to ``b``), ``field=a:b`` (a range for
    ``--random``) or ``field=v`` (one value) -> ``(field, a, b, n)``."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise click.BadParameter(f"{text!r}: expected FIELD=A:B:N, FIELD=A:B or FIELD=VALUE")
    parts = spec.split(":")
    try:
        if len(parts) == 1:
            v = float(parts[0])
            return name, v, v, 1
        if len(parts) in (2, 3):
            a, b = float(parts[0]), float(parts[1])
            n = int(parts[2]) if len(parts) == 3 else None
            if n is not None and n < 1:
                raise ValueError
            return name, a, b, n
    except ValueError:
        pass
    raise click.BadParameter(
        f"{text!r}: expected FIELD=A:B:N (N >= 1 values from A to B), FIELD=A:B or FIELD=VALUE"
    )


@click.command("study")
@click.option(
    "--grid",
    "axes",
    multiple=True,
    metavar="FIELD=A:B:N",
    help="Sweep FIELD over N values from A to B (repeat for a grid). FIELD: a traced "
    "LADConfig field (w_h, eps, rho, when_w_gen, how_l_user, when_amplitude ...) or a "
    "simulator setting (clamp, omega_max, onset_low, onset_high). With --random, FIELD=A:B "
    "is the range to draw from.",
)
@click.option(
    "--random",
    "n_random",
    type=click.IntRange(min=1),
    default=None,
    help="Draw this many configurations uniformly from the --grid ranges.",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=int,
    help="Seed of the episodes, the permutations and --random.",
)
@click.option(
    "--course",
    type=CourseParam(),
    default="sim",
    show_default=True,
    help="sim, real, fig3a, fig3b or the path of a course's MJCF file.",
)
@click.option(
    "--quick",
    is_flag=True,
    help="The small settings of `ladjax reproduce --quick` for every configuration.",
)
@size_options
@click.option(
    "--assist-max-var",
    type=GateParam(),
    default="auto",
    show_default=True,
    help="Confidence gate, as for `ladjax reproduce`.",
)
@click.option(
    "--single/--no-single",
    default=True,
    show_default=True,
    help="Also run the single-expert comparison (K_max = 1).",
)
@click.option(
    "--chunk",
    type=click.IntRange(min=1),
    default=None,
    help="Configurations a train/test call [all of a simulator setting]; finished "
    "chunks are kept and a study run again resumes from them.",
)
@click.option(
    "--best",
    type=click.IntRange(min=0),
    default=3,
    show_default=True,
    help="Save the models of this many best configurations (for ladjax run --model).",
)
@click.option(
    "--output", "-o", default="out/study", show_default=True, type=click.Path(file_okay=False)
)
@click.option("--force", is_flag=True, help="Overwrite the outputs of a finished study.")
@click.option("--plot/--no-plot", default=True, show_default=True, help="Write the figures.")
def command(
    axes,
    n_random,
    seed,
    course,
    quick,
    demos,
    permutations,
    laps,
    seconds,
    k_max,
    capacity,
    adapt,
    assist_max_var,
    single,
    chunk,
    best,
    output,
    force,
    plot,
):
    """Run the paper's §5 experiment for every configuration of a grid or a random sample.

    Each configuration runs what `ladjax reproduce` runs (demonstrations, train/test over the
    permutations, the confidence gate, closed-loop laps, the eight checks). Writes
    study.csv and study.json (one row a configuration: every metric and check), heat maps
    over the first two swept fields, a Pareto plot of lap time against assistance, and the
    best configurations' models (best-1.npz ...) to OUTPUT. Compiled programs are cached in
    ~/.cache/ladjax/jax (see ladjax.experiments.cache).
    """
    import numpy as np

    from ladjax.experiments.cache import enable_compilation_cache, fast_gpu_compiles

    fast_gpu_compiles()  # before JAX starts its backend
    from ladjax.experiments.reproduce import to_jsonable
    from ladjax.experiments.study import (
        check_fields,
        grid_values,
        machine,
        model_of,
        random_values,
        run_study,
        save_best_models,
        write_figures,
        write_table,
    )

    parsed = [parse_axis(a) for a in axes]
    try:
        check_fields([p[0] for p in parsed])
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--grid") from err
    if len({p[0] for p in parsed}) != len(parsed):
        raise click.BadParameter("a field is given twice", param_hint="--grid")
    if n_random is not None:
        values = random_values({p[0]: (p[1], p[2]) for p in parsed}, n_random, seed)
    else:
        missing = [f"{p[0]}" for p in parsed if p[3] is None]
        if missing:
            raise click.BadParameter(
                f"{', '.join(missing)}: a grid axis needs FIELD=A:B:N (a range A:B is for "
                "--random)",
                param_hint="--grid",
            )
        values = grid_values(
            {p[0]: np.round(np.linspace(p[1], p[2], p[3]), 10).tolist() for p in parsed}
        )
    out = Path(output)
    done = [name for name in OUTPUTS if (out / name).exists()]
    if done and not force:
        raise click.ClickException(
            f"{out / done[0]} exists: a finished study is there; pass --force to overwrite "
            "it or choose another --output"
        )

    cfg = sized_config(
        quick=quick,
        assist_max_var=assist_max_var,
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
    try:
        for v in values:  # every configuration must be a valid model
            model_of(cfg.model, v)
    except (TypeError, ValueError) as err:
        raise click.BadParameter(str(err)) from err

    from tqdm.auto import tqdm

    enable_compilation_cache()
    out.mkdir(parents=True, exist_ok=True)

    def progress(desc, total):
        return tqdm(desc=desc, total=total, dynamic_ncols=True, leave=True)

    try:
        res = run_study(
            cfg, values, chunk=chunk, folder=out, progress=progress, keep_summaries=False
        )
    except ValueError as err:
        raise click.ClickException(str(err).splitlines()[0]) from err
    files = write_table(res.rows, res.fields, out)
    meta = {
        "experiment": "Soh & Demiris 2015, §5 simulation, as a study",
        "config": cfg.as_dict(),
        "n_configurations": len(values),
        "fields": res.fields,
        "timing": res.timing,
        "machine": machine(),
    }
    table = json.loads((out / "study.json").read_text())
    (out / "study.json").write_text(json.dumps(to_jsonable({**meta, **table}), indent=1))
    if plot:
        try:
            files += write_figures(res.rows, res.fields, out)
        except ImportError:
            click.echo(
                "matplotlib not installed: no figures (pip install 'ladjax[plot]')", err=True
            )
    if best:
        files += save_best_models(cfg, values, res.rows, best, out, chunk=res.timing["chunk"])
    t = res.timing
    click.echo(
        f"\nladjax study — {len(values)} configurations of {cfg.n_demos} demonstrations, "
        f"{cfg.n_permutations} permutations, {cfg.n_laps} laps; {t['total_s']:.0f} s "
        f"({t['chunks_run']} chunks run, {t['chunks_loaded']} resumed)"
    )
    passed = sum(r["checks_passed"] == 8 for r in res.rows)
    click.echo(f"  all eight checks pass in {passed} of {len(values)} configurations")
    for f in files:
        click.echo(f"  wrote {f}")
