"""Stochastic natural gradient (SNGD) on log hyper-parameters, as an optax transformation.

See the docs' *How it works › Hyper-parameter adaptation* page for the mathematics.

:func:`sngd` is an ``optax.GradientTransformationExtraArgs``: ``init(params)`` and
``update(grads, state, params, *, step_now=None) -> (updates, state)``, with optax's
conventions (``grads`` is the gradient of a loss to *minimise*; ``optax.apply_updates(params,
updates)`` takes the step), so it chains: ``optax.chain(sngd(...), optax.clip(0.1))``.
Parameters may be any pytree of float arrays; the transformation works on their flattened
vector (``jax.flatten_util.ravel_pytree`` order).

Since the last step it keeps the mean gradient ``g_bar`` and the regularised empirical Fisher
``F = (lambda0 I + sum_i g_i g_i^T) / (1 + t)`` over the ``t`` gradients seen. Every
``opt_interval`` gradients it solves ``F delta = g_bar`` and returns the update
``clip_box(theta - clip(lr * delta)) - theta`` (zero between steps), resets the sums, and
stops for good after ``stop_patience`` consecutive steps whose largest component is below
``stop_tol``. No step is taken during the first ``warmup`` gradients. A non-finite gradient is
ignored (not accumulated, not counted). Components with ``mask == False`` never move. The box
bounds need ``params``; a transformation chained after this one may move the iterate off the
box.

:class:`SNGD` holds the same settings as a hashable static config (what ``OIESGP`` and
``LADConfig`` store) plus the averaging of the iterates that the model uses, and its
``init``/``update`` run the transformation on a flat iterate for an objective to *maximise*
(the OIESGP's log predictive density).

The schedule predicate can be supplied from outside (``step_now``): under ``vmap`` over
configurations pass one computed from an unbatched step counter, so the step (and a model
rebuild after it) stays a real branch instead of a select that runs on every step.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import optax
from jaxtyping import Array, Bool, Float, Int


class SNGDTransformState(NamedTuple):
    """The state of :func:`sngd` for ``n`` flattened parameters.

    Attributes:
        grad_sum: ``(n,)`` sum of gradients since the last step.
        fisher_sum: ``(n, n)`` sum of outer products of those gradients.
        count: ``()`` gradients since the last step.
        seen: ``()`` gradients seen in total.
        n_steps: ``()`` steps taken.
        small_run: ``()`` consecutive small steps.
        stopped: ``()`` the stop rule has fired.
    """

    grad_sum: Float[Array, " n"]
    fisher_sum: Float[Array, "n n"]
    count: Int[Array, ""]
    seen: Int[Array, ""]
    n_steps: Int[Array, ""]
    small_run: Int[Array, ""]
    stopped: Bool[Array, ""]


_ITERATE = [("theta", Float[Array, " n"]), ("average", Float[Array, " n"])]


class SNGDState(
    NamedTuple("_SNGDFields", _ITERATE + list(SNGDTransformState.__annotations__.items()))
):
    """:class:`SNGD`'s state: the iterate, its average and, flat after them, the fields of
    :class:`SNGDTransformState`.

    Attributes:
        theta: ``(n,)`` current iterate.
        average: ``(n,)`` average of the iterates (the value the model uses).
        grad_sum, fisher_sum, count, seen, n_steps, small_run, stopped: as in
            :class:`SNGDTransformState`.
    """

    __slots__ = ()

    @property
    def transform(self) -> SNGDTransformState:
        """The :func:`sngd` transformation's part of this state."""
        return SNGDTransformState(*self[2:])


class SNGDInfo(NamedTuple):
    """What one ``update`` did: ``stepped`` (a step was taken) and the step ``delta`` applied."""

    stepped: Bool[Array, ""]
    delta: Float[Array, " n"]


def _check_settings(learning_rate, opt_interval, fisher_reg, clip, warmup, stop_patience):
    if opt_interval < 1:
        raise ValueError(f"opt_interval: expected >= 1 (samples), got {opt_interval}")
    if not learning_rate > 0:
        raise ValueError(f"learning_rate: expected > 0, got {learning_rate}")
    if not fisher_reg > 0:
        raise ValueError(f"fisher_reg: expected > 0, got {fisher_reg}")
    if not clip > 0:
        raise ValueError(f"clip: expected > 0 (log units), got {clip}")
    if warmup < 0 or stop_patience < 0:
        raise ValueError("warmup and stop_patience must be >= 0")


def due(seen, opt_interval: int, warmup: int) -> Bool[Array, ""]:
    """The default schedule: a step is due after gradient number ``seen`` (1-based)."""
    return (seen >= warmup) & (seen % opt_interval == 0)


@dataclass(frozen=True)
class _NaturalGradient:
    """The transformation's settings and its pure ``init``/``update`` (see :func:`sngd`)."""

    learning_rate: float
    opt_interval: int
    fisher_reg: float
    clip: float
    lower: float | tuple | None
    upper: float | tuple | None
    warmup: int
    stop_tol: float
    stop_patience: int
    mask: tuple[bool, ...] | None

    def init(self, params) -> SNGDTransformState:
        flat, _ = jax.flatten_util.ravel_pytree(params)
        if self.mask is not None and len(self.mask) != flat.shape[0]:
            raise ValueError(f"mask: expected {flat.shape[0]} entries, got {len(self.mask)}")
        n = flat.shape[0]
        zero = jnp.zeros((), jnp.int32)
        return SNGDTransformState(
            grad_sum=jnp.zeros((n,), flat.dtype),
            fisher_sum=jnp.zeros((n, n), flat.dtype),
            count=zero,
            seen=zero,
            n_steps=zero,
            small_run=zero,
            stopped=jnp.zeros((), bool),
        )

    def direction(self, state: SNGDTransformState) -> Float[Array, " n"]:
        """``F^{-1} g_bar`` for the gradients accumulated so far."""
        n = state.grad_sum.shape[0]
        t = jnp.maximum(state.count, 1).astype(state.grad_sum.dtype)
        g_bar = state.grad_sum / t
        fisher = (self.fisher_reg * jnp.eye(n, dtype=g_bar.dtype) + state.fisher_sum) / (1.0 + t)
        if self.mask is not None:
            # frozen components: identity rows/cols so they neither move nor couple
            m = jnp.asarray(self.mask)
            fisher = jnp.where(m[:, None] & m[None, :], fisher, jnp.eye(n, dtype=g_bar.dtype))
            g_bar = jnp.where(m, g_bar, 0.0)
        return jax.scipy.linalg.solve(fisher, g_bar, assume_a="pos")

    def _step(self, state: SNGDTransformState, theta):
        delta = jnp.clip(-self.learning_rate * self.direction(state), -self.clip, self.clip)
        if self.mask is not None:
            delta = jnp.where(jnp.asarray(self.mask), delta, 0.0)
        new_theta = theta + delta
        if self.lower is not None:
            new_theta = jnp.maximum(new_theta, jnp.asarray(self.lower, theta.dtype))
        if self.upper is not None:
            new_theta = jnp.minimum(new_theta, jnp.asarray(self.upper, theta.dtype))
        applied = new_theta - theta
        small = jnp.max(jnp.abs(applied)) < self.stop_tol
        small_run = jnp.where(small, state.small_run + 1, 0)
        stopped = (self.stop_patience > 0) & (small_run >= self.stop_patience)
        new = state._replace(
            grad_sum=jnp.zeros_like(state.grad_sum),
            fisher_sum=jnp.zeros_like(state.fisher_sum),
            count=jnp.zeros_like(state.count),
            n_steps=state.n_steps + 1,
            small_run=small_run.astype(jnp.int32),
            stopped=stopped,
        )
        return new, applied

    def update(self, updates, state: SNGDTransformState, params=None, *, step_now=None, **_):
        grad, unravel = jax.flatten_util.ravel_pytree(updates)
        if params is None:
            if self.lower is not None or self.upper is not None:
                raise ValueError(
                    "params: sngd with box bounds (lower/upper) needs the current parameters"
                )
            theta = jnp.zeros_like(grad)
        else:
            theta = jax.flatten_util.ravel_pytree(params)[0]
        ok = jnp.all(jnp.isfinite(grad))
        g = jnp.where(ok, grad, 0.0)
        acc = state._replace(
            grad_sum=state.grad_sum + g,
            fisher_sum=state.fisher_sum + jnp.outer(g, g),
            count=state.count + ok.astype(jnp.int32),
            seen=state.seen + ok.astype(jnp.int32),
        )
        able = ~state.stopped & (acc.count > 0)
        zero = jnp.zeros_like(theta)
        if step_now is None:
            stepped = due(acc.seen, self.opt_interval, self.warmup) & able
            new, delta = jax.lax.cond(
                stepped, lambda s: self._step(s, theta), lambda s: (s, zero), acc
            )
            return unravel(delta), new

        # External (typically unbatched) schedule: branch on it alone, gate per state inside.
        def gated(s):
            stepped_state, d = self._step(s, theta)
            keep = jax.tree_util.tree_map(lambda a, b: jnp.where(able, a, b), stepped_state, s)
            return keep, jnp.where(able, d, 0.0)

        new, delta = jax.lax.cond(jnp.asarray(step_now), gated, lambda s: (s, zero), acc)
        return unravel(delta), new


def sngd(
    learning_rate: float = 0.05,
    opt_interval: int = 10,
    fisher_reg: float = 1.0,
    clip: float = 0.5,
    lower: float | tuple | None = -10.0,
    upper: float | tuple | None = 10.0,
    warmup: int = 50,
    stop_tol: float = 1e-4,
    stop_patience: int = 0,
    mask: tuple[bool, ...] | None = None,
) -> optax.GradientTransformationExtraArgs:
    """Stochastic natural-gradient descent as an optax transformation (see the module doc).

    Args:
        learning_rate: step size on ``delta``.
        opt_interval: gradients between steps.
        fisher_reg: ``lambda0``, the Fisher's ridge (keeps ``F`` invertible).
        clip: largest change of one flattened parameter in one step.
        lower, upper: box bounds on the parameters (scalars or ``(n,)``; ``None`` = none).
            With either set, ``update`` needs ``params``.
        warmup: gradients before the first step.
        stop_tol, stop_patience: stop after this many consecutive steps with
            ``max |delta theta| < stop_tol`` (``stop_patience = 0``: never stop).
        mask: optional ``(n,)`` tuple of bools over the flattened parameters, the
            components that move.

    Returns:
        ``init(params) -> SNGDTransformState`` and ``update(grads, state, params=None, *,
        step_now=None) -> (updates, state)``; ``step_now`` (a bool scalar) replaces the
        schedule.
    """
    _check_settings(learning_rate, opt_interval, fisher_reg, clip, warmup, stop_patience)
    t = _NaturalGradient(
        learning_rate,
        opt_interval,
        fisher_reg,
        clip,
        lower,
        upper,
        warmup,
        stop_tol,
        stop_patience,
        None if mask is None else tuple(bool(m) for m in mask),
    )
    return optax.GradientTransformationExtraArgs(t.init, t.update)


@dataclass(frozen=True)
class SNGD:
    """Static settings of the natural-gradient ascent (hashable), and the averaging.

    ``learning_rate``, ``opt_interval``, ``fisher_reg``, ``clip``, ``lower``, ``upper``,
    ``warmup``, ``stop_tol``, ``stop_patience`` and ``mask`` are the settings of
    :func:`sngd` (``clip``, ``lower`` and ``upper`` in log units of the hyper-parameters,
    ``opt_interval`` and ``warmup`` in samples).

    Attributes:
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
        _check_settings(
            self.learning_rate,
            self.opt_interval,
            self.fisher_reg,
            self.clip,
            self.warmup,
            self.stop_patience,
        )

    def transformation(self) -> optax.GradientTransformationExtraArgs:
        """These settings' :func:`sngd` transformation (without the averaging)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "averaging"}
        return sngd(**kw)

    def init(self, theta: Float[Array, " n"]) -> SNGDState:
        """State for the flat parameter vector ``theta`` (its dtype is kept)."""
        theta = jnp.asarray(theta)
        if theta.ndim != 1:
            raise ValueError(f"theta: expected a flat (n,) vector, got shape {theta.shape}")
        return SNGDState(theta, theta, *self.transformation().init(theta))

    def due(self, seen) -> Bool[Array, ""]:
        """The default schedule: a step is due after gradient number ``seen`` (1-based)."""
        return due(seen, self.opt_interval, self.warmup)

    def update(
        self, grad: Float[Array, " n"], state: SNGDState, step_now=None
    ) -> tuple[SNGDState, SNGDInfo]:
        """Accumulate one gradient; take a step (and average the iterates) when one is due.

        Args:
            grad: ``(n,)`` gradient of the objective to *maximise* at this step (the
                transformation descends on its negative). A non-finite gradient is ignored.
            state: the current state.
            step_now: optional bool scalar overriding the schedule (see the module doc).
        """
        old = state.transform
        delta, new = self.transformation().update(-grad, old, state.theta, step_now=step_now)
        stepped = new.n_steps != old.n_steps
        theta = optax.apply_updates(state.theta, delta)
        if self.averaging == "polyak":
            weight = 1.0 / (old.n_steps + 1).astype(theta.dtype)
        elif self.averaging == "none":
            weight = 1.0
        else:
            weight = jnp.maximum(self.averaging, 1.0 / (old.n_steps + 1).astype(theta.dtype))
        moved = state.average + (theta - state.average) * weight
        average = jnp.where(stepped, moved, state.average)
        return SNGDState(theta, average, *new), SNGDInfo(stepped=stepped, delta=delta)
