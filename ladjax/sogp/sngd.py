"""Stochastic natural gradient (SNGD) ascent on log hyper-parameters.

See the docs' *How it works › Hyper-parameter adaptation* page for the mathematics.

An optax-style transformation over a flat parameter vector ``theta`` (use
``jax.flatten_util.ravel_pytree`` for pytrees): ``init(theta) -> SNGDState`` and
``update(grad, state, step_now=None) -> (state, SNGDInfo)``. It is usable on its own with any
differentiable per-step objective: feed it the gradient of the objective at every step.

Since the last step it keeps the mean gradient ``g_bar`` and the regularised empirical Fisher
``F = (lambda0 I + sum_i g_i g_i^T) / (1 + t)`` over the ``t`` gradients seen. Every
``opt_interval`` steps it solves ``F delta = g_bar`` and takes the ascent step
``theta <- clip_box(theta + clip(lr * delta))``, updates the Polyak average of the iterates
(which the model uses), resets the sums, and stops for good after ``stop_patience``
consecutive steps whose largest component is below ``stop_tol``. No step is taken during the
first ``warmup`` gradients. Components with ``mask == False`` never move.

The schedule predicate can be supplied from outside (``step_now``): under ``vmap`` over
configurations pass one computed from an unbatched step counter, so the step (and a model
rebuild after it) stays a real branch instead of a select that runs on every step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


class SNGDState(NamedTuple):
    """Fixed-shape SNGD state for ``n`` parameters.

    Attributes:
        theta: ``(n,)`` current iterate.
        average: ``(n,)`` Polyak average of the iterates (the value the model uses).
        grad_sum: ``(n,)`` sum of gradients since the last step.
        fisher_sum: ``(n, n)`` sum of outer products of those gradients.
        count: ``()`` gradients since the last step.
        seen: ``()`` gradients seen in total.
        n_steps: ``()`` steps taken.
        small_run: ``()`` consecutive small steps.
        stopped: ``()`` the stop rule has fired.
    """

    theta: Float[Array, " n"]
    average: Float[Array, " n"]
    grad_sum: Float[Array, " n"]
    fisher_sum: Float[Array, "n n"]
    count: Int[Array, ""]
    seen: Int[Array, ""]
    n_steps: Int[Array, ""]
    small_run: Int[Array, ""]
    stopped: Bool[Array, ""]


class SNGDInfo(NamedTuple):
    """What one ``update`` did: ``stepped`` (a step was taken) and the step ``delta`` applied."""

    stepped: Bool[Array, ""]
    delta: Float[Array, " n"]


@dataclass(frozen=True)
class SNGD:
    """Static settings of the natural-gradient ascent (hashable).

    Attributes:
        learning_rate: step size on ``delta``.
        opt_interval: gradients between steps.
        fisher_reg: ``lambda0``, the Fisher's ridge (keeps ``F`` invertible).
        clip: largest change of one log-parameter in one step.
        lower, upper: box bounds on the log-parameters (scalars or ``(n,)``; ``None`` = none).
        warmup: gradients before the first step.
        stop_tol, stop_patience: stop after this many consecutive steps with
            ``max |delta theta| < stop_tol`` (``stop_patience = 0``: never stop).
        mask: optional ``(n,)`` tuple of bools, the components that adapt.
        averaging: ``"polyak"`` (the mean of the iterates after each step, ``theta_1 ..
            theta_n``: the initial ``theta_0`` is not among them, so one step moves the
            model's values all the way), ``"none"`` (the model uses the
            iterate itself) or a float ``beta`` in (0, 1): exponential averaging
            ``avg <- avg + beta (theta - avg)`` (a tail average that forgets the start).
    """

    learning_rate: float = 0.05
    opt_interval: int = 10
    fisher_reg: float = 1.0
    clip: float = 0.5
    lower: float | tuple | None = -10.0
    upper: float | tuple | None = 10.0
    warmup: int = 50
    stop_tol: float = 1e-4
    stop_patience: int = 0
    mask: tuple[bool, ...] | None = None
    averaging: str | float = "polyak"

    def __post_init__(self):
        a = self.averaging
        if not (a in ("polyak", "none") or (isinstance(a, float) and 0.0 < a <= 1.0)):
            raise ValueError(
                f"averaging: expected 'polyak', 'none' or a float in (0, 1], got {a!r}"
            )
        if self.opt_interval < 1:
            raise ValueError(f"opt_interval: expected >= 1 (samples), got {self.opt_interval}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate: expected > 0, got {self.learning_rate}")
        if not self.fisher_reg > 0:
            raise ValueError(f"fisher_reg: expected > 0, got {self.fisher_reg}")
        if not self.clip > 0:
            raise ValueError(f"clip: expected > 0 (log units), got {self.clip}")
        if self.warmup < 0 or self.stop_patience < 0:
            raise ValueError("warmup and stop_patience must be >= 0")

    def init(self, theta: Float[Array, " n"]) -> SNGDState:
        """State for the flat parameter vector ``theta`` (its dtype is kept)."""
        theta = jnp.asarray(theta)
        if theta.ndim != 1:
            raise ValueError(f"theta: expected a flat (n,) vector, got shape {theta.shape}")
        if self.mask is not None and len(self.mask) != theta.shape[0]:
            raise ValueError(f"mask: expected {theta.shape[0]} entries, got {len(self.mask)}")
        n = theta.shape[0]
        zero = jnp.zeros((), jnp.int32)
        return SNGDState(
            theta=theta,
            average=theta,
            grad_sum=jnp.zeros((n,), theta.dtype),
            fisher_sum=jnp.zeros((n, n), theta.dtype),
            count=zero,
            seen=zero,
            n_steps=zero,
            small_run=zero,
            stopped=jnp.zeros((), bool),
        )

    def due(self, seen) -> Bool[Array, ""]:
        """The default schedule: a step is due after gradient number ``seen`` (1-based)."""
        return (seen >= self.warmup) & (seen % self.opt_interval == 0)

    def natural_direction(self, state: SNGDState) -> Float[Array, " n"]:
        """``delta`` solving ``F delta = g_bar`` for the gradients accumulated so far."""
        n = state.theta.shape[0]
        t = jnp.maximum(state.count, 1).astype(state.theta.dtype)
        g_bar = state.grad_sum / t
        fisher = (self.fisher_reg * jnp.eye(n, dtype=g_bar.dtype) + state.fisher_sum) / (1.0 + t)
        if self.mask is not None:
            # frozen components: identity rows/cols so they neither move nor couple
            m = jnp.asarray(self.mask)
            fisher = jnp.where(m[:, None] & m[None, :], fisher, jnp.eye(n, dtype=g_bar.dtype))
            g_bar = jnp.where(m, g_bar, 0.0)
        return jax.scipy.linalg.solve(fisher, g_bar, assume_a="pos")

    def _step(self, state: SNGDState) -> tuple[SNGDState, Float[Array, " n"]]:
        delta = jnp.clip(self.learning_rate * self.natural_direction(state), -self.clip, self.clip)
        if self.mask is not None:
            delta = jnp.where(jnp.asarray(self.mask), delta, 0.0)
        theta = state.theta + delta
        if self.lower is not None:
            theta = jnp.maximum(theta, jnp.asarray(self.lower, theta.dtype))
        if self.upper is not None:
            theta = jnp.minimum(theta, jnp.asarray(self.upper, theta.dtype))
        applied = theta - state.theta
        if self.averaging == "polyak":
            weight = 1.0 / (state.n_steps + 1).astype(theta.dtype)
        elif self.averaging == "none":
            weight = 1.0
        else:
            weight = jnp.maximum(self.averaging, 1.0 / (state.n_steps + 1).astype(theta.dtype))
        average = state.average + (theta - state.average) * weight
        small = jnp.max(jnp.abs(applied)) < self.stop_tol
        small_run = jnp.where(small, state.small_run + 1, 0)
        stopped = (self.stop_patience > 0) & (small_run >= self.stop_patience)
        new = state._replace(
            theta=theta,
            average=average,
            grad_sum=jnp.zeros_like(state.grad_sum),
            fisher_sum=jnp.zeros_like(state.fisher_sum),
            count=jnp.zeros_like(state.count),
            n_steps=state.n_steps + 1,
            small_run=small_run.astype(jnp.int32),
            stopped=stopped,
        )
        return new, applied

    def update(
        self, grad: Float[Array, " n"], state: SNGDState, step_now=None
    ) -> tuple[SNGDState, SNGDInfo]:
        """Accumulate one gradient; take a step when one is due.

        Args:
            grad: ``(n,)`` gradient of the objective to *maximise* at this step. A non-finite
                gradient is ignored (not accumulated, not counted).
            state: the current state.
            step_now: optional bool scalar overriding the schedule (see the module doc).
        """
        ok = jnp.all(jnp.isfinite(grad))
        g = jnp.where(ok, grad, 0.0)
        acc = state._replace(
            grad_sum=state.grad_sum + g,
            fisher_sum=state.fisher_sum + jnp.outer(g, g),
            count=state.count + ok.astype(jnp.int32),
            seen=state.seen + ok.astype(jnp.int32),
        )
        able = ~state.stopped & (acc.count > 0)
        zero = jnp.zeros_like(state.theta)
        if step_now is None:
            stepped = self.due(acc.seen) & able
            new, delta = jax.lax.cond(stepped, self._step, lambda s: (s, zero), acc)
            return new, SNGDInfo(stepped=stepped, delta=delta)

        # External (typically unbatched) schedule: branch on it alone, gate per state inside.
        def gated(s):
            stepped_state, d = self._step(s)
            keep = jax.tree_util.tree_map(lambda a, b: jnp.where(able, a, b), stepped_state, s)
            return keep, jnp.where(able, d, 0.0)

        new, delta = jax.lax.cond(jnp.asarray(step_now), gated, lambda s: (s, zero), acc)
        return new, SNGDInfo(stepped=jnp.asarray(step_now) & able, delta=delta)
