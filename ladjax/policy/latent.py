"""Latent takeovers: estimate ``p(h)`` without the button and train LAD from it (paper §7).

The paper's first open question: the demonstrator's button gives ``h_t`` for free, but a rig
could infer it from what it observes anyway (:mod:`ladjax.sim.observables`): the assistant's
grip against the user's, the assistant's Falcon off its rest position, the coupling force.

**E-step: a two-state hidden Markov model of the observables.** Takeovers last seconds and
start and end rarely, so ``h`` is modelled as a Markov chain, and each step's observable
features (:func:`rig_features`, logarithms of magnitudes, so a Gaussian per state fits them)
as a diagonal Gaussian given ``h``. Its parameters are fitted by EM (Baum-Welch) on the
demonstrations without any label; the state whose mean coupling force is larger is named
"assisting". The posterior ``p(h_t = 1 | all observables)`` (forward-backward, in log space)
is the soft label. The E-step reads the rig alone, never the LAD model's own ``p(h | x)``:
feeding the classifier's predictions back into its labels would let it confirm itself
(self-training), and the held-out comparison with the button would no longer be honest.

**M-step: the paper's online updates, weighted by the posterior.** The LAD learners are
online and their likelihoods fixed (probit, Gaussian). Weighting a sample by ``w`` in
expectation is exactly what training on labels *drawn* from the posterior does, so the M-step
replays each demonstration with one joint draw ``h_{1:T} ~ p(h_{1:T} | observables)``
(forward filtering, backward sampling: contiguous takeovers, as the button gives): the
classifier sees each step as "help" with probability ``p(h_t)``, and How-to-Help learns a step
with probability ``p(h_t)``, on the assistant's grip command (an observable) as its target
(stochastic EM). :func:`map_labels` is the hard alternative (``p > 1/2``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import logsumexp
from jaxtyping import Array, Bool, Float

from ladjax.data.types import Label

FEATURE_NAMES = ("gap_linear", "gap_angular", "coupling_force", "displacement")
"""The columns of :func:`rig_features`."""

_FLOOR = 1e-3


def rig_features(obs) -> Float[Array, "... T 4"]:
    """Log-magnitude features of :class:`~ladjax.sim.observables.RigObservables`.

    ``log(1e-3 + x)`` of: ``|a_x - u_x| / 0.7 m/s``, ``|a_theta - u_theta| / 0.5 rad/s`` (the
    assistant's grip command against the user's, as a fraction of full speed), the coupling
    force [N] and the assistant's displacement from its centre as a fraction of the 0.05 m
    travel. The floor keeps an exact zero finite and sets the resolution below which
    differences do not count.
    """
    gap = jnp.abs(obs.assistant_command - obs.user_command) / jnp.asarray([0.7, 0.5])
    cols = [gap[..., 0], gap[..., 1], obs.coupling_force, obs.displacement / 0.05]
    return jnp.log(_FLOOR + jnp.stack(cols, axis=-1))


class HMMParams(NamedTuple):
    """A two-state HMM with diagonal Gaussian emissions (state 1: assisting).

    Attributes:
        log_init: ``(2,)`` log initial state probabilities.
        log_trans: ``(2, 2)`` log transition matrix, rows the state at ``t``.
        mean: ``(2, D)`` emission means.
        var: ``(2, D)`` emission variances.
    """

    log_init: Float[Array, " 2"]
    log_trans: Float[Array, "2 2"]
    mean: Float[Array, "2 D"]
    var: Float[Array, "2 D"]


def _log_emission(params: HMMParams, z, mask):
    """``(..., T, 2)`` log densities of each step under each state (0 on masked steps)."""
    d = z[..., None, :] - params.mean
    le = -0.5 * jnp.sum(d * d / params.var + jnp.log(2 * math.pi * params.var), axis=-1)
    return jnp.where(mask[..., None], le, 0.0)


def _forward_backward(params: HMMParams, le, mask):
    """Log forward, backward and evidence of one sequence ``le: (T, 2)``.

    Masked (padded) steps carry the state on unchanged, so padding after the end adds
    nothing to the evidence or the posteriors.
    """
    eye = jnp.log(jnp.eye(2, dtype=le.dtype) + 1e-300)

    def fwd(a_prev, x):
        le_t, m_t = x
        trans = jnp.where(m_t, params.log_trans, eye)
        a = le_t + logsumexp(a_prev[:, None] + trans, axis=0)
        return a, a

    a0 = params.log_init + le[0]
    _, a_rest = jax.lax.scan(fwd, a0, (le[1:], mask[1:]))
    alpha = jnp.concatenate([a0[None], a_rest])

    def bwd(b_next, x):
        le_next, m_next = x
        trans = jnp.where(m_next, params.log_trans, eye)
        b = logsumexp(trans + (le_next + b_next)[None, :], axis=1)
        return b, b

    b_last = jnp.zeros((2,), le.dtype)
    _, b_rest = jax.lax.scan(bwd, b_last, (le[1:], mask[1:]), reverse=True)
    beta = jnp.concatenate([b_rest, b_last[None]])
    log_z = logsumexp(alpha[-1])
    return alpha, beta, log_z


def _expectations(params: HMMParams, z, mask):
    """Per-sequence posteriors ``gamma (T, 2)``, transition sums ``(2, 2)``, evidence."""
    le = _log_emission(params, z, mask)
    alpha, beta, log_z = _forward_backward(params, le, mask)
    gamma = jnp.exp(alpha + beta - log_z)
    xi = alpha[:-1, :, None] + params.log_trans[None] + (le[1:] + beta[1:])[:, None, :] - log_z
    both = (mask[:-1] & mask[1:])[:, None, None]
    xi_sum = jnp.sum(jnp.where(both, jnp.exp(xi), 0.0), axis=0)
    return gamma, xi_sum, log_z


@jax.jit
def posterior(params: HMMParams, z: Float[Array, "N T D"], mask: Bool[Array, "N T"]):
    """``(p(h_t = 1 | z_{1:T}) (N, T), log evidence (N,))`` by forward-backward."""
    gamma, _, log_z = jax.vmap(lambda a, m: _expectations(params, a, m))(z, mask)
    return gamma[..., 1], log_z


def _m_step(gamma, xi_sum, z, mask, min_var):
    w = gamma * mask[..., None]  # (N, T, 2)
    n_k = jnp.sum(w, axis=(0, 1))  # (2,)
    init = jnp.sum(gamma[:, 0], axis=0) + 1e-6
    trans = jnp.sum(xi_sum, axis=0) + 1e-6  # a tiny pseudo-count keeps every entry > 0
    mean = jnp.einsum("ntk,ntd->kd", w, z) / n_k[:, None]
    d = z[..., None, :] - mean  # (N, T, 2, D)
    var = jnp.einsum("ntk,ntkd->kd", w, d * d) / n_k[:, None]
    return HMMParams(
        log_init=jnp.log(init / init.sum()),
        log_trans=jnp.log(trans / trans.sum(axis=1, keepdims=True)),
        mean=mean,
        var=jnp.maximum(var, min_var),
    )


def initial_params(z, mask, column: int = 2, quantile: float = 0.9) -> HMMParams:
    """A start for EM: steps above the ``quantile`` of feature ``column`` (the coupling
    force) form the "assisting" state, the rest the other; sticky transitions."""
    zc = z[..., column]
    thr = jnp.nanquantile(jnp.where(mask, zc, jnp.nan), quantile)
    hi = (zc > thr) & mask
    gamma = jnp.stack([(~hi) & mask, hi], axis=-1).astype(z.dtype)
    n = jnp.maximum(jnp.sum(gamma, axis=(0, 1)), 1.0)
    mean = jnp.einsum("ntk,ntd->kd", gamma, z) / n[:, None]
    d = z[..., None, :] - mean
    var = jnp.einsum("ntk,ntkd->kd", gamma, d * d) / n[:, None]
    p = jnp.asarray([[0.95, 0.05], [0.1, 0.9]], z.dtype)
    return HMMParams(
        jnp.log(jnp.asarray([0.9, 0.1], z.dtype)), jnp.log(p), mean, jnp.maximum(var, 1e-2)
    )


class HMMFit(NamedTuple):
    """What :func:`fit_hmm` returns.

    Attributes:
        params: the fitted :class:`HMMParams` (state 1: the larger mean coupling force).
        log_evidence: ``(n_iter,)`` total log evidence before each EM step (non-decreasing).
    """

    params: HMMParams
    log_evidence: Float[Array, " I"]


def fit_hmm(
    z: Float[Array, "N T D"],
    mask: Bool[Array, "N T"],
    n_iter: int = 50,
    min_var: float = 1e-3,
    init: HMMParams | None = None,
    assist_column: int = 2,
) -> HMMFit:
    """Fit the two-state HMM by EM (Baum-Welch) without labels.

    Args:
        z: ``(N, T, D)`` features of ``N`` sequences (e.g. :func:`rig_features`).
        mask: ``(N, T)`` real steps (padding only at the end of a sequence).
        n_iter: EM iterations (static; one compiled loop).
        min_var: variance floor of the emissions (features' units squared).
        init: starting parameters (default :func:`initial_params`).
        assist_column: the feature whose larger state mean names state 1 "assisting".
    """
    z = jnp.asarray(z)
    mask = jnp.asarray(mask, bool)
    if z.ndim != 3 or mask.shape != z.shape[:2]:
        raise ValueError(f"z, mask: expected (N, T, D) and (N, T), got {z.shape}, {mask.shape}")
    return _fit(
        z,
        mask,
        init if init is not None else initial_params(z, mask),
        n_iter,
        min_var,
        assist_column,
    )


@functools.partial(jax.jit, static_argnames=("n_iter", "assist_column"))
def _fit(z, mask, params, n_iter, min_var, assist_column):
    def body(params, _):
        gamma, xi_sum, log_z = jax.vmap(lambda a, m: _expectations(params, a, m))(z, mask)
        return _m_step(gamma, xi_sum, z, mask, min_var), jnp.sum(log_z)

    params, ev = jax.lax.scan(body, params, None, length=n_iter)
    swap = params.mean[1, assist_column] < params.mean[0, assist_column]
    order = jnp.where(swap, jnp.array([1, 0]), jnp.array([0, 1]))
    params = HMMParams(
        log_init=params.log_init[order],
        log_trans=params.log_trans[order][:, order],
        mean=params.mean[order],
        var=params.var[order],
    )
    return HMMFit(params, ev)


@jax.jit
def sample_paths(key, params: HMMParams, z, mask) -> Bool[Array, "N T"]:
    """One joint draw ``h_{1:T} ~ p(h_{1:T} | z_{1:T})`` per sequence (forward filtering,
    backward sampling); ``False`` on masked steps."""

    def one(k, zz, m):
        le = _log_emission(params, zz, m)
        alpha, _, _ = _forward_backward(params, le, m)
        eye = jnp.log(jnp.eye(2, dtype=le.dtype) + 1e-300)
        keys = jax.random.split(k, zz.shape[0])
        h_last = jax.random.categorical(keys[-1], alpha[-1])

        def back(h_next, x):
            a_t, m_next, kt = x
            trans = jnp.where(m_next, params.log_trans, eye)
            h = jax.random.categorical(kt, a_t + trans[:, h_next])
            return h, h

        _, hs = jax.lax.scan(back, h_last, (alpha[:-1], m[1:], keys[:-1]), reverse=True)
        return jnp.concatenate([hs, h_last[None]]).astype(bool) & m

    keys = jax.random.split(key, z.shape[0])
    return jax.vmap(one)(keys, jnp.asarray(z), jnp.asarray(mask, bool))


def latent_labels(h: Bool[Array, "... T"], assistant_command: Float[Array, "... T 2"]) -> Label:
    """Labels for the M-step: takeover ``h`` (imputed) and the assistant's grip command as
    How-to-Help's target where ``h`` (zeros elsewhere, as the simulator records)."""
    h = jnp.asarray(h, bool)
    a = jnp.where(h[..., None], jnp.asarray(assistant_command, jnp.float32), 0.0)
    return Label(h=h, a=a)


def map_labels(p_help: Float[Array, "... T"], mask: Bool[Array, "... T"]) -> Bool[Array, "... T"]:
    """The hard E-step: ``p(h_t = 1 | z) > 1/2`` on real steps."""
    return (jnp.asarray(p_help) > 0.5) & jnp.asarray(mask, bool)
