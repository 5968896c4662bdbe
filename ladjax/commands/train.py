"""``ladjax train``: learn a LAD model offline from recorded demonstrations and save it."""

from __future__ import annotations

import json
import math

import click
import numpy as np
from tqdm.auto import tqdm

from ladjax.commands._paths import check_output, force_option, write_text_atomic
from ladjax.commands._topics import is_ros_input, load_ros_demonstration, parse_topics, topic_option


def _fmt(x: float, spec: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _short(name: str, width: int = 28) -> str:
    """The path as given, its start cut where it is too long (the end tells files apart)."""
    return name if len(name) <= width else "…" + name[-(width - 1) :]


def _row(name: str, s: dict) -> str:
    lin, ang = s["rmse"]
    return (
        f"  {name:<28} {s['steps']:>6} {100 * s['help_fraction']:>6.1f} {_fmt(s['auc']):>6} "
        f"{_fmt(lin):>7} {_fmt(ang):>7} {_fmt(s['precision']):>6} {_fmt(s['recall']):>6}"
    )


@click.command("train")
@click.argument("demos", nargs=-1, required=True, type=click.Path(exists=True))
@click.option(
    "--test",
    "test_paths",
    multiple=True,
    type=click.Path(exists=True),
    help="A demonstration to score in test mode after training (repeatable).",
)
@click.option(
    "--model",
    "model_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Go on training this saved model (its config); default: a fresh Table 1 model.",
)
@click.option(
    "-o",
    "--output",
    "out_path",
    type=click.Path(dir_okay=False),
    default="model.npz",
    show_default=True,
    help="Where to save the trained model.",
)
@click.option("--k-max", type=click.IntRange(min=1), default=None, help="Experts [50].")
@click.option("--capacity", type=click.IntRange(min=1), default=None, help="BVs per expert [50].")
@click.option(
    "--how-l-user",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="How-to-Help initial user length-scale [Table 1: 0.1; `ladjax reproduce` uses 1.0].",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the scores.")
@force_option
@topic_option
def command(
    demos,
    test_paths,
    model_path,
    out_path,
    k_max,
    capacity,
    how_l_user,
    json_path,
    force,
    topic_map,
):
    """Replay DEMOS (.npz demonstration arrays, .mcap recordings, ROS 2 bags or other
    tools' ROS 2 .mcap files, in order) through one LAD model, predicting each step before
    learning it, then save the model. --topic maps the roles to a ROS file's topics.

    Prints each demonstration's prequential scores (and, with --test, the test scores):
    steps, % of steps with help, AUC of p(h), RMSE of the action over h = 1 steps
    (linear m/s, angular rad/s), and the assist decision's precision and recall.
    """
    import jax.numpy as jnp

    from ladjax.experiments.reproduce import to_jsonable
    from ladjax.experiments.train import check_features, load_demonstration_files, train
    from ladjax.policy import LADConfig, config_to_dict, init, load_model, save_model

    for opt, path in (("--output", out_path), ("--json", json_path)):
        check_output(path, force, opt)
    if model_path is not None and (k_max or capacity or how_l_user):
        raise click.UsageError("--k-max, --capacity and --how-l-user apply to a fresh model")
    cfg = state = None
    if model_path is not None:
        try:
            cfg, state = load_model(model_path)
        except ValueError as err:
            raise click.ClickException(str(err)) from err
    rate_hz = cfg.rate_hz if cfg is not None else LADConfig().rate_hz

    topics = parse_topics(topic_map)

    def load(paths):
        named = []
        for p in paths:
            try:
                if is_ros_input(p):
                    got = [load_ros_demonstration(p, topics, rate_hz)]
                else:
                    got = load_demonstration_files([p], rate_hz=rate_hz)
            except ValueError as err:
                raise click.ClickException(str(err)) from err
            named += [(p if len(got) == 1 else f"{p}[{i}]", d) for i, d in enumerate(got)]
        return [n for n, _ in named], [d for _, d in named]

    train_names, train_demos = load(demos)
    test_names, test_demos = load(test_paths)
    if cfg is None:
        changes = {"with_assistant": train_demos[0].observation.assistant is not None}
        if k_max:
            changes["k_max"] = k_max
        if capacity:
            changes["capacity"] = capacity
        cfg = LADConfig(**changes)
        if how_l_user:
            cfg = cfg.replace(how_l_user=how_l_user)
        state = init(cfg, cfg.params(jnp.float32))
        click.echo(
            f"a fresh model {'with' if cfg.with_assistant else 'without'} the assistant's "
            f"command among the features (d = {cfg.dim}), as {train_names[0]} has it"
        )
    try:
        check_features(cfg, [*train_demos, *test_demos], [*train_names, *test_names])
    except ValueError as err:
        raise click.ClickException(str(err)) from err
    total = len(train_demos) + len(test_demos)
    before = int(state.n_labelled)
    with tqdm(total=total, unit="demo", desc="train", dynamic_ncols=True) as bar:
        try:
            state, report = train(cfg, state, train_demos, test_demos, progress=bar.update)
        except ValueError as err:
            raise click.ClickException(str(err)) from err
    held, unlearned = skipped_samples(cfg, train_demos)
    n = sum(int(np.sum(d.mask)) for d in train_demos)
    if held or unlearned:
        click.echo(
            f"skipped {held + unlearned} of {n} samples: {held} observations non-finite or "
            f"outside the physical bounds (held, not learned), {unlearned} demonstrated "
            "actions non-finite or outside them (not learned)"
        )
    if int(state.n_labelled) == before:
        raise click.ClickException(
            f"nothing valid was learned: all {n} samples were skipped (non-finite or outside "
            "the physical bounds); no model saved"
        )
    save_model(out_path, cfg, state)
    head = (
        f"  {'demonstration':<28} {'steps':>6} {'help %':>6} {'AUC':>6} "
        f"{'RMSE v':>7} {'RMSE w':>7} {'prec':>6} {'recall':>6}"
    )
    click.echo(f"\nladjax train — K_max {cfg.k_max}, capacity {cfg.capacity}, d = {cfg.dim}")
    click.echo("prequential (predict, then learn):")
    click.echo(head)
    for name, s in zip(train_names, report["train"], strict=True):
        click.echo(_row(_short(name), s))
    if report["test"]:
        click.echo("test (predict only):")
        click.echo(head)
        for name, s in zip(test_names, report["test"], strict=True):
            click.echo(_row(_short(name), s))
    n_when, n_how = report["experts"]
    click.echo(
        f"experts: {n_when} When-to-Help, {n_how} How-to-Help; saved the model to {out_path}"
    )
    if json_path:
        # NaN (an AUC with no h = 1 steps, say) becomes null: strict JSON
        doc = {"config": config_to_dict(cfg), "train_files": train_names, **report}
        write_text_atomic(
            json_path, json.dumps(to_jsonable({**doc, "test_files": test_names}), indent=1)
        )
        click.echo(f"wrote {json_path}")


def skipped_samples(config, demos) -> tuple[int, int]:
    """``(held observations, unlearned actions)`` over ``demos``' real steps: observations
    that are non-finite or outside ``config``'s physical bounds (the step holds them), and
    demonstrated actions of help steps (``h = 1``) with a valid observation that are (the
    step does not learn them). The same checks as the step's
    (:mod:`ladjax.policy.bounds`)."""
    from ladjax.data.types import features
    from ladjax.policy.bounds import action_in_bounds, features_in_bounds

    held = unlearned = 0
    for d in demos:
        mask = np.asarray(d.mask, bool)
        ok = np.asarray(features_in_bounds(config, features(d.observation).astype(np.float32)))
        a_ok = np.asarray(action_in_bounds(config, np.asarray(d.label.a, np.float32)))
        h = np.asarray(d.label.h, bool)
        held += int(np.sum(mask & ~ok))
        unlearned += int(np.sum(mask & ok & h & ~a_ok))
    return held, unlearned
