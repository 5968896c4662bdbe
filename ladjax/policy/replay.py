"""Replay demonstrations through the LAD step inside ``lax.scan``.

Prequential mode (``learn=True``) predicts each step, then learns from its label, so the
outputs are honest online predictions; test mode (``learn=False``) only predicts. Several
demonstrations (a leading batch axis on the :class:`~ladjax.data.Demonstration`) are replayed
one after another into the same model, with the window buffer emptied at the start of each
(a demonstration is a new drive). Padded steps (``mask == False``) leave the state unchanged
and output zeros (``valid`` is ``False``).

The compiled program depends on the demonstration's shape. So that recordings of different
lengths share one program, :func:`replay` pads ``T`` up to :func:`bucket_length` (the next
power of two, at least 64) with masked steps, which cost a skipped branch each, and cuts
the outputs back to ``T``: states and outputs are those of the unpadded replay, bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import operator

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._branch import cond_or_keep
from ladjax._compat import is_tracer
from ladjax._jit import lazy_jit
from ladjax.data.demonstration import Demonstration
from ladjax.data.window import window_init
from ladjax.policy.config import LADConfig
from ladjax.policy.model import LADState, PolicyOutput, step


def as_batch(demo: Demonstration) -> Demonstration:
    """``demo`` with a leading batch axis ``(N, T)`` (``N = 1`` for one ``(T,)``), checked;
    shared with :mod:`ladjax.policy.sweeps`."""
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo: expected ladjax.data.Demonstration, got {type(demo).__name__}")
    if len(demo.batch_shape) > 1:
        raise ValueError(
            f"demo: expected one demonstration (T,) or a sequence of them (N, T), "
            f"got batch shape {demo.batch_shape}"
        )
    if not demo.batch_shape:
        demo = jax.tree_util.tree_map(lambda x: x[None], demo)
    return demo


def bucket_length(n_steps: int, minimum: int = 64) -> int:
    """The padded length :func:`replay` compiles for a demonstration of ``n_steps`` steps:
    the next power of two, and at least ``minimum``."""
    n_steps = operator.index(n_steps)
    if n_steps < 0:
        raise ValueError(f"n_steps: expected a count of steps >= 0, got {n_steps}")
    return max(operator.index(minimum), 1 << max(n_steps - 1, 0).bit_length())


def _pad_steps(demo: Demonstration, length: int) -> Demonstration:
    """``(N, T)`` demonstrations padded to ``(N, length)`` with masked steps (``h`` false) that
    repeat each one's step ``T - 1``, so their features stay finite. In numpy where the
    arrays are concrete: jnp's eager ops would compile small programs for every new ``T``."""
    extra = length - demo.n_steps
    if extra <= 0:
        return demo
    xp = jnp if any(is_tracer(x) for x in jax.tree_util.tree_leaves(demo)) else np

    def pad(x):
        x = xp.asarray(x)
        return xp.concatenate([x, xp.repeat(x[:, -1:], extra, axis=1)], axis=1)

    padded = jax.tree_util.tree_map(pad, demo)
    mask = padded.mask & (xp.arange(length) < demo.n_steps)
    return dataclasses.replace(
        padded, mask=mask, label=padded.label._replace(h=padded.label.h & mask)
    )


@functools.partial(jax.jit, static_argnames=("n_steps", "single"))
def _cut(out, n_steps: int, single: bool):
    """The outputs' first ``n_steps`` steps, without the batch axis where ``single``."""
    return jax.tree_util.tree_map(lambda x: x[0, :n_steps] if single else x[:, :n_steps], out)


def scan_demos(step_fn, state, demo: Demonstration, learn: bool, tau: int, dim: int):
    """Run ``step_fn(state, obs, label_or_None)`` over ``(N, T)`` demos (time inside)."""

    def one_step(s, t):
        obs, label, m = t

        # A real branch on the (unbatched) mask: a select of new and old state would copy
        # every expert of every configuration on every step.
        return cond_or_keep(m, lambda s: step_fn(s, obs, label if learn else None), s)

    def one_demo(s, d):
        s = s._replace(window=window_init(tau, dim, s.window.buffer.dtype))
        return jax.lax.scan(one_step, s, (d.observation, d.label, d.mask))

    xs = Demonstration(demo.observation, demo.label, demo.mask, demo.time)
    return jax.lax.scan(one_demo, state, xs)


@lazy_jit(static_argnames=("config", "learn"))
def _replay(config, state, demo, learn):
    fn = functools.partial(step, config)
    return scan_demos(fn, state, demo, learn, config.tau, config.dim)


def replay(
    config: LADConfig,
    state: LADState,
    demo: Demonstration,
    *,
    learn: bool = True,
    bucket: bool = True,
) -> tuple[LADState, PolicyOutput]:
    """Replay one demonstration ``(T,)`` or several ``(N, T)`` in order.

    Args:
        config: the model's static config.
        state: the model state to start from.
        demo: the demonstration arrays (its observations must match ``config``'s features).
        learn: prequential (predict, then learn from the label) or test mode (predict only).
        bucket: pad ``T`` to :func:`bucket_length` before compiling, so that demonstrations
            of, say, 300 and 500 steps run one program; ``False`` compiles for ``T`` itself.
            The results are the same either way.

    Returns:
        ``(final_state, outputs)``, the outputs' leaves with leading ``(N, T)`` (``(T,)`` for
        an unbatched ``demo``). One compile per (config, ``N``, bucketed ``T``, learn); the
        demonstration's metadata does not count.
    """
    batch = as_batch(demo)
    single = not demo.batch_shape
    n_steps = batch.n_steps
    if bucket and n_steps:  # an empty demonstration has no step to pad with
        batch = _pad_steps(batch, bucket_length(n_steps))
    # The scan reads no metadata; as a static field it would make every recording its own
    # compile (a compiled recording's metadata names its file).
    batch = dataclasses.replace(batch, metadata=())
    final, out = _replay(config, state, batch, learn)
    if single or batch.n_steps != n_steps:
        out = _cut(out, n_steps, single)
    return final, out
