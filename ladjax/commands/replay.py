"""``ladjax replay``: replay a recording through the step, check it bitwise, compile arrays."""

from __future__ import annotations

import click


@click.command("replay")
@click.argument("recording", type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--policy",
    type=click.Choice(["mean", "kernel"]),
    default=None,
    help="The stand-in policy the session ran (default: the one the recording names).",
)
@click.option(
    "--npz",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also compile the recording to a demonstration .npz file.",
)
@click.option(
    "--source",
    type=click.Choice(["auto", "learner", "raw"]),
    default="auto",
    show_default=True,
    help="What to compile: the learner's samples or raw streams.",
)
def command(recording, policy, npz, source):
    """Replay RECORDING's learner inputs through the same jitted step and compare digests."""
    from ladjax.data.demonstration import save_demonstrations
    from ladjax.io.record import compile_demonstration, read_recording, replay
    from ladjax.io.standin import POLICIES

    rec = read_recording(recording)
    click.echo(
        f"{recording}: {sum(len(v) for v in rec.topics.values())} messages on "
        f"{len(rec.topics)} topics" + (" (truncated: read up to the cut)" if rec.truncated else "")
    )
    for f in rec.faults():
        click.echo(f"fault: {f['kind']}: {f['detail']}")
    if rec["/learner/step"]:
        name = policy or rec.metadata.get("policy", "mean")
        if name not in POLICIES:
            raise click.ClickException(
                f"the recording was made with policy {name!r}; replay it through that step "
                "from Python (ladjax.io.record.replay)"
            )
        step, init = POLICIES[name]
        res = replay(rec, step, init())
        status = (
            "bitwise identical"
            if res.first_mismatch is None
            else f"DIFFERS from step {res.first_mismatch}"
        )
        click.echo(f"replayed {res.n_steps} steps, {res.digests_checked} digests checked: {status}")
        if res.first_mismatch is not None:
            raise SystemExit(1)
    if npz:
        demo = compile_demonstration(rec, source=source)
        save_demonstrations(npz, demo)
        click.echo(f"compiled {int(demo.mask.sum())} of {demo.n_steps} steps to {npz}")
