"""``ladjax run``: a whole paired-haptic session on simulated devices around the LAD step,
with a short report; it can start from a saved model and save the learned one."""

from __future__ import annotations

import json
import sys

import click

from ladjax.commands._backends import backend_errors, backend_options, rig_kwargs
from ladjax.commands._paths import check_output, force_option, positive_finite


def _ms(d: dict, key: str) -> str:
    return f"{d.get(key, float('nan')):.3f} ms"


def session_report(summary: dict) -> str:
    """The human-readable lines of a session summary (``run`` and ``record`` print it)."""
    lat = summary["latency"]
    mode = summary["mode"]
    lines = [
        f"mode {mode}: {summary['control_ticks']} control ticks, "
        f"{summary['learner_steps']} learner steps "
        f"({summary['demonstrated_help_steps']} demonstrated help, "
        f"{summary['assisted_steps']} "
        + ("assisted)" if mode == "assist" else "where the policy would assist)"),
    ]
    lad = summary.get("lad")
    if lad is not None:
        line = (
            f"LAD (K_max {lad.get('k_max', '?')}, capacity {lad.get('capacity', '?')}): "
            f"{lad['labelled_samples']} labelled samples ({lad['help_samples']} with help), "
            f"experts grown: {lad['experts_when']} when-to-help, {lad['experts_how']} "
            f"how-to-help; {lad['assisted_steps']} assisted steps"
        )
        if "agreement_with_demonstrator" in lad:
            line += (
                f"; predicted h agreed with the demonstrator at "
                f"{100 * lad['agreement_with_demonstrator']:.0f} % of steps (before learning each)"
            )
        lines.append(line)
    causes = lat.get("overrun_causes", {})
    cause = ", ".join(f"{k} {v}" for k, v in causes.items() if v)
    step = f"step p50 {_ms(lat['step'], 'p50_ms')}, p99 {_ms(lat['step'], 'p99_ms')}"
    if summary.get("realtime", True):
        lines.append(
            f"loop latency p50 {_ms(lat['loop'], 'p50_ms')}, p99 {_ms(lat['loop'], 'p99_ms')}, "
            f"overruns {lat['overruns']}" + (f" ({cause})" if cause else "") + f"; {step}"
        )
    else:
        lines.append(
            f"simulated time (--fast): work per tick p50 {_ms(lat['loop'], 'p50_ms')}, "
            f"p99 {_ms(lat['loop'], 'p99_ms')}; {step} (use --realtime for overruns)"
        )
    for name, st in summary["devices"].items():
        lines.append(
            f"{name}: {st['frames_ok']} frames, discarded {st['frames_bad']} bad / "
            f"{st['stale']} stale, {st['dropped']} dropped"
        )
    rx = summary["can_rx"]
    lines.append(f"CAN rx: {rx['ok']} ok, {sum(v for k, v in rx.items() if k != 'ok')} discarded")
    faults = summary["faults"]
    lines.append(
        "faults: none"
        if not faults
        else "faults: "
        + "; ".join(f"{f['kind']} at {f['time']:.2f} s ({f['detail']})" for f in faults)
    )
    return "\n".join(lines)


def session_options(f):
    for opt in reversed(
        [
            click.option(
                "--duration",
                type=float,
                default=60.0,
                show_default=True,
                callback=positive_finite,
                help="Session length [s].",
            ),
            click.option(
                "--model",
                "model_path",
                type=click.Path(exists=True, dir_okay=False),
                default=None,
                help="Start from this saved LAD model (ladjax.policy.save_model / "
                "--save-model); default: an untrained one.",
            ),
            click.option(
                "--save-model",
                "save_path",
                type=click.Path(dir_okay=False),
                default=None,
                help="Save the model as it is at the end of the session (.npz).",
            ),
            click.option(
                "--k-max",
                type=click.IntRange(min=1),
                default=None,
                help="Experts per mixture of a new model [default: 50, Table 1].",
            ),
            click.option(
                "--capacity",
                type=click.IntRange(min=1),
                default=None,
                help="Basis vectors per expert of a new model [default: 50, Table 1].",
            ),
            click.option(
                "--adapt/--no-adapt",
                default=None,
                help="Experts adapt their hyper-parameters online (OIESGP) [default: adapt].",
            ),
            click.option(
                "--set",
                "overrides",
                multiple=True,
                metavar="FIELD=VALUE",
                help="Change any other LADConfig field of a new model, e.g. --set "
                "how_l_user=0.5 --set w_h=0.6 (repeatable; when_/how_ reach the experts).",
            ),
            click.option(
                "--realtime/--fast",
                default=None,
                help="Wall-clock loops with a force-loop thread, or simulated time "
                "[default: real-time exactly when a device or the bus is real].",
            ),
            click.option(
                "--rt-priority",
                type=int,
                default=None,
                help="With --realtime: SCHED_FIFO priority of the loops (Linux, needs "
                "CAP_SYS_NICE or an rtprio limit).",
            ),
            force_option,
            click.option(
                "--limited/--no-limited",
                default=True,
                show_default=True,
                help="Impair right turns and apply the limited-control gain.",
            ),
        ]
    ):
        f = opt(f)
    return backend_options(f)


_PYTHON_WORDS = {"True": True, "False": False, "None": None}


def _parse_overrides(overrides) -> dict:
    out = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise click.BadParameter(f"expected FIELD=VALUE, got {item!r}", param_hint="--set")
        word = value.strip()
        if word in _PYTHON_WORDS:  # adapt=False reads as Python would
            out[key.strip()] = _PYTHON_WORDS[word]
            continue
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value  # a string, e.g. rebuild=sites
    return out


def build_model(model_path, k_max, capacity, adapt, overrides=()):
    """``(model, state)``: loaded from ``model_path``, or a new (Table 1) model with the given
    changes and ``state`` ``None`` (untrained)."""
    from ladjax.io.lad_model import lad_model
    from ladjax.policy import LADConfig, load_model

    if model_path is not None:
        if k_max is not None or capacity is not None or adapt is not None or overrides:
            raise click.UsageError(
                "--k-max, --capacity, --adapt/--no-adapt and --set shape a new model; a "
                "loaded model keeps its own config"
            )
        try:
            config, state = load_model(model_path)
        except ValueError as err:
            raise click.ClickException(str(err)) from err
        return lad_model(config), state
    changes = _parse_overrides(overrides)
    options = {"k_max": k_max, "capacity": capacity, "adapt": adapt}
    changes.update({k: v for k, v in options.items() if v is not None})
    try:
        config = LADConfig().replace(**changes)
    except (TypeError, ValueError, AttributeError) as err:
        field = str(err).partition(":")[0]
        hint = "--set"
        if options.get(field) is not None:
            hint = {"k_max": "--k-max", "capacity": "--capacity"}.get(field, "--adapt")
        raise click.BadParameter(str(err), param_hint=hint) from err
    return lad_model(config), None


def run_session(
    mode,
    record=None,
    *,
    duration=60.0,
    model_path=None,
    save_path=None,
    k_max=None,
    capacity=None,
    adapt=None,
    overrides=(),
    realtime=None,
    rt_priority=None,
    limited=True,
    force=False,
    record_hint="--record",
    **backends,
):
    """Run one session around the LAD step on the chosen backends (the keyword arguments of
    :func:`~ladjax.commands._backends.backend_options`); returns its summary. Every output
    path is checked first; ``SIGTERM``/``SIGHUP`` stop the session safely (the chair
    stopped, the fault recorded, the file finished) and exit with ``128 + signal``."""
    from ladjax.io.realtime import StopSignal
    from ladjax.io.rig import RigConfig, run_rig_session
    from ladjax.io.runner import RunnerConfig

    check_output(save_path, force, "--save-model")
    check_output(record, force, record_hint)
    model, state = build_model(model_path, k_max, capacity, adapt, overrides)
    check_output(backends.get("can_log"), force, "--can-log")
    try:
        with backend_errors():
            cfg = RigConfig(
                duration=duration,
                mode=mode,
                limited=limited,
                realtime=realtime,
                record=record,
                overwrite=force,
                runner=RunnerConfig(mode=mode, rt_priority=rt_priority),
                **rig_kwargs(backends),
            )
            if rt_priority is not None and not (
                realtime or (realtime is None and cfg.is_hardware())
            ):
                raise click.UsageError("--rt-priority needs --realtime")
            summary, runner = run_rig_session(cfg, step=model, state=state)
    except StopSignal as stop:
        done = f"; the recording is in {record}" if record else ""
        click.echo(f"stopped by {stop.name}: the chair was stopped{done}", err=True)
        sys.exit(128 + stop.signum)
    except (OSError, ValueError) as err:  # e.g. a partial file of an interrupted session
        raise click.ClickException(str(err)) from err
    if save_path:
        runner.save_model(save_path)
        summary["saved_model"] = save_path
    if model_path:
        summary["loaded_model"] = model_path
    if cfg.can_log:
        summary["can_log"] = cfg.can_log
    return summary


@click.command("run")
@session_options
@click.option(
    "--mode",
    type=click.Choice(["demonstrate", "assist", "manual"]),
    default="demonstrate",
    show_default=True,
    help="demonstrate: the model learns from the demonstrator; assist: the model drives "
    "when it decides to help (give it a learned --model); manual: the user alone.",
)
@click.option(
    "--record",
    "record",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also record the session to this MCAP file.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the full summary as JSON.")
def command(mode, record, as_json, **options):
    """Run a paired-haptic session with the LAD model learning (demonstrate) or assisting
    (assist): simulated Falcons and a simulated chair on a virtual CAN bus by default, real
    Falcons (--falcon ftdi) and a real chair (--can socketcan:can0, ...) when asked."""
    if mode == "assist" and options["model_path"] is None:
        click.echo(
            "note: assisting with an untrained model (no --model): it will not take over",
            err=True,
        )
    summary = run_session(mode, record, **options)
    click.echo(json.dumps(summary, indent=2) if as_json else session_report(summary))
    if summary.get("saved_model"):
        click.echo(f"saved the model to {summary['saved_model']}")
