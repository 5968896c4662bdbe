"""``ladjax run``: a whole paired-haptic session on simulated devices, with a short report."""

from __future__ import annotations

import json

import click


def _report(summary: dict) -> str:
    lat = summary["latency"]
    lines = [
        f"mode {summary['mode']}: {summary['control_ticks']} control ticks, "
        f"{summary['learner_steps']} learner steps "
        f"({summary['demonstrated_help_steps']} demonstrated help, "
        f"{summary['assisted_steps']} assisted)",
        f"loop latency p50 {lat['loop'].get('p50_ms', float('nan')):.3f} ms, "
        f"p99 {lat['loop'].get('p99_ms', float('nan')):.3f} ms, overruns {lat['overruns']}; "
        f"step p99 {lat['step'].get('p99_ms', float('nan')):.3f} ms",
    ]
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
                "--falcon",
                type=click.Choice(["sim"]),
                default="sim",
                show_default=True,
                help="Haptic backend (real Falcons: use the Python API, see the README).",
            ),
            click.option(
                "--can",
                "can_iface",
                type=click.Choice(["virtual"]),
                default="virtual",
                show_default=True,
                help="python-can interface of the simulated chair.",
            ),
            click.option(
                "--duration",
                type=float,
                default=60.0,
                show_default=True,
                help="Session length [s].",
            ),
            click.option(
                "--policy",
                type=click.Choice(["mean", "kernel"]),
                default="mean",
                show_default=True,
                help="Stand-in policy until the LAD step exists.",
            ),
            click.option(
                "--realtime/--fast",
                default=False,
                show_default=True,
                help="Wall-clock loops with a force-loop thread, or simulated time.",
            ),
            click.option(
                "--limited/--no-limited",
                default=True,
                show_default=True,
                help="Impair right turns and apply the limited-control gain.",
            ),
        ]
    ):
        f = opt(f)
    return f


def run_session(falcon, can_iface, duration, policy, realtime, limited, mode, record):
    from ladjax.io.session import SimSessionConfig, run_sim_session

    cfg = SimSessionConfig(
        duration=duration, mode=mode, limited=limited, realtime=realtime, record=record
    )
    summary, _, _ = run_sim_session(cfg, policy=policy)
    return summary


@click.command("run")
@session_options
@click.option(
    "--mode",
    type=click.Choice(["demonstrate", "assist", "manual"]),
    default="demonstrate",
    show_default=True,
)
@click.option(
    "--record",
    "record",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also record the session to this MCAP file.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the full summary as JSON.")
def command(falcon, can_iface, duration, policy, realtime, limited, mode, record, as_json):
    """Run a paired-haptic session on simulated Falcons and a chair on a virtual CAN bus."""
    summary = run_session(falcon, can_iface, duration, policy, realtime, limited, mode, record)
    click.echo(json.dumps(summary, indent=2) if as_json else _report(summary))
