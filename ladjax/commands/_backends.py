"""The backend options shared by ``ladjax run``, ``record`` and ``replay`` (one set, so the
three commands spell them the same way), and their errors as one-line CLI messages."""

from __future__ import annotations

import contextlib

import click

FALCON_HELP = "sim, ftdi[:SERIAL] (a real Falcon over USB) or replay:FILE (a recording)"


def backend_options(f):
    """Add ``--falcon``, ``--user-falcon``, ``--demonstrator-falcon``, ``--firmware``,
    ``--user-device``, ``--can``, ``--bitrate`` and ``--can-log`` to a click command; the
    command gets them as keyword arguments (see :func:`rig_kwargs`)."""
    options = [
        click.option(
            "--falcon",
            "falcon",
            metavar="SPEC",
            default="sim",
            show_default=True,
            help=f"Both paired haptic devices: {FALCON_HELP}. With ftdi the user's is the "
            "first Falcon found and the demonstrator's the second.",
        ),
        click.option(
            "--user-falcon",
            metavar="SPEC",
            default=None,
            help="The user's device, overriding --falcon.",
        ),
        click.option(
            "--demonstrator-falcon",
            metavar="SPEC",
            default=None,
            help="The demonstrator's device, overriding --falcon.",
        ),
        click.option(
            "--firmware",
            type=click.Path(dir_okay=False),
            default=None,
            help="The Falcon firmware file from your device's SDK (ftdi; ladjax ships none).",
        ),
        click.option(
            "--user-device",
            type=click.Choice(["falcon", "joystick"]),
            default="falcon",
            show_default=True,
            help="The user's input device (joystick: a gamepad through pygame).",
        ),
        click.option(
            "--can",
            "can_iface",
            metavar="INTERFACE[:CHANNEL]",
            default="virtual",
            show_default=True,
            help="The chair's bus, any python-can interface: socketcan:can0, "
            "pcan:PCAN_USBBUS1, kvaser:0, slcan:/dev/ttyACM0, vector:0, ... ; plain "
            "virtual is a fresh virtual bus with the simulated chair on it.",
        ),
        click.option(
            "--bitrate",
            type=click.IntRange(min=1),
            default=None,
            help="CAN bit rate [bit/s] (default: the interface's own setting).",
        ),
        click.option(
            "--can-log",
            type=click.Path(dir_okay=False),
            default=None,
            help="Also log every CAN frame to this python-can log (.log candump, .asc, .blf).",
        ),
    ]
    for opt in reversed(options):
        f = opt(f)
    return f


BACKEND_KEYS = (
    "falcon",
    "user_falcon",
    "demonstrator_falcon",
    "firmware",
    "user_device",
    "can_iface",
    "bitrate",
    "can_log",
)


def rig_kwargs(options: dict) -> dict:
    """Pop the backend options out of a command's keyword arguments, as
    :class:`~ladjax.io.rig.RigConfig` fields."""
    from ladjax.io.rig import parse_falcon

    o = {k: options.pop(k, None) for k in BACKEND_KEYS}
    falcon = o["falcon"] or "sim"
    parse_falcon(falcon, "--falcon")  # an error names the option the user gave
    return {
        "user_falcon": o["user_falcon"] or falcon,
        "demonstrator_falcon": o["demonstrator_falcon"] or falcon,
        "user_device": o["user_device"] or "falcon",
        "can": o["can_iface"] or "virtual",
        "bitrate": o["bitrate"],
        "firmware": o["firmware"],
        "can_log": o["can_log"],
    }


@contextlib.contextmanager
def backend_errors():
    """Turn the backends' errors into one-line CLI errors (exit 1 for a missing library or
    device, 2 for a bad option value), never a traceback."""
    from ladjax.io.falcon import DeviceUnavailable
    from ladjax.io.rig import BackendError, MissingExtra

    try:
        yield
    except MissingExtra as err:
        raise click.ClickException(str(err)) from None
    except BackendError as err:
        raise click.UsageError(str(err)) from None
    except (DeviceUnavailable, FileExistsError) as err:
        raise click.ClickException(str(err)) from None
