"""The window buffer: turns a stream of inputs ``u_t`` into ``tau x d`` windows.

The window belongs to the *stream*, not to a learner: a model owns one buffer
that advances once per observation, labelled or not, and every learner receives the finished
window ``s_t = (u_{t-tau+1}, ..., u_t)`` as its input. Row 0 is the oldest input, row
``tau - 1`` the newest (the recursive kernel runs from the oldest lag to the newest).

Padding: before ``tau`` inputs exist, the missing older rows repeat the first input, as if the
user had been in that state for the whole window; the step's ``ready`` flag is false until
``tau`` valid inputs have been pushed.

Non-finite inputs (a dropped laser scan, a glitched encoder) never enter the buffer: the row
is replaced by the last valid input (zero-order hold), ``valid`` is false for that step and
``n_invalid`` counts it. Before any valid input there is nothing to hold, so the buffer stays
empty (all zeros, ``count == 0``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ladjax.data.validate import check_array


class WindowState(NamedTuple):
    """Fixed-shape state of a window buffer.

    Attributes:
        buffer: ``(tau, d)`` the last ``tau`` inputs, oldest first.
        count: ``()`` int32, number of valid inputs pushed so far (saturates at 2**31 - 1).
        n_invalid: ``()`` int32, number of non-finite inputs replaced by a hold.
    """

    buffer: Float[Array, "tau d"]
    count: Int[Array, ""]
    n_invalid: Int[Array, ""]


class Window(NamedTuple):
    """What one push returns besides the new state.

    Attributes:
        window: ``(tau, d)`` the current window, oldest row first.
        ready: ``()`` bool, at least ``tau`` valid inputs have been seen (no padding).
        valid: ``()`` bool, this step's input was finite (false: a held value was used).
    """

    window: Float[Array, "tau d"]
    ready: Bool[Array, ""]
    valid: Bool[Array, ""]


def window_init(tau: int, dim: int, dtype=None) -> WindowState:
    """An empty buffer of ``tau`` rows of ``dim`` features (``dtype`` defaults to JAX's float)."""
    if not isinstance(tau, int) or tau < 1:
        raise ValueError(f"tau: expected a positive int (window length in samples), got {tau!r}")
    if not isinstance(dim, int) or dim < 1:
        raise ValueError(f"dim: expected a positive int (features per sample), got {dim!r}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return WindowState(
        buffer=jnp.zeros((tau, dim), dtype),
        count=jnp.zeros((), jnp.int32),
        n_invalid=jnp.zeros((), jnp.int32),
    )


def window_push(state: WindowState, u: Float[Array, " d"]) -> tuple[WindowState, Window]:
    """Push one input ``u`` (``(d,)``) and return the new state and the current window.

    Pure and jit/vmap/scan friendly; ``u``'s shape is checked statically.
    """
    dim = state.buffer.shape[1]
    u = check_array("u", u, (dim,), units="(one input vector)", leading=()).astype(
        state.buffer.dtype
    )
    return window_advance(state, u)


def window_advance(state: WindowState, u: Float[Array, " d"]) -> tuple[WindowState, Window]:
    """:func:`window_push` of a row already checked and cast by its caller: ``u`` must be a
    ``(d,)`` array of the buffer's dtype (a caller that has validated the whole observation
    need not check and cast it twice)."""
    tau, dim = state.buffer.shape
    if u.shape != (dim,) or u.dtype != state.buffer.dtype:
        raise ValueError(
            f"u: expected shape ({dim},) of dtype {state.buffer.dtype} (one input vector), "
            f"got {u.shape} {u.dtype}"
        )
    valid = jnp.all(jnp.isfinite(u))
    have_any = state.count > 0
    newest = state.buffer[-1]
    row = jnp.where(valid, u, newest)
    shifted = jnp.concatenate([state.buffer[1:], row[None]], axis=0)
    first = jnp.broadcast_to(row, (tau, dim))
    buffer = jnp.where(have_any, shifted, jnp.where(valid, first, state.buffer))
    count = jnp.where(
        valid, jnp.minimum(state.count, jnp.iinfo(jnp.int32).max - 1) + 1, state.count
    )
    new = WindowState(
        buffer=buffer,
        count=count.astype(jnp.int32),
        n_invalid=state.n_invalid + (~valid).astype(jnp.int32),
    )
    return new, Window(window=buffer, ready=count >= tau, valid=valid)


def windows_of(
    inputs: Float[Array, "T d"], tau: int
) -> tuple[Float[Array, "T tau d"], Bool[Array, " T"]]:
    """All windows of a finite sequence, exactly as the buffer would produce them.

    Returns ``(windows, ready)`` with ``windows[t]`` the window after pushing ``inputs[t]``.
    """
    inputs = check_array("inputs", inputs, (None,), units="(time-major inputs)")
    if inputs.ndim != 2:
        raise ValueError(f"inputs: expected shape (T, d), got {inputs.shape}")

    def body(state, u):
        state, out = window_push(state, u)
        return state, (out.window, out.ready)

    _, (w, ready) = jax.lax.scan(body, window_init(tau, inputs.shape[1], inputs.dtype), inputs)
    return w, ready
