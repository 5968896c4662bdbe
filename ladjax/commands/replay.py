"""``ladjax replay``: replay a recording through the LAD step, check it bitwise, compile arrays."""

from __future__ import annotations

import click

from ladjax.commands._backends import backend_errors, backend_options
from ladjax.commands._paths import check_output, force_option
from ladjax.commands._topics import is_ros_input, parse_topics, topic_option

CAN_LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv")


def _read_input(path, topic_map):
    from ladjax.io.can_log import read_can_log
    from ladjax.io.record import read_recording
    from ladjax.io.ros2_bag import read_ros
    from ladjax.io.ros2_messages import MissingRosbags

    try:
        if path.lower().endswith(CAN_LOG_SUFFIXES):
            return read_can_log(path)
        if is_ros_input(path):
            return read_ros(path, parse_topics(topic_map))
        return read_recording(path)
    except (MissingRosbags, ValueError) as err:
        raise click.ClickException(str(err)) from None


def _live(recording, model_path, save_path, force, backends) -> None:
    """``--live``: a CAN log played onto a bus, or a recording's devices driving a session."""
    from ladjax.io.can_log import read_frames
    from ladjax.io.rig import BackendError, open_bus, parse_can

    ctx = click.get_current_context()
    if recording.lower().endswith(CAN_LOG_SUFFIXES):
        with backend_errors():
            spec = parse_can(backends["can_iface"])
            if spec.simulated:
                raise BackendError("--can: --live sends a CAN log to a bus: give its channel")
            try:
                frames = read_frames(recording)
            except ValueError as err:
                raise click.ClickException(str(err)) from None
            bus = open_bus(spec, backends["bitrate"])
        n = play_frames(frames, bus)
        click.echo(f"sent {n} frames from {recording} on {backends['can_iface']}")
        return
    from ladjax.commands.run import run_session, session_report
    from ladjax.io.mcap_read import read_recording

    rec = read_recording(recording)
    unset = ctx.get_parameter_source("falcon") == click.core.ParameterSource.DEFAULT
    if unset and not backends["user_falcon"] and not backends["demonstrator_falcon"]:
        backends["falcon"] = f"replay:{recording}"
    mode = "demonstrate" if rec["/falcon/demonstrator"] else "manual"
    duration = rec.metadata.get("duration")
    if duration is None:
        duration = max((t for msgs in rec.topics.values() for t, _ in msgs), default=0.0)
    summary = run_session(
        mode,
        None,
        duration=float(duration),
        model_path=model_path,
        save_path=save_path,
        force=force,
        **backends,
    )
    click.echo(session_report(summary))
    if summary.get("saved_model"):
        click.echo(f"saved the model to {summary['saved_model']}")


def play_frames(frames, bus) -> int:
    """Send ``frames`` on ``bus`` with their recorded spacing, each keeping its own
    timestamp (python-can's MessageSync rebases them); returns how many were sent."""
    import time

    n = 0
    try:
        if not frames:
            return 0
        t_log, t_start = frames[0].timestamp, time.perf_counter()
        for msg in frames:
            delay = (msg.timestamp - t_log) - (time.perf_counter() - t_start)
            if delay > 0:
                time.sleep(delay)
            bus.send(msg)
            n += 1
    finally:
        bus.shutdown()
    return n


@click.command("replay")
@click.argument("recording", type=click.Path(exists=True))
@click.option(
    "--model",
    "model_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="The saved model the session started from (sessions run with --model); default: "
    "the untrained model of the recorded config.",
)
@click.option(
    "--save-model",
    "save_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Save the replayed (learned) model to this .npz file.",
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
@click.option(
    "--allow-loss",
    is_flag=True,
    help="Replay what is readable of a damaged recording (exit 0); without it a recording "
    "that lost anything (damaged chunks, undecodable messages) fails with status 1.",
)
@force_option
@topic_option
@click.option(
    "--live",
    is_flag=True,
    help="Re-run on backends instead: a recording's devices (--falcon replay:RECORDING unless "
    "given) drive a whole session, its commands going to --can; a CAN log's frames are sent "
    "on --can with their recorded timing.",
)
@backend_options
def command(
    recording, model_path, save_path, npz, source, allow_loss, force, topic_map, live, **backends
):
    """Replay RECORDING's learner inputs through the same jitted LAD step (the recorded
    config) and compare the state with the recorded digests, bitwise.

    RECORDING may also be a ROS 2 bag or another tool's MCAP file (topics mapped with
    --topic), or a CAN log (.log candump, .asc, .blf): those are read and, with --npz,
    compiled (they hold no learner steps to replay)."""
    if live:
        _live(recording, model_path, save_path, force, backends)
        return
    from ladjax.data.demonstration import save_demonstrations
    from ladjax.io.compile import compile_demonstration
    from ladjax.io.digest import state_digest
    from ladjax.io.replay import recorded_model, replay
    from ladjax.policy import count_experts, load_model, save_model

    check_output(save_path, force, "--save-model")
    check_output(npz, force, "--npz")
    try:
        rec = _read_input(recording, topic_map)
    except (OSError, ValueError) as err:
        raise click.ClickException(str(err)) from err
    if rec.damaged:
        if not allow_loss:
            raise click.ClickException(
                rec.loss_report() + "; pass --allow-loss to replay what is left"
            )
        click.echo(f"warning: {rec.loss_report()}", err=True)
    click.echo(
        f"{recording}: {sum(len(v) for v in rec.topics.values())} messages on "
        f"{len(rec.topics)} topics" + (" (truncated: read up to the cut)" if rec.truncated else "")
    )
    for f in rec.faults():
        click.echo(f"fault: {f['kind']}: {f['detail']}")
    models = rec["/learner/model"]
    is_lad = bool(models) and models[0][1].get("policy") == "lad"
    if rec["/learner/step"] and not is_lad:
        name = models[0][1].get("policy") if models else None
        click.echo(
            f"not replayed: the session ran policy {name!r}, not a LAD model (replay it from "
            "Python: ladjax.io.record.replay(rec, step, state))"
        )
    if rec["/learner/step"] and is_lad:
        state = None
        if model_path is not None:
            try:
                _, state = load_model(model_path)
            except ValueError as err:
                raise click.ClickException(str(err)) from err
        try:
            model, state = recorded_model(rec, state)
        except ValueError as err:
            raise click.ClickException(str(err)) from err
        try:
            res = replay(rec, model.step, state)
        except (KeyError, TypeError, ValueError) as err:
            raise click.ClickException(
                f"{recording}: a /learner/step message cannot be replayed ({err!r}): the "
                "recording is damaged or not from ladjax"
            ) from err
        status = (
            "bitwise identical"
            if res.first_mismatch is None
            else f"DIFFERS from step {res.first_mismatch}"
        )
        click.echo(f"replayed {res.n_steps} steps, {res.digests_checked} digests checked: {status}")
        summary = rec.summary() or {}
        if res.first_mismatch is None and "state_digest" in summary and not rec.truncated:
            same = state_digest(res.state) == summary["state_digest"]
            click.echo(
                "final state: "
                + ("identical to the session's" if same else "DIFFERS from the session's")
            )
            if not same:
                raise SystemExit(1)
        n_when, n_how = count_experts(res.state)
        click.echo(
            f"LAD: {int(res.state.n_labelled)} labelled samples ({int(res.state.n_help)} with "
            f"help), experts {int(n_when)} when-to-help / {int(n_how)} how-to-help"
        )
        if res.first_mismatch is not None:
            raise SystemExit(1)
        if save_path:
            save_model(save_path, model.config, res.state)
            click.echo(f"saved the replayed model to {save_path}")
    elif save_path or model_path:
        raise click.ClickException(f"{recording}: no LAD session to replay")
    if npz:
        try:
            demo = compile_demonstration(rec, source=source)
        except (KeyError, TypeError, ValueError) as err:
            raise click.ClickException(f"{recording}: cannot be compiled: {err}") from err
        save_demonstrations(npz, demo)
        click.echo(f"compiled {int(demo.mask.sum())} of {demo.n_steps} steps to {npz}")
