"""Boundary validation: clear errors that name the field, the expected shape and the units.

These checks look only at structure, shapes and dtypes, which are static under ``jax.jit``,
so they are safe to call on tracers and cost nothing at run time. Finiteness is *not*
checked here: inside jitted updates a non-finite sample is skipped and counted instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._compat import Tracer
from ladjax.data.types import (
    N_LASER,
    AssistantState,
    EnvironmentState,
    Label,
    Observation,
    UserState,
)

_OBS_FIELDS: dict[str, tuple[int, str]] = {
    "user.velocity": (2, "(v_x [m/s], v_theta [rad/s])"),
    "user.command": (2, "(u_x [m/s], u_theta [rad/s])"),
    "environment.laser": (N_LASER, "laser ranges [m]"),
    "assistant.command": (2, "(a_x [m/s], a_theta [rad/s])"),
}


def check_array(
    name: str,
    value,
    trailing: Sequence[int | None],
    *,
    units: str = "",
    kind: str = "float",
    leading: tuple[int, ...] | None = None,
    dtype=None,
):
    """Check one array argument and return it as a JAX array.

    Args:
        name: the argument's name, used in the error message.
        value: anything ``jnp.asarray`` accepts (or a tracer).
        trailing: expected trailing shape; ``None`` entries match any size.
        units: a short description of the units, for the message.
        kind: ``"float"`` (real floating or integer, converted to float), ``"bool"`` or ``"int"``.
        leading: if given, the exact leading (batch) shape required.
        dtype: if given, the result's dtype, never weakly typed (a host value, Python scalars
            included, is cast in numpy before it goes to the device).

    Raises:
        TypeError: if the value is not numeric (or not of the right kind).
        ValueError: if its shape does not match.
    """
    if value is None:
        raise ValueError(f"{name}: missing (expected an array of shape {_fmt(trailing)} {units})")
    host = False
    if not isinstance(value, jax.Array | Tracer):
        np_value = np.asarray(value)
        if np_value.dtype.kind not in "biuf":
            raise TypeError(
                f"{name}: expected a real floating dtype{' ' + units if units else ''}, "
                f"got {np_value.dtype}"
            )
        value = np_value
        # Host arrays are checked and converted in numpy and put on the device once: eager
        # jnp (even jnp.asarray) compiles a small program for every new shape, 15-70 ms
        # each. Python scalars keep jnp's weak type.
        host = np_value.ndim > 0 or dtype is not None
    if host:
        arr = value.astype(jax.dtypes.canonicalize_dtype(value.dtype), copy=False)
    else:
        try:
            arr = jnp.asarray(value)
        except TypeError as err:
            raise TypeError(f"{name}: expected an array, got {type(value).__name__}") from err
    dt = arr.dtype
    if kind == "float":
        if not (jnp.issubdtype(dt, jnp.floating) or jnp.issubdtype(dt, jnp.integer)):
            raise TypeError(f"{name}: expected a real floating dtype, got {dt}")
        if jnp.issubdtype(dt, jnp.integer):
            arr = arr.astype(jnp.result_type(float))
    elif kind == "bool":
        if not (
            dt == jnp.bool_ or jnp.issubdtype(dt, jnp.integer) or jnp.issubdtype(dt, jnp.floating)
        ):
            raise TypeError(f"{name}: expected a boolean array, got {dt}")
    elif kind == "int":
        if not jnp.issubdtype(dt, jnp.integer):
            raise TypeError(f"{name}: expected an integer array, got {dt}")
    n = len(trailing)
    shape = arr.shape
    ok = arr.ndim >= n and all(
        t is None or s == t for s, t in zip(shape[arr.ndim - n :], trailing, strict=True)
    )
    if ok and leading is not None:
        ok = tuple(shape[: arr.ndim - n]) == tuple(leading)
    if not ok:
        want = _fmt(trailing) if leading is None else str(tuple(leading) + tuple(trailing))
        raise ValueError(
            f"{name}: expected shape {want}{' ' + units if units else ''}, got {tuple(shape)}"
        )
    if dtype is not None and (arr.dtype != dtype or getattr(arr, "weak_type", False)):
        arr = arr.astype(dtype)  # numpy on the host, one convert on the device otherwise
    return jax.device_put(arr) if host else arr


def _fmt(trailing: Sequence[int | None]) -> str:
    inner = ", ".join("n" if t is None else str(t) for t in trailing)
    return f"(..., {inner})" if trailing else "(...)"


def _observation_leaves(obs) -> dict:
    """The observation's arrays by field name, after checking its structure's types."""
    if not isinstance(obs, Observation):
        raise TypeError(f"observation: expected ladjax.data.Observation, got {type(obs).__name__}")
    if not isinstance(obs.user, UserState):
        raise TypeError(f"observation.user: expected UserState, got {type(obs.user).__name__}")
    if not isinstance(obs.environment, EnvironmentState):
        raise TypeError(
            "observation.environment: expected EnvironmentState, got "
            f"{type(obs.environment).__name__}"
        )
    if obs.assistant is not None and not isinstance(obs.assistant, AssistantState):
        raise TypeError(
            f"observation.assistant: expected AssistantState or None, got "
            f"{type(obs.assistant).__name__}"
        )
    leaves = {
        "user.velocity": obs.user.velocity,
        "user.command": obs.user.command,
    }
    if obs.assistant is not None:
        leaves["assistant.command"] = obs.assistant.command
    leaves["environment.laser"] = obs.environment.laser
    return leaves


def validate_observation(obs, *, batch_shape: tuple[int, ...] | None = None) -> Observation:
    """Validate an :class:`Observation` and return it with every leaf as a JAX array.

    Args:
        obs: the observation (any leading axes shared by all leaves).
        batch_shape: if given, the exact leading shape every leaf must have (``()`` for a
            single observation).

    Raises:
        TypeError: if ``obs`` is not an Observation or a leaf is not numeric.
        ValueError: if a field is missing or mis-shaped; the message names the field
            (``observation.user.velocity`` ...), its expected shape and its units.
    """
    leaves = _observation_leaves(obs)
    checked = {}
    lead = batch_shape
    for key, value in leaves.items():
        size, units = _OBS_FIELDS[key]
        arr = check_array(f"observation.{key}", value, (size,), units=units, leading=lead)
        if lead is None:
            lead = arr.shape[:-1]
        checked[key] = arr
    return Observation(
        user=UserState(velocity=checked["user.velocity"], command=checked["user.command"]),
        environment=EnvironmentState(laser=checked["environment.laser"]),
        assistant=None
        if obs.assistant is None
        else AssistantState(command=checked["assistant.command"]),
    )


def validate_label(label, *, batch_shape: tuple[int, ...] | None = None) -> Label:
    """Validate a :class:`Label` (``h``: ``(...)`` bool/0-1, ``a``: ``(..., 2)`` m/s, rad/s)."""
    if not isinstance(label, Label):
        raise TypeError(f"label: expected ladjax.data.Label, got {type(label).__name__}")
    a = check_array(
        "label.a", label.a, (2,), units="(a_x [m/s], a_theta [rad/s])", leading=batch_shape
    )
    h = check_array("label.h", label.h, (), units="(assist flag, 0/1)", kind="bool")
    if h.shape != a.shape[:-1]:
        raise ValueError(
            f"label.h: expected shape {a.shape[:-1]} (that of label.a[..., 0]), got {h.shape}"
        )
    return Label(h=h, a=a)


def _host_vector(name: str, value, size: int | None, units: str, dtype) -> np.ndarray:
    want = () if size is None else (size,)
    if value is None:
        raise ValueError(f"{name}: missing (expected an array of shape {want} {units})")
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name}: expected a real floating dtype {units}, got {arr.dtype}")
    if arr.shape != want:
        raise ValueError(f"{name}: expected shape {want} {units}, got {arr.shape}")
    return arr.astype(dtype, copy=False).reshape(-1)


def observation_vector(obs, dtype=np.float32) -> np.ndarray:
    """One observation as a host ``(d,)`` numpy vector in the order of
    :func:`~ladjax.data.types.features`, checked as :func:`validate_observation` checks it
    (same messages) but without touching a device: for host loops that hand a jitted
    function one array a step.

    Raises:
        TypeError / ValueError: for a mis-typed, missing or mis-shaped field, naming it.
    """
    leaves = _observation_leaves(obs)
    sizes = [_OBS_FIELDS[key][0] for key in leaves]
    values = list(leaves.values())
    # the common case in few operations (a live loop calls this once a step)
    if all(
        type(v) is np.ndarray and v.shape == (n,) and v.dtype.kind in "biuf"
        for v, n in zip(values, sizes, strict=True)
    ):
        return np.concatenate(values, dtype=dtype)
    parts = []
    for key, value in leaves.items():
        size, units = _OBS_FIELDS[key]
        parts.append(_host_vector(f"observation.{key}", value, size, units, dtype))
    return np.concatenate(parts)


def label_vector(label, dtype=np.float32) -> np.ndarray:
    """One label as a host ``(3,)`` numpy vector ``(h, a_x, a_theta)`` (``h`` as 0/1), checked
    on the host as :func:`validate_label` checks it."""
    if not isinstance(label, Label):
        raise TypeError(f"label: expected ladjax.data.Label, got {type(label).__name__}")
    h = _host_vector("label.h", label.h, None, "(assist flag, 0/1)", dtype)
    a = _host_vector("label.a", label.a, 2, "(a_x [m/s], a_theta [rad/s])", dtype)
    return np.concatenate([h, a])


def require_positive(name: str, value, units: str = "") -> np.ndarray:
    """Check that a concrete hyper-parameter is finite and > 0; return it as a numpy array."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(
            f"{name}: must be finite and > 0{' (' + units + ')' if units else ''}, got {value!r}"
        )
    return arr


def observation(
    velocity,
    command,
    laser,
    assistant_command=None,
) -> Observation:
    """Build an :class:`Observation` from plain arrays (validated by :func:`validate_observation`).

    Args:
        velocity: ``(..., 2)`` measured ``(v_x [m/s], v_theta [rad/s])``.
        command: ``(..., 2)`` user command ``(u_x [m/s], u_theta [rad/s])``.
        laser: ``(..., 15)`` laser ranges [m].
        assistant_command: optional ``(..., 2)`` assistant command.
    """
    obs = Observation(
        user=UserState(velocity=velocity, command=command),
        environment=EnvironmentState(laser=laser),
        assistant=None if assistant_command is None else AssistantState(command=assistant_command),
    )
    return validate_observation(obs)
