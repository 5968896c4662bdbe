"""``ladjax simulate``: batched wheelchair demonstrations on a course (argument parsing and
output only; the work is in :mod:`ladjax.sim`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click


@click.command("simulate")
@click.option("--course", default="fig3a", show_default=True, help="fig3a, fig3b or an MJCF path.")
@click.option("--episodes", "-n", default=10, show_default=True, type=click.IntRange(min=1))
@click.option(
    "--condition",
    "-c",
    type=click.Choice(["baseline", "impaired", "demonstrator"]),
    default="demonstrator",
    show_default=True,
)
@click.option("--laps", default=1, show_default=True, type=click.IntRange(1, 3))
@click.option(
    "--seconds",
    default=None,
    type=click.FloatRange(min=1.0),
    help="Horizon [s] (default: enough for the laps).",
)
@click.option(
    "--batch",
    default=64,
    show_default=True,
    type=click.IntRange(min=1),
    help="Episodes per compiled batch.",
)
@click.option("--seed", default=0, show_default=True, type=int)
@click.option(
    "--output", "-o", default="out/simulate", show_default=True, type=click.Path(file_okay=False)
)
@click.option(
    "--plot/--no-plot",
    default=True,
    show_default=True,
    help="Write a top-down PNG (needs matplotlib).",
)
def command(course, episodes, condition, laps, seconds, batch, seed, output, plot):
    """Simulate EPISODES demonstrations of the wheelchair driver under CONDITION."""
    import jax
    import numpy as np
    from tqdm import tqdm

    from ladjax.data.demonstration import stack_demonstrations
    from ladjax.sim import (
        WheelchairEnv,
        batched_rollout,
        lap_times,
        randomized_params,
        save_rollout,
        to_demonstration,
    )

    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    try:
        env = WheelchairEnv.make(course=course)
    except (FileNotFoundError, ValueError) as err:
        raise click.ClickException(str(err)) from err
    if seconds is None:  # generous: the impaired lap is ~1.4 times the baseline's
        seconds = laps * (4.5 * env.course.line.length) + 10.0
    n_steps = math.ceil(seconds / env.config.control_dt)
    b = min(batch, episodes)
    keys = jax.random.split(jax.random.key(seed), math.ceil(episodes / b))
    demos, laps_all, collisions, poses, helps, masks = [], [], [], [], [], []
    with tqdm(total=episodes, desc=f"simulate {env.course.name}/{condition}", unit="ep") as bar:
        done = 0
        for k in keys:
            params = randomized_params(k, b, condition, n_laps=laps)
            res = batched_rollout(env, params, n_steps)
            take = min(b, episodes - done)
            demo = to_demonstration(env, res, condition, {"seed": seed})
            demos += [demo[i] for i in range(take)]
            laps_all.append(np.asarray(lap_times(res.final))[:take, :laps])
            collisions.append(np.asarray(res.final.collisions)[:take])
            poses.append(np.asarray(res.records.pose)[:take])
            helps.append(np.asarray(demo.label.h)[:take])
            masks.append(np.asarray(demo.mask)[:take])
            done += take
            bar.update(take)
    demo = stack_demonstrations(demos, length=n_steps)
    path = out / f"{env.course.name}_{condition}.npz"
    save_rollout(path, demo)
    lt = np.concatenate(laps_all)
    summary = {
        "course": env.course.name,
        "condition": condition,
        "episodes": episodes,
        "laps_per_episode": laps,
        "n_steps": n_steps,
        "n_substeps": env.config.n_substeps,
        "lap_time_mean_s": float(np.nanmean(lt)) if np.isfinite(lt).any() else None,
        "lap_time_std_s": float(np.nanstd(lt)) if np.isfinite(lt).any() else None,
        "laps_completed": int(np.isfinite(lt).sum()),
        "collisions": int(np.concatenate(collisions).sum()),
        "assisted_steps": int(np.concatenate(helps).sum()),
        "demonstrations": str(path),
    }
    if plot:
        try:
            from ladjax.sim.plot import plot_course

            png = out / f"{env.course.name}_{condition}.png"
            plot_course(
                env.course,
                png,
                np.concatenate(poses),
                np.concatenate(helps),
                np.concatenate(masks),
                title=f"{env.course.name}: {condition}, {episodes} episodes",
            )
            summary["picture"] = str(png)
        except ImportError:
            click.echo(
                "matplotlib not installed: no picture (pip install 'ladjax[plot]')", err=True
            )
    (out / f"{env.course.name}_{condition}.json").write_text(json.dumps(summary, indent=2))
    click.echo(json.dumps(summary, indent=2))
