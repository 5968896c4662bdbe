"""Compiling a recording into demonstration arrays.

:func:`compile_demonstration` turns a recording into the padded arrays of
:mod:`ladjax.data.demonstration` at 10 Hz: exactly the learner's samples when
``/learner/step`` is present, otherwise by zero-order-hold resampling of the raw streams.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ladjax.data.demonstration import Demonstration, demonstration
from ladjax.data.types import N_LASER, EnvironmentState, Label, Observation, UserState
from ladjax.io.mcap_read import Recording, read_recording


def _zoh(times: np.ndarray, stream: list[tuple[float, Any]], max_age: float):
    """Zero-order hold: index of the last sample at or before each time, and whether it is
    fresh (exists and is at most ``max_age`` old)."""
    if not stream:
        return np.zeros(len(times), int), np.zeros(len(times), bool)
    ts = np.array([t for t, _ in stream])
    order = np.argsort(ts, kind="stable")
    ts = ts[order]
    # 1 us of slack: a sample stamped on the grid (ns-rounded) belongs to that tick
    i = np.searchsorted(ts, times + 1e-6, side="right") - 1
    ok = (i >= 0) & (times - ts[np.maximum(i, 0)] <= max_age + 1e-6)
    return order[np.maximum(i, 0)], ok


def compile_demonstration(
    rec: Recording | str | os.PathLike,
    rate_hz: float = 10.0,
    source: str = "auto",
    laser_fill: float = 4.0,
    max_age: float | None = None,
) -> Demonstration:
    """Compile a recording into a :class:`~ladjax.data.demonstration.Demonstration`.

    Args:
        rec: a :class:`Recording` or a path.
        rate_hz: output rate [Hz] (the learner's 10 Hz).
        source: ``"learner"`` uses ``/learner/step`` (exactly what the step saw; requires
            ``rate_hz`` to match the session's learner rate), ``"raw"`` resamples
            ``/chair/odometry``, ``/user/command`` and ``/laser`` by zero-order hold,
            ``"auto"`` picks ``"learner"`` when present.
        laser_fill: range [m] used when the recording has no laser at all (CAN-only logs).
        max_age: a resampled tick whose newest sample of a stream is older than this [s] is
            masked out (default two output periods).

    Raises:
        ValueError: if the recording has nothing to compile.
    """
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    steps = rec["/learner/step"]
    if source == "auto":
        source = "learner" if steps else "raw"
    meta = {"source": os.path.basename(rec.path), "compiled_from": source}
    if rec.truncated:
        meta["truncated"] = True
    if source == "learner":
        if not steps:
            raise ValueError(f"{rec.path}: no /learner/step messages to compile")
        p = [s for _, s in steps]
        dt = np.dtype(p[0].get("dtype", "float32"))
        t = np.array([s["t"] for s in p])
        obs = Observation(
            UserState(
                np.asarray([s["velocity"] for s in p], dt),
                np.asarray([s["command"] for s in p], dt),
            ),
            EnvironmentState(np.asarray([s["laser"] for s in p], dt)),
        )
        lab = Label(
            h=np.array([bool(s.get("h", False)) for s in p]),
            a=np.asarray([s.get("a", [0.0, 0.0]) for s in p], dt),
        )
        return demonstration(obs, lab, time=t - t[0], rate_hz=rate_hz, metadata=meta)
    if source != "raw":
        raise ValueError(f"source: expected 'auto', 'learner' or 'raw', got {source!r}")
    odo, cmd, las = rec["/chair/odometry"], rec["/user/command"], rec["/laser"]
    if not cmd:  # CAN-only logs: the chair command is the user's command
        cmd = [(t, {"user": p["command"]}) for t, p in rec["/chair/command"]]
    if not odo and not cmd:
        raise ValueError(f"{rec.path}: no /chair/odometry or command messages to compile")
    all_t = [t for s in (odo, cmd, las) for t, _ in s]
    t0, t1 = min(all_t), max(all_t)
    period = 1.0 / rate_hz
    n = math.floor((t1 - t0) / period + 1e-9) + 1
    times = t0 + period * np.arange(n)
    max_age = 2.0 * period if max_age is None else max_age
    io, ok_o = _zoh(times, odo, max_age)
    ic, ok_c = _zoh(times, cmd, max_age)
    mask = ok_c & (ok_o if odo else True)
    vel = np.array([odo[i][1]["velocity"] for i in io]) if odo else np.zeros((n, 2))
    com = np.array([cmd[i][1]["user"] for i in ic])
    if las:
        il, ok_l = _zoh(times, las, max_age)
        laser = np.array([las[i][1]["ranges"] for i in il])
        mask &= ok_l
    else:
        laser = np.full((n, N_LASER), laser_fill)
        meta["laser"] = "absent"
    h = np.array([bool(cmd[i][1].get("h", False)) for i in ic]) & mask
    a = np.array([cmd[i][1].get("demonstrator", [0.0, 0.0]) for i in ic])
    dt = np.float32
    obs = Observation(UserState(vel.astype(dt), com.astype(dt)), EnvironmentState(laser.astype(dt)))
    return demonstration(
        obs, Label(h=h, a=a.astype(dt)), time=times - t0, mask=mask, rate_hz=rate_hz, metadata=meta
    )
