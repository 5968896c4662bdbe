"""The LAD model and its shared-control policy: one pure ``step`` (paper §3, §4.3, eq. 1).

A :class:`LADState` holds the window buffer, the When-to-Help probit-classifier mixture and the
How-to-Help regressor mixture over ``(a_x, a_theta)``. :func:`step` pushes one observation,
predicts ``p(h = 1 | x)`` and the assistive action, decides whether to assist and which command
goes to the actuators, and, when a :class:`~ladjax.data.Label` is given, learns from it
(*after* predicting, so outputs are prequential). The same function runs in simulation,
replay (``lax.scan``), sweeps (``vmap``) and on live hardware.

Policy (see the docs' *How it works › The LAD policy* page): assist iff both mixtures have
at least one expert and ``p(h = 1 | x) > W_h`` (strictly: far from all data ``p = 0.5``),
and the input was finite. The assistive command is the regressor's mean; otherwise the
user's command passes through. A command that is not finite is replaced by zero velocity
(the chair stops).

Learning: the classifier learns from every labelled sample (target ``+1`` if ``h`` else
``-1``), the regressor only when ``h = 1`` (target ``a``). A non-finite observation, or one
outside the config's physical bounds (:mod:`ladjax.policy.bounds`), is held by the window
buffer and *not* learned from; such a label is skipped by the experts, and so is a sample
whose update would leave an expert non-finite. All are counted.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import log_ndtr, ndtr
from jaxtyping import Array, Bool, Float, Int

from ladjax._branch import gate_or_keep
from ladjax._compat import compiler_options, under_trace
from ladjax.data.types import Label, Observation, features
from ladjax.data.validate import validate_label, validate_observation
from ladjax.data.window import WindowState, window_advance, window_init
from ladjax.mixture import MixtureState
from ladjax.policy.bounds import action_in_bounds, features_in_bounds
from ladjax.policy.config import LADConfig, LADParams
from ladjax.policy.experts import mixtures


class LADState(NamedTuple):
    """Fixed-shape state of a LAD model.

    Attributes:
        window: the ``(tau, d)`` window buffer of feature vectors.
        when: the When-to-Help classifier mixture.
        how: the How-to-Help regressor mixture.
        w_h: ``()`` traced assistance threshold.
        n_steps: ``()`` int32, observations pushed.
        n_labelled: ``()`` int32, labelled samples learned from (the classifier's schedule).
        n_help: ``()`` int32, labelled samples with ``h = 1`` learned from (the regressor's).
        n_invalid: ``()`` int32, non-finite observations (held, not learned from).

    The four counters depend only on the observations and labels, never on hyper-parameters,
    so a sweep can keep them unbatched (see :func:`ladjax.policy.sweep`), which keeps the
    experts' SNGD and rebuild schedules real branches under ``vmap``.
    """

    window: WindowState
    when: MixtureState
    how: MixtureState
    w_h: Float[Array, ""]
    n_steps: Int[Array, ""]
    n_labelled: Int[Array, ""]
    n_help: Int[Array, ""]
    n_invalid: Int[Array, ""]


class PolicyOutput(NamedTuple):
    """What one step returns besides the new state (predictions made *before* learning).

    Attributes:
        p_help: ``()`` ``p(h = 1 | x)`` from the When-to-Help mixture (0.5 far from all data).
        help_score: ``()`` the probit argument ``z``, ``p_help = Phi(z)`` (for stable logs).
        assist: ``()`` bool, the policy takes over.
        action: ``(2,)`` assistive command ``(a_x [m/s], a_theta [rad/s])``, the regressor mean.
        action_var: ``()`` latent variance ``V[f(x)]`` of the action, (m/s)^2 / (rad/s)^2.
        action_noise: ``()`` the regressor's noise variance ``sigma_n^2`` (same units).
        command: ``(2,)`` the command for the actuators: ``action`` when assisting, else the
            user's command; zero velocity if that is not finite.
        n_experts_when, n_experts_how: ``()`` int32, experts in use in each mixture.
        valid: ``()`` bool, the observation was finite.
    """

    p_help: Float[Array, ""]
    help_score: Float[Array, ""]
    assist: Bool[Array, ""]
    action: Float[Array, " 2"]
    action_var: Float[Array, ""]
    action_noise: Float[Array, ""]
    command: Float[Array, " 2"]
    n_experts_when: Int[Array, ""]
    n_experts_how: Int[Array, ""]
    valid: Bool[Array, ""]


def init(config: LADConfig, params: LADParams | None = None) -> LADState:
    """An untrained model: an empty window and two mixtures with no expert.

    Args:
        config: the static configuration.
        params: the traced hyper-parameters (default ``config.params()``).
    """
    if params is None:
        params = config.params()
    if not isinstance(params, LADParams):
        raise TypeError(f"params: expected ladjax.policy.LADParams, got {type(params).__name__}")
    when, how = mixtures(config)
    dtype = params.w_h.dtype
    zero = jnp.zeros((), jnp.int32)
    state = LADState(
        window=window_init(config.tau, config.dim, dtype),
        when=when.init(params.when, w_gen=params.w_gen_when),
        how=how.init(params.how, w_gen=params.w_gen_how),
        w_h=jnp.asarray(params.w_h, dtype),
        n_steps=zero,
        n_labelled=zero,
        n_help=zero,
        n_invalid=zero,
    )
    # Every leaf gets its own buffer (the inits above share zeros and identities), so the
    # state can be donated to a jitted step.
    return jax.tree_util.tree_map(lambda a: jnp.array(a, copy=True), state)


def _check_obs(config: LADConfig, obs) -> Observation:
    obs = validate_observation(obs, batch_shape=())
    if (obs.assistant is not None) != config.with_assistant:
        want = "an AssistantState" if config.with_assistant else "None"
        raise ValueError(
            f"observation.assistant: this model has with_assistant={config.with_assistant}, "
            f"so expected {want}"
        )
    return obs


def predict(config: LADConfig, state: LADState, window, *, rows=None) -> PolicyOutput:
    """The policy's prediction at a ``(tau, d)`` window, without the user's command.

    ``command`` is the assistive action where ``assist`` and zero otherwise; :func:`step`
    fills in the user's command. Pure prediction: no state changes. ``rows``: optional
    ``(when, how)`` mixture kernel rows at ``window`` (``OnlineMixture.kernel_rows``).
    """
    when, how = mixtures(config)
    rw, rh = (None, None) if rows is None else rows
    pw = when.predict(state.when, window, rows=rw)
    ph = how.predict(state.how, window, rows=rh)
    return _output(config, state, pw, ph)


def _output(config: LADConfig, state: LADState, pw, ph) -> PolicyOutput:
    """The :class:`PolicyOutput` of the two mixtures' predictions; ``ph = None`` (no
    How-to-Help prediction) gives NaN actions and no assistance."""
    z = pw.mean[0] / jnp.sqrt(pw.var + pw.noise)
    p = ndtr(z)
    n_when, n_how = count_experts(state)
    if ph is None:
        nan = jnp.full((), jnp.nan, z.dtype)
        mean, var, noise = jnp.full((2,), jnp.nan, z.dtype), nan, nan
        assist = jnp.zeros((), bool)
    else:
        mean, var, noise = ph.mean, ph.var, ph.noise
        assist = (n_when > 0) & (n_how > 0) & (p > state.w_h)
        if config.assist_max_var is not None:
            assist = assist & (var < config.assist_max_var * config.how.amplitude)
    return PolicyOutput(
        p_help=p,
        help_score=z,
        assist=assist,
        action=mean,
        action_var=var,
        action_noise=noise,
        command=jnp.where(assist, mean, 0.0),
        n_experts_when=n_when,
        n_experts_how=n_how,
        valid=jnp.asarray(True),
    )


class StepOptions(NamedTuple):
    """Performance options of :func:`step`: what it may leave out or skip, never its new state.

    The default computes everything. :func:`ladjax.policy.sweep` is the one user: its
    training replays are scored on When-to-Help alone.

    Attributes:
        how_outputs: static. ``False`` skips the How-to-Help prediction where nothing needs
            it: the output's ``action``, ``action_var`` and ``action_noise`` are NaN,
            ``assist`` is ``False`` and ``command`` the user's, and the regressor routes the
            window only on the steps it learns from (``h = 1``), inside that branch. The new
            state is the same as with ``True``. Routing reads every basis vector of every
            expert, and most demonstrated steps have ``h = 0``.
        route_bound: optional ``(when, how)`` int scalars, each greater than the index of
            every active expert of that mixture (its expert count, as slots fill in order);
            under ``vmap``, unbatched bounds that hold for every configuration (their
            maximum). Routing then reads only the experts within the bound
            (``ladjax.mixture.kernel_rows``); the result is the same.
    """

    how_outputs: bool = True
    route_bound: tuple[Int[Array, ""], Int[Array, ""]] | None = None


def step(
    config: LADConfig,
    state: LADState,
    obs: Observation,
    label: Label | None = None,
    *,
    options: StepOptions | None = None,
    active=None,
) -> tuple[LADState, PolicyOutput]:
    """Push one observation, predict and act; learn from ``label`` when given.

    This is the function :meth:`LADModel.step <ladjax.policy.LADModel>` runs (bound to its
    config and compiled); step through ``model.step``, which also works inside your own
    ``jit``, ``vmap`` and ``lax.scan``.

    Args:
        config: static configuration (bind it with :func:`lad` or ``functools.partial``).
        state: the model state.
        obs: one :class:`~ladjax.data.Observation` (unbatched; ``vmap`` for batches).
        label: optional :class:`~ladjax.data.Label` of this step (``h``: ``()``; ``a``: ``(2,)``).
            ``None`` and a label compile separately (at most two programs per config).
        options: :class:`StepOptions` (performance only; default: compute everything).
        active: optional traced bool; ``False`` returns ``state`` exactly as it came in (a
            padded step of a batch of demonstrations of different lengths). The outputs
            are computed either way. Inside :func:`ladjax._branch.as_selects` the mixtures
            gate their writes instead of branching.

    Returns:
        ``(new_state, output)``; ``output`` comes from the state *before* learning.

    Raises:
        TypeError / ValueError: (at trace time) for a mis-typed or mis-shaped field, naming it.
    """
    how_outputs, route_bound = StepOptions() if options is None else options
    # One check of the observation's fields and one cast, to the state's dtype; the window
    # buffer then takes the row as it is.
    obs = _check_obs(config, obs)
    dtype = state.w_h.dtype
    u = features(obs).astype(dtype)
    # an impossible reading is held like a non-finite one (and counted in n_invalid)
    u = jnp.where(features_in_bounds(config, u), u, jnp.nan)
    window, win = window_advance(state.window, u)
    x = win.window
    active = None if active is None else jnp.asarray(active, bool)

    def gated(b):  # b, and the step is active (the program is unchanged without ``active``)
        return b if active is None else b & active

    when, how = mixtures(config)
    # Routing costs O(K_max x capacity) kernel evaluations per mixture: do it once per step
    # and share it between the prediction and the update (same state, same window).
    bound_when, bound_how = (None, None) if route_bound is None else route_bound
    rows_when = when.kernel_rows(state.when, x, bound=bound_when)
    pw = when.predict(state.when, x, rows=rows_when)
    if how_outputs:
        rows_how = how.kernel_rows(state.how, x, bound=bound_how)
        out = _output(config, state, pw, how.predict(state.how, x, rows=rows_how))
    else:
        out = _output(config, state, pw, None)
    assist = out.assist & win.valid
    user = obs.user.command.astype(dtype)
    command = jnp.where(assist, out.action, user)
    command = jnp.where(jnp.all(jnp.isfinite(command)), command, 0.0)
    out = out._replace(assist=assist, command=command, valid=win.valid)

    when_state, how_state = state.when, state.how
    n_labelled, n_help = state.n_labelled, state.n_help
    if label is not None:
        label = validate_label(label, batch_shape=())
        h_raw = jnp.asarray(label.h)
        # a NaN flag is no label at all (NaN > 0 would read as "no help")
        h_ok = jnp.isfinite(h_raw) if jnp.issubdtype(h_raw.dtype, jnp.floating) else True
        h = h_raw > 0
        a = label.a.astype(dtype)
        a = jnp.where(action_in_bounds(config, a), a, jnp.nan)  # an impossible action: skipped
        a_ok = jnp.all(jnp.isfinite(a))
        # A held (non-finite) input is not learned from: a NaN target makes the experts skip.
        y = jnp.where(win.valid & h_ok, jnp.where(h, 1.0, -1.0), jnp.nan).astype(dtype)
        # Nor is a sample on which a mixture's own prediction came out non-finite. Making the
        # targets depend on the predictions also orders every read of the experts before
        # their in-place update: without it XLA copies both mixtures' bases and covariances
        # (megabytes at Table 1's sizes) on every learning step. Every output read from the
        # experts counts, the regressor's noise included: one left out costs a copy of the
        # whole float32 buffer of the regressor's experts (``ladjax.mixture.Stacked``).
        y = jnp.where(jnp.isfinite(out.help_score), y, jnp.nan)
        when_state, _ = when.update(
            state.when, x, y, step=state.n_labelled, rows=rows_when, learn=active
        )
        learn_how = gated(h & win.valid)

        def how_target(mean, var, noise):
            return jnp.where(jnp.isfinite(var + noise) & jnp.all(jnp.isfinite(mean)), a, jnp.nan)

        if how_outputs:
            a_how = how_target(out.action, out.action_var, out.action_noise)
            how_state, _ = how.update(
                state.how, x, a_how, step=state.n_help, rows=rows_how, learn=learn_how
            )
        else:

            def learn_from_help(how_state, gate):
                rows = how.kernel_rows(how_state, x, bound=bound_how)
                ph = how.predict(how_state, x, rows=rows)
                a_how = how_target(ph.mean, ph.var, ph.noise)
                return how.update(how_state, x, a_how, step=state.n_help, rows=rows, learn=gate)

            how_state, _ = gate_or_keep(learn_how, learn_from_help, state.how)
        # the counters drive the experts' shared schedules: a skipped sample does not count
        n_labelled = n_labelled + gated(win.valid & h_ok).astype(jnp.int32)
        n_help = n_help + (learn_how & a_ok).astype(jnp.int32)

    n_steps = state.n_steps + 1
    if active is not None:  # a few small leaves: selected
        window = jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), window, state.window)
        n_steps = state.n_steps + active.astype(jnp.int32)
    new = LADState(
        window=window,
        when=when_state,
        how=how_state,
        w_h=state.w_h,
        n_steps=n_steps,
        n_labelled=n_labelled,
        n_help=n_help,
        n_invalid=state.n_invalid + gated(~win.valid).astype(jnp.int32),
    )
    return new, out


def log_likelihood(output: PolicyOutput, label: Label) -> Float[Array, ...]:
    """Evaluation log-likelihood of paper eq. 1 for one (or a batch of) step(s), in nats.

    ``[h = 0] log(1 - p) + [h = 1] (log p + log N(a; mu, V + sigma_n^2))`` with the Gaussian
    a product over ``(a_x, a_theta)``; ``p``, ``mu``, ``V`` from ``output`` (prequential).
    """
    h = jnp.asarray(label.h) > 0
    var = (output.action_var + output.action_noise)[..., None]
    resid = label.a - output.action
    log_gauss = jnp.sum(-0.5 * (resid**2 / var + jnp.log(2 * jnp.pi * var)), axis=-1)
    z = output.help_score
    return jnp.where(h, log_ndtr(z) + log_gauss, log_ndtr(-z))


def count_experts(state: LADState) -> tuple[Int[Array, ""], Int[Array, ""]]:
    """``(when, how)``: experts in use in each mixture."""
    return (
        jnp.sum(state.when.active.astype(jnp.int32), axis=-1),
        jnp.sum(state.how.active.astype(jnp.int32), axis=-1),
    )


class LADModel(NamedTuple):
    """A LAD model bound to its static config: pure functions over :class:`LADState`.

    - ``init(params=None) -> LADState``
    - ``step(state, obs, label=None) -> (LADState, PolicyOutput)``, jitted (one program
      without labels, one with); inside your own ``jit``, ``vmap`` or ``lax.scan`` it is
      :func:`step` inlined. This is the one way to step a model; :func:`ladjax.policy.live`
      adapts it to host loops (numpy in, numpy out).
    - ``predict(state, window) -> PolicyOutput`` (jitted)
    - ``params(dtype=None, **overrides) -> LADParams``

    Example::

        model = ladjax.policy.lad()                      # Table 1 defaults
        state = model.init()
        state, out = model.step(state, obs, label)      # learn while demonstrating
        state, out = model.step(state, obs)             # assist: out.command, out.assist
    """

    config: LADConfig
    init: Callable
    step: Callable
    predict: Callable
    params: Callable


class _Pushed(NamedTuple):
    """The fields of :class:`LADState` an assisting (unlabelled) step changes."""

    window: WindowState
    n_steps: Int[Array, ""]
    n_invalid: Int[Array, ""]


def _assist(config: LADConfig, state: LADState, obs: Observation) -> tuple[_Pushed, PolicyOutput]:
    """:func:`step` without a label, returning only the state fields it changes.

    Every other leaf of the new state is the input's own (checked while tracing), so a
    jitted call need not produce, or copy, the experts: a jitted function pays for each
    array it returns (a fixed cost for each of the state's arrays) and, without
    donation, copies every one of them.
    """
    new, out = step(config, state, obs)
    pushed = _Pushed(**{f: getattr(new, f) for f in _Pushed._fields})
    rest = new._replace(**{f: getattr(state, f) for f in _Pushed._fields})
    for a, b in zip(jax.tree_util.tree_leaves(rest), jax.tree_util.tree_leaves(state), strict=True):
        if a is not b:
            raise RuntimeError(
                "internal: an assisting step changed a state field other than "
                f"{_Pushed._fields}; extend ladjax.policy.model._Pushed"
            )
    return pushed, out


def lad(config: LADConfig | None = None, *, donate: bool = False, **changes) -> LADModel:
    """A :class:`LADModel` for ``config`` (default Table 1), with fields changed by
    ``changes`` as in :meth:`LADConfig.replace` (``lad(k_max=10, adapt=False)``).

    ``step`` runs one of two jitted programs. With a label it is :func:`step` itself. Without
    one it writes only the window and two counters and hands the rest of the state back as
    it came in, so assisting never copies or re-creates the experts, donated or not (the
    docs' *Performance* page has the figures). Both give the same state and outputs as :func:`step`.

    Args:
        donate: let the learning ``step`` reuse the input state's buffers for the new state
            (the input state is invalid after the call: always carry on with the returned
            one). Without it every learning call copies the whole state (MBs at
            ``K_max = 50``), which dominates the latency of a live loop; with it a step only
            writes what changed.
    """
    config = LADConfig() if config is None else config
    if not isinstance(config, LADConfig):
        raise TypeError(f"config: expected ladjax.policy.LADConfig, got {type(config).__name__}")
    if changes:
        config = config.replace(**changes)
    jitted = jax.jit(
        functools.partial(step, config),
        donate_argnums=(0,) if donate else (),
        compiler_options=compiler_options(),
    )
    jitted_assist = jax.jit(functools.partial(_assist, config), compiler_options=compiler_options())

    @functools.wraps(step)
    def bound_step(state, obs, label=None):
        if under_trace((state, obs, label)):  # inside the caller's jit/vmap/scan: inline
            return step(config, state, obs, label)
        if label is None:
            pushed, out = jitted_assist(state, obs)
            return state._replace(**pushed._asdict()), out
        return jitted(state, obs, label)

    bound_step.jitted = jitted  # the learning program
    bound_step.jitted_assist = jitted_assist
    bound_step._cache_size = lambda: jitted._cache_size() + jitted_assist._cache_size()
    return LADModel(
        config=config,
        init=functools.partial(init, config),
        step=bound_step,
        predict=jax.jit(functools.partial(predict, config), compiler_options=compiler_options()),
        params=config.params,
    )
