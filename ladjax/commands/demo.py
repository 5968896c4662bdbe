"""``ladjax demo``: online learning on a synthetic stream, with a progress bar and a summary."""

from __future__ import annotations

import json
import os

import click
from tqdm.auto import tqdm

from ladjax.commands._paths import (
    check_output,
    force_option,
    nonnegative_finite,
    write_text_atomic,
)
from ladjax.experiments.demo import DemoConfig, run_demo


@click.command(name="demo")
@click.option(
    "--steps",
    default=20_000,
    show_default=True,
    type=click.IntRange(min=1),
    help="Samples in the stream.",
)
@click.option(
    "--capacity",
    default=50,
    show_default=True,
    type=click.IntRange(min=1),
    help="Basis vectors of the GP.",
)
@click.option(
    "--tau",
    default=10,
    show_default=True,
    type=click.IntRange(min=1),
    help="Window length (samples).",
)
@click.option(
    "--eps",
    default=1e-4,
    show_default=True,
    callback=nonnegative_finite,
    help="Relative novelty threshold.",
)
@click.option(
    "--dtype", type=click.Choice(["float32", "float64"]), default="float32", show_default=True
)
@click.option("--seed", default=0, show_default=True, help="Seed of the observation noise.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Folder for summary.json (and prediction.png with matplotlib installed).",
)
@force_option
def command(steps, capacity, tau, eps, dtype, seed, out_dir, force):
    """One-step-ahead prediction of a noisy Mackey–Glass series by a sparse online GP.

    Each sample is predicted before it is learned; the summary reports the error over the
    second half of the stream against a persistence forecast, the GP's size and speed.
    """
    try:
        cfg = DemoConfig(steps=steps, capacity=capacity, tau=tau, eps=eps, dtype=dtype, seed=seed)
    except ValueError as err:
        raise click.BadParameter(str(err)) from err
    if out_dir:  # checked before the work: a file in the way, or outputs already there
        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise click.BadParameter(f"{out_dir}: is a file, expected a folder", param_hint="--out")
        if os.path.isdir(out_dir):
            for name in ("summary.json", "prediction.png"):
                check_output(os.path.join(out_dir, name), force, "--out")
    with tqdm(total=steps, unit="step", desc="online GP", dynamic_ncols=True) as bar:
        result = run_demo(cfg, progress=bar.update)
    arrays = {k: result.pop(k) for k in ("target", "mean", "std")}
    rows = [
        ("steps", f"{result['steps']:,}  ({result['dtype']}, {result['backend']})"),
        ("basis vectors", f"{result['basis_vectors']} / {result['capacity']}"),
        ("full updates / deletions", f"{result['full_updates']:,} / {result['deletions']:,}"),
        (
            "one-step RMSE, 2nd half",
            f"{result['rmse_second_half']:.4f}"
            f"  (persistence forecast {result['rmse_persistence_second_half']:.4f})",
        ),
        ("NLPD, 2nd half", f"{result['nlpd_second_half']:.3f} nats"),
        ("finite, min variance", f"{result['finite']}, {result['min_variance']:.2e}"),
        ("compile + first chunk", f"{result['compile_and_first_chunk_s']:.2f} s"),
    ]
    if result["us_per_step_steady"] is not None:
        rows.append(("steady state", f"{result['us_per_step_steady']:.1f} us/step in lax.scan"))
    width = max(len(k) for k, _ in rows)
    click.echo("\nladjax demo — sparse online GP on Mackey–Glass")
    for k, v in rows:
        click.echo(f"  {k:<{width}}  {v}")
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        write_text_atomic(os.path.join(out_dir, "summary.json"), json.dumps(result, indent=2))
        click.echo(f"  wrote {os.path.join(out_dir, 'summary.json')}")
        try:
            _plot(arrays, os.path.join(out_dir, "prediction.png"))
            click.echo(f"  wrote {os.path.join(out_dir, 'prediction.png')}")
        except ImportError:
            click.echo("  (install ladjax[plot] for prediction.png)")


def _plot(arrays, path, last=400):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.arange(len(arrays["target"]))[-last:]
    mean, std = arrays["mean"][-last:], arrays["std"][-last:]
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(t, arrays["target"][-last:], "k.", ms=2.5, label="observed")
    ax.plot(t, mean, color="C0", lw=1.2, label="one-step prediction")
    ax.fill_between(t, mean - 2 * std, mean + 2 * std, color="C0", alpha=0.25, label="±2 sd")
    ax.set_xlabel("step")
    ax.set_ylabel("x(t)")
    ax.set_title("Sparse online GP, recursive kernel: the last steps of the stream")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
