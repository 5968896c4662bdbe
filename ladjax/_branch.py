"""Run a step on fixed-shape state only where a predicate holds, without copying the state
where it does not."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp

_MODE = threading.local()


@contextlib.contextmanager
def as_selects():
    """Trace the :func:`cond_or_keep` calls inside as selects: ``fn`` runs on every call
    and its result is kept where the predicate holds.

    For programs whose predicates are batched anyway (``vmap`` over runs with counters of
    their own, as the §5 protocol's permutations): a batched branch runs ``fn`` for the
    whole batch whenever one element needs it, and as a loop it also brings its predicate
    back to the host, every step, on a GPU. As selects the step has no control flow left,
    so XLA can launch it as one command buffer. It acts at trace time only: a ``jax.jit``
    traced inside must have it in its cache key (a static argument).
    """
    before = getattr(_MODE, "selects", False)
    _MODE.selects = True
    try:
        yield
    finally:
        _MODE.selects = before


def selecting() -> bool:
    """Whether :func:`cond_or_keep` calls are being traced as selects (inside
    :func:`as_selects`). A caller whose update writes only a few rows of a large state can
    then gate those writes itself, instead of letting a select read and write all of it."""
    return getattr(_MODE, "selects", False)


def _select(pred, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(pred, a, b), new, old)


def cond_or_keep(pred, fn: Callable, operand):
    """``fn(operand)`` (which returns ``(new_operand, aux)``) where ``pred``, else
    ``(operand, aux of zeros)``, as a real branch.

    Written as a ``lax.while_loop`` of at most one trip rather than a ``lax.cond``. A
    conditional's result lives in buffers of its own, so the untaken "keep" branch of a
    ``lax.cond`` copies the whole operand into them (measured: a dozen full copies of the
    experts' covariances and bases per step of a GPU sweep). A loop updates its carry in
    place, so keeping the operand costs nothing. Under ``vmap`` with an unbatched ``pred``
    it stays a branch. With a batched ``pred`` it runs ``fn`` once for the whole batch where
    any element needs it and selects, which is the work of a batched ``lax.cond`` but with
    a reduction of the predicate and, on a GPU, a host round trip more: use it for
    predicates that stay unbatched (shared schedules, shared labels).

    ``fn`` must return an operand of the same structure, shapes and dtypes. Not
    reverse-mode differentiable (no update of a learner is). Inside :func:`as_selects` it
    is a select instead.
    """
    if selecting():
        pred = jnp.asarray(pred, bool)
        new, aux = fn(operand)
        zeros = jax.tree_util.tree_map(jnp.zeros_like, aux)
        return _select(pred, new, operand), _select(pred, aux, zeros)
    aux_shape = jax.eval_shape(fn, operand)[1]
    aux0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), aux_shape)

    def body(carry):
        _, o, _ = carry
        new, aux = fn(o)
        return jnp.zeros((), bool), new, aux

    _, out, aux = jax.lax.while_loop(
        lambda carry: carry[0], body, (jnp.asarray(pred, bool), operand, aux0)
    )
    return out, aux


def gate_or_keep(pred, fn: Callable, operand):
    """``fn(operand, gate)`` (which returns ``(new_operand, aux)``) where ``pred``, else
    ``(operand, aux of zeros)``, for an ``fn`` that can gate its own writes.

    ``fn(operand, None)`` updates unconditionally; ``fn(operand, gate)`` with a traced bool
    makes every write conditional on ``gate``, so that ``gate = False`` returns ``operand``
    exactly. Outside :func:`as_selects` this is :func:`cond_or_keep` of ``fn(o, None)``.
    Inside it, ``fn`` runs gated by ``pred``: an update that writes a few rows of a large
    operand then costs those rows, where a select would read and write all of it.
    """
    if selecting():
        pred = jnp.asarray(pred, bool)
        new, aux = fn(operand, pred)
        zeros = jax.tree_util.tree_map(jnp.zeros_like, aux)
        return new, _select(pred, aux, zeros)
    return cond_or_keep(pred, lambda o: fn(o, None), operand)


def run_if(pred, fn: Callable, operand):
    """``fn(operand)`` (same structure, shapes and dtypes) where ``pred``, else ``operand``;
    in place like :func:`cond_or_keep`."""
    return cond_or_keep(pred, lambda o: (fn(o), ()), operand)[0]
