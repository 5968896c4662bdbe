"""Online mixture of sparse-GP experts routed by online kernel k-means (paper §4.2).

The experts are **one stacked pytree** with a leading ``K_max`` axis (the expert's ``init``
``vmap``ped over ``K_max``), on a CPU stored one buffer per dtype
(:class:`~ladjax.mixture.Stacked`, which reads like the pytree: ``state.experts.gp.basis`` is
``(K, M, tau, d)``; :attr:`Layout.pack_experts`), an ``active`` mask and per-expert
``usage`` counts. No Python loop
runs over experts and no shape depends on data: routing is a masked argmin over ``K_max``
distances, and an update gathers one expert, updates it and scatters it back.

**Distance** (paper eq. 7) of a window ``x`` to expert ``k`` with BVs ``b_1..b_m``, computed with
the expert's own *unit-variance* kernel ``kappa = k / sigma_f^2``::

    d_k = 1 - (2 / m_k) sum_j kappa(b_j, x) + S_k / m_k^2,    S_k = sum_ij kappa(b_i, b_j).

``d_k`` is the squared feature-space distance of ``x`` to the mean of the expert's BVs
(dimensionless; in ``[0, 2]`` for a non-negative kernel such as ReARD). ``S_k`` is kept in the state
and updated in ``O(|B_k|)`` per step from the expert's ``UpdateInfo`` (``full``: the sample
entered the first free slot; ``deleted``: a slot was freed, possibly the one just filled), with
kernel values already at hand: the routing row of ``x`` and the deleted BV's row of the
expert's ``K_B``. It is recomputed in ``O(|B_k|^2)`` after an OIESGP rebuild (which changes the
kernel's hyper-parameters), through the same slot-last kernel rows as routing.

**Routing**: if ``exp(-d_k) < w_gen`` for every active expert and fewer than ``K_max`` exist,
a new expert is spawned and seeded with the sample (its first update, from the initial
hyper-parameters); otherwise only the nearest expert is updated. ``w_gen`` is traced (it lives
in the state), so sweeping it does not recompile.

**Prediction**: winner-takes-all by the same distance (paper eq. 8), or, with
``combine="precision"``, the precision-weighted combination of all active experts. With no
expert yet, the prediction is the prior of an untouched expert.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ladjax._branch import gate_or_keep
from ladjax._compat import is_tracer
from ladjax._jit import LazyJit, fixed_scalar
from ladjax.mixture.layout import Layout
from ladjax.mixture.stacked import Stacked
from ladjax.sogp.config import SOGPConfig
from ladjax.sogp.learner import SparseOnlineGP
from ladjax.sogp.oiesgp import OIESGP
from ladjax.sogp.state import Prediction, SOGPState, UpdateInfo
from ladjax.sogp.update import check_target, check_window, validate_sample, validate_window

Combine = Literal["wta", "precision"]
SpawnTest = Literal["eq7", "spread"]


# ---------------------------------------------------------------------------------------------
# Expert adapter: one interface over SparseOnlineGP and OIESGP.
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Expert:
    """Static view of an expert learner: its GP config and how to reach the GP state/info."""

    learner: Any  # SparseOnlineGP | OIESGP (both hashable)
    kind: Literal["sogp", "oiesgp"]

    @property
    def config(self) -> SOGPConfig:
        return self.learner.config

    def init(self, params):
        return self.learner.init(params)

    def update(self, state, x, y, step):
        if self.kind == "oiesgp":
            return self.learner.update(state, x, y, step=step)
        refactor_now = None
        if step is not None and self.config.refactor_every > 0:
            refactor_now = (jnp.asarray(step) + 1) % self.config.refactor_every == 0
        return self.learner.update(state, x, y, refactor_now=refactor_now)

    def predict(self, state, x, k=None) -> Prediction:
        return self.learner.predict(state, x, k=k)

    def gp(self, state) -> SOGPState:
        return state.gp if self.kind == "oiesgp" else state

    def gp_info(self, info) -> UpdateInfo:
        return info.gp if self.kind == "oiesgp" else info

    def rebuilt(self, info) -> Bool[Array, ""] | None:
        return info.stepped if self.kind == "oiesgp" else None

    def rebuild_due(self, step) -> Bool[Array, ""] | None:
        """Whether the shared schedule lets a rebuild happen after sample ``step`` (``None``
        without a shared step or a rebuilding expert): the predicate the OIESGP branches on."""
        if self.kind != "oiesgp" or step is None:
            return None
        return self.learner.rebuild_due(step)


def _adapt(learner) -> _Expert:
    if isinstance(learner, OIESGP):
        return _Expert(learner, "oiesgp")
    if isinstance(learner, SparseOnlineGP):
        return _Expert(learner, "sogp")
    raise TypeError(
        f"expert: expected a SparseOnlineGP (ladjax.sogp.regressor/classifier) or an OIESGP "
        f"(ladjax.sogp.oiesgp_regressor/classifier), got {type(learner).__name__}"
    )


# ---------------------------------------------------------------------------------------------
# State, info, config.
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class MixtureConfig:
    """Static configuration of the mixture (hashable).

    Attributes:
        k_max: maximum number of experts ``K_max`` (the leading axis of the stacked experts).
        combine: ``"wta"`` winner-takes-all prediction (paper eq. 8) or ``"precision"``
            (precision-weighted combination of the active experts' latent posteriors).
        spawn_test: what the expert-creation test compares with ``-log w_gen``: ``"eq7"``
            (default, the paper) the eq. 7 distance ``d_k``; ``"spread"`` its excess over
            the expert's own spread ``1 - S_k / m_k^2`` (opt-in; routing to the nearest
            expert is eq. 7's either way).
        layout: how the state is stored (:class:`Layout`; speed only), always resolved: a
            ``None`` in the given layout is replaced by the default backend's choice when
            the config is made (default: :class:`Layout` ``()``, both fields the backend's).
    """

    k_max: int
    combine: Combine = "wta"
    spawn_test: SpawnTest = "eq7"
    layout: Layout = dataclasses.field(default_factory=Layout)

    def __post_init__(self):
        k = self.k_max
        if not isinstance(k, int | np.integer) or isinstance(k, bool) or k < 1:
            raise ValueError(f"k_max: expected a positive int (number of experts), got {k!r}")
        if self.combine not in ("wta", "precision"):
            raise ValueError(f"combine: expected 'wta' or 'precision', got {self.combine!r}")
        if self.spawn_test not in ("eq7", "spread"):
            raise ValueError(f"spawn_test: expected 'eq7' or 'spread', got {self.spawn_test!r}")
        if not isinstance(self.layout, Layout):
            raise TypeError(
                f"layout: expected a ladjax.mixture.Layout, got {type(self.layout).__name__}"
            )
        object.__setattr__(self, "layout", self.layout.resolved())  # frozen: set once, here


class MixtureState(NamedTuple):
    """Fixed-shape mixture state (``K = K_max``).

    Attributes:
        experts: the expert states stacked on a leading ``K`` axis (``SOGPState`` or
            ``OIESGPState``): a plain stacked pytree, or with
            :attr:`Layout.pack_experts` a :class:`~ladjax.mixture.Stacked` (one buffer
            per dtype; attribute access reads like the stacked pytree). Inactive slots hold
            untouched initial states.
        active: ``(K,)`` bool, experts in use (slots fill in order and are never freed).
        usage: ``(K,)`` int32, samples routed to each expert (the seed included).
        bv_sum: ``(K,)`` ``S_k = sum_ij kappa(b_i, b_j)`` over each expert's active BVs with
            the unit-variance kernel (dimensionless; 0 on inactive experts).
        route_basis: ``(K, tau, d, M)`` every expert's BV windows with the slot axis last
            (``M = capacity + 1``): derived data, a copy of the experts' ``basis`` that
            :func:`update` keeps in step. Routing reduces each kernel row over the ``d``
            features; with the slots minor that reduction vectorises (faster on a CPU at
            the paper's sizes). Empty, ``(K, tau, d, 0)``, without a copy
            (:attr:`Layout.route_copy`): routing then reads the experts' bases. After
            editing ``experts`` by hand, call ``OnlineMixture.sync_routing``.
        w_gen: ``()`` traced expert-creation threshold in ``(0, 1]``.
        n_seen: ``()`` int32, samples offered to the mixture.
    """

    experts: Any
    active: Bool[Array, " K"]
    usage: Int[Array, " K"]
    bv_sum: Float[Array, " K"]
    route_basis: Float[Array, "K tau d M"]
    w_gen: Float[Array, ""]
    n_seen: Int[Array, ""]


class MixtureInfo(NamedTuple):
    """Per-step diagnostics (returned beside the state).

    Attributes:
        expert: ``()`` int32, the expert that was updated (-1: none, a non-finite sample
            arrived before any expert existed).
        spawned: ``()`` bool, that expert was created by this sample.
        distances: ``(K,)`` eq. 7 distances before the update (``inf`` for inactive experts).
        n_experts: ``()`` int32, active experts after the update.
        expert_info: the updated expert's own info (``UpdateInfo`` or ``OIESGPInfo``).
    """

    expert: Int[Array, ""]
    spawned: Bool[Array, ""]
    distances: Float[Array, " K"]
    n_experts: Int[Array, ""]
    expert_info: Any


# ---------------------------------------------------------------------------------------------
# Kernel sums.
# ---------------------------------------------------------------------------------------------
def _slot_last(basis: Float[Array, "... M tau d"]) -> Float[Array, "... tau d M"]:
    return jnp.moveaxis(basis, -3, -1)


def bv_sum(config: SOGPConfig, gp: SOGPState) -> Float[Array, ""]:
    """``S = sum_ij kappa(b_i, b_j)`` over the active BVs, recomputed in ``O(M^2)``.

    Evaluates the kernel on the stored windows (not ``gp.gram``), so it is an independent
    check of the incremental bookkeeping; it goes through the slot-last Gram matrix, which
    vectorises over the slots (faster on a CPU at the paper's sizes).
    """
    kp = gp.params.kernel
    rows = config.slot_gram_fn(kp, _slot_last(gp.basis))
    mask = gp.active[:, None] & gp.active[None, :]
    return jnp.sum(jnp.where(mask, rows, 0.0)) / config.amplitude_fn(kp)


def _bv_sum_step(
    config: SOGPConfig,
    s: Float[Array, ""],
    gp_old: SOGPState,
    gp_new: SOGPState,
    k_x: Float[Array, " M"],
    ginfo: UpdateInfo,
) -> Float[Array, ""]:
    """``S`` after one GP update, in ``O(M)``, from kernel values the update already holds.

    Args:
        config: the experts' static config (its kernel).
        s: ``S`` before the update.
        gp_old: the GP state before the update (its kernel parameters were used).
        gp_new: the GP state after the update, before any rebuild (a rebuild recomputes
            ``S`` anyway): its ``gram`` is ``K_B`` of the enlarged set, and a freed slot keeps
            its row (``ladjax.sogp.update`` leaves freed rows stale).
        k_x: ``(M,)`` ``kappa(b_j, x)`` over ``gp_old``'s active slots (0 elsewhere).
        ginfo: the update's info: ``full`` put ``x`` into slot ``argmin(gp_old.active)``;
            ``deleted >= 0`` then freed a slot of the enlarged set (maybe the new one).
    """
    full = ginfo.full
    free = jnp.argmin(gp_old.active)
    s = s + jnp.where(full, 2.0 * jnp.sum(k_x) + 1.0, 0.0)
    act = gp_old.active.at[free].set(gp_old.active[free] | full)
    d = ginfo.deleted
    i = jnp.maximum(d, 0)
    # K_B's row i holds k(b_i, b_j) under gp_old's parameters for every slot j of the
    # enlarged set: the kernel row of the deleted BV need not be evaluated again.
    row = gp_new.gram[i] / config.amplitude_fn(gp_old.params.kernel)
    others = act & (jnp.arange(act.shape[0]) != i)
    removed = 2.0 * jnp.sum(jnp.where(others, row, 0.0)) + 1.0
    return s - jnp.where(d >= 0, removed, 0.0)


# ---------------------------------------------------------------------------------------------
# The learner.
# ---------------------------------------------------------------------------------------------
def _view(experts):
    """The experts as a pytree with ``K`` leading each leaf (a :class:`Stacked`'s view)."""
    return experts.tree if isinstance(experts, Stacked) else experts


def _take(tree, k):
    if isinstance(tree, Stacked):
        return tree.take(k)
    return jax.tree_util.tree_map(lambda a: a[k], tree)


def _put(tree, k, sub, do):
    if isinstance(tree, Stacked):
        return tree.put(k, sub, do)
    return jax.tree_util.tree_map(lambda a, b: a.at[k].set(jnp.where(do, b, a[k])), tree, sub)


def _has_copy(state: MixtureState) -> bool:
    return state.route_basis.shape[-1] > 0  # static: the state's shape records the choice


def _route_copy(expert: _Expert, experts, keep: bool):
    basis = expert.gp(experts).basis  # (..., M, tau, d)
    if keep:
        return _slot_last(basis)
    return jnp.zeros((*basis.shape[:-3], *basis.shape[-2:], 0), basis.dtype)


def _stored(config: MixtureConfig, experts, lead: int):
    """``experts`` (a plain stacked pytree or a :class:`Stacked`) in the config's storage."""
    if config.layout.pack_experts:
        return experts if isinstance(experts, Stacked) else Stacked.pack(experts, lead=lead)
    return _view(experts)


def sync_routing(config: MixtureConfig, expert: _Expert, state: MixtureState) -> MixtureState:
    """``state`` after a hand edit of its experts: ``route_basis`` re-derived from the experts'
    bases (a state without a routing copy keeps its empty one), and the experts, given as a
    plain stacked pytree (leaves ``(..., K, ...)``) or a :class:`Stacked`, stored as
    ``config.layout.pack_experts`` says."""
    experts = _stored(config, state.experts, state.active.ndim)
    return state._replace(
        experts=experts, route_basis=_route_copy(expert, _view(experts), _has_copy(state))
    )


def init(
    config: MixtureConfig, expert: _Expert, params, w_gen: float | Array = 0.4
) -> MixtureState:
    """An empty mixture: ``K_max`` untouched experts with hyper-parameters ``params``.

    Args:
        config: static mixture configuration.
        expert: the adapted expert learner.
        params: the expert's ``SOGPParams`` (every spawned expert starts from them).
        w_gen: expert-creation threshold in ``(0, 1]`` (Table 1: 0.4 When, 0.3 How).
    """
    if not is_tracer(w_gen):
        w = np.asarray(w_gen, dtype=float)
        if w.shape != () or not np.isfinite(w) or not 0.0 < w <= 1.0:
            raise ValueError(
                f"w_gen: expected a scalar in (0, 1] (exp(-d) threshold), got {w_gen!r}"
            )
    one = expert.init(params)
    experts = _stored(config, jax.vmap(lambda _: one)(jnp.arange(config.k_max)), 1)
    dtype = expert.gp(one).mean.dtype
    k = config.k_max
    return MixtureState(
        experts=experts,
        active=jnp.zeros((k,), bool),
        usage=jnp.zeros((k,), jnp.int32),
        bv_sum=jnp.zeros((k,), dtype),
        route_basis=_route_copy(expert, _view(experts), config.layout.route_copy),
        w_gen=jnp.asarray(w_gen, dtype),
        n_seen=jnp.zeros((), jnp.int32),
    )


def route_prefixes(k_max: int) -> tuple[int, ...]:
    """The expert counts a bounded routing computes rows for (see :func:`kernel_rows`):
    ``ceil(K/4)``, ``ceil(K/2)`` and ``K``, without repeats."""
    return tuple(sorted({-(-k_max // 4), -(-k_max // 2), k_max}))


def _kernel_rows(expert: _Expert, state: MixtureState, x, bound=None) -> Float[Array, "K M"]:
    """``kappa_k(b_j, x)`` for every expert ``k`` and slot ``j`` (0 on inactive slots)."""
    cfg = expert.config
    gp = expert.gp(_view(state.experts))

    def feature_minor_rows(kp, basis, x):  # basis (M, tau, d), the experts' own layout
        return cfg.kernel_fn(kp, basis, x[None])

    if _has_copy(state):
        rows_fn, bases = cfg.slot_rows_fn, state.route_basis
    else:
        rows_fn, bases = feature_minor_rows, gp.basis

    def one(kp, basis, act):
        return jnp.where(act, rows_fn(kp, basis, x) / cfg.amplitude_fn(kp), 0.0)

    lead = (gp.params.kernel, bases, gp.active)
    if bound is None:
        return jax.vmap(one)(*lead)
    k_max = state.active.shape[-1]
    sizes = route_prefixes(k_max)

    def prefix(n):
        def rows():
            r = jax.vmap(one)(*jax.tree_util.tree_map(lambda a: a[:n], lead))
            return jnp.pad(r, ((0, k_max - n), (0, 0)))

        return rows

    # Slots fill in order and are never freed, so the active experts are a prefix: routing
    # reads the bases of the smallest prefix that holds them. A switch on a shared (not
    # vmapped) bound is a real branch; the experts beyond it are never read.
    index = jnp.searchsorted(jnp.asarray(sizes[:-1]), jnp.asarray(bound), side="left")
    return jax.lax.switch(index, [prefix(n) for n in sizes])


def _distances(expert: _Expert, state: MixtureState, k_x) -> Float[Array, " K"]:
    gp = expert.gp(_view(state.experts))
    m = jnp.maximum(gp.size, 1).astype(k_x.dtype)
    d = 1.0 - 2.0 * jnp.sum(k_x, axis=1) / m + state.bv_sum / (m * m)
    return jnp.where(state.active & (gp.size > 0), d, jnp.inf)


def _novelty(config: MixtureConfig, expert: _Expert, state: MixtureState, d):
    """The distance the spawn test compares with ``-log w_gen``: eq. 7's ``d_k`` itself, or
    with ``spawn_test="spread"`` its excess over the expert's own spread
    ``r_k = 1 - S_k / m_k^2`` (the mean squared feature-space distance of its BVs to their
    centroid), ``d_k - r_k = 2 (S_k / m_k^2 - mean_j kappa(b_j, x))``: a window is novel to
    an expert when it is less like the expert's BVs than they are like each other, by the
    margin ``-log w_gen / 2``. One BV has no spread, so the first spawns are eq. 7's."""
    if config.spawn_test == "eq7":
        return d
    gp = expert.gp(_view(state.experts))
    m = jnp.maximum(gp.size, 1).astype(d.dtype)
    return d - (1.0 - state.bv_sum / (m * m))


def route(
    config: MixtureConfig, expert: _Expert, state: MixtureState, x
) -> tuple[Int[Array, ""], Float[Array, " K"]]:
    """The nearest active expert of window ``x`` and all ``(K,)`` distances (eq. 7).

    With no active expert the index is 0 and every distance is ``inf``.
    """
    _, d = kernel_rows(config, expert, state, x)
    return jnp.argmin(d).astype(jnp.int32), d


def kernel_rows(
    config: MixtureConfig, expert: _Expert, state: MixtureState, x, *, bound=None
) -> tuple[Float[Array, "K M"], Float[Array, " K"]]:
    """``(k_x, d)``: unit-variance kernel rows ``kappa_k(b_j, x)`` (0 on inactive slots) and
    the eq. 7 distances, for window ``x``. The ``O(K_max x capacity)`` part of routing;
    :func:`predict` and :func:`update` accept it as ``rows=`` so that predicting and then
    learning at the same window on the same state computes it once. A non-finite window
    reads as zeros (its update is skipped anyway).

    ``bound``: optional int scalar greater than the index of every active expert (the
    number of active experts, since slots fill in order; for a ``vmap`` over states, an
    *unbatched* bound that holds for every state, such as their maximum).
    Routing then reads only the bases of the first of :func:`route_prefixes` experts that
    covers it, in a real branch; the result is the same. Without it every expert's bases
    are read."""
    x = check_window(expert.config, x, state.bv_sum.dtype)
    x = jnp.where(jnp.all(jnp.isfinite(x)), x, 0.0)
    k_x = _kernel_rows(expert, state, x, bound)
    return k_x, _distances(expert, state, k_x)


def update(
    config: MixtureConfig,
    expert: _Expert,
    state: MixtureState,
    x,
    y,
    *,
    step=None,
    rows=None,
    learn=None,
) -> tuple[MixtureState, MixtureInfo]:
    """Route one sample and update one expert (or spawn one seeded with it).

    Args:
        state: current mixture state.
        x: ``(tau, dim)`` window.
        y: the expert's target (regressor ``(p,)``/scalar; classifier label, ``> 0`` positive).
        step: optional *unbatched* int scalar shared by all configurations (see
            :meth:`ladjax.sogp.OIESGP.update`); passed to the updated expert.
        rows: optional ``kernel_rows(state, x)`` computed beforehand (same state, same ``x``).
        learn: optional traced bool; ``False`` leaves the state as it is and skips the
            whole update (routing bookkeeping, the expert's update and its write-back) in a
            real branch that keeps the state in place (:func:`ladjax._branch.gate_or_keep`).
    """
    cfg = expert.config
    dtype = state.bv_sum.dtype
    x = check_window(cfg, x, dtype)
    y_n = check_target(cfg, y, dtype)
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y_n))
    x_safe = jnp.where(ok, x, 0.0)

    k_x, d = kernel_rows(config, expert, state, x_safe) if rows is None else rows
    n_active = jnp.sum(state.active.astype(jnp.int32))
    if learn is not None:
        learn = jnp.asarray(learn, bool)
        # Traced as selects, a skipped update is gated where it writes (the committed
        # expert's row and a few small leaves), not selected over every expert's buffers.
        new_state, info = gate_or_keep(
            learn,
            lambda s, gate: _route_and_update(
                config, expert, s, x, y, step, k_x, d, ok, n_active, gate
            ),
            state,
        )
        # where skipped, the info of zeros reads as "no expert updated"
        return new_state, info._replace(
            expert=jnp.where(learn, info.expert, -1),
            distances=d,
            n_experts=jnp.where(learn, info.n_experts, n_active),
        )
    return _route_and_update(config, expert, state, x, y, step, k_x, d, ok, n_active, None)


def _route_and_update(config, expert, state, x, y, step, k_x, d, ok, n_active, gate):
    """The body of :func:`update` after routing; ``gate`` (a traced bool or ``None``) makes
    every write conditional on it, so that ``gate = False`` returns ``state`` exactly."""
    cfg = expert.config
    close = jnp.any(state.active & (jnp.exp(-_novelty(config, expert, state, d)) >= state.w_gen))
    spawn = ok & (n_active < config.k_max) & ~close
    k = jnp.where(spawn, jnp.argmin(state.active), jnp.argmin(d)).astype(jnp.int32)
    commit = spawn | (n_active > 0)
    if gate is not None:
        commit = commit & gate

    old = _take(state.experts, k)
    new, einfo = expert.update(old, x, y, step)
    ginfo = expert.gp_info(einfo)
    s = _bv_sum_step(cfg, state.bv_sum[k], expert.gp(old), expert.gp(new), k_x[k], ginfo)
    rebuilt = expert.rebuilt(einfo)
    if rebuilt is not None:
        # Branch on the shared schedule where there is one: under ``vmap`` over
        # configurations ``rebuilt`` is batched, and a cond on it would become a select that
        # recomputes the O(capacity^2) sum on every step of every configuration.
        due = expert.rebuild_due(step)
        s = jax.lax.cond(
            rebuilt if due is None else due,
            lambda: jnp.where(rebuilt, bv_sum(cfg, expert.gp(new)), s),
            lambda: s,
        )

    # A non-finite basis-vector sum would poison routing: keep the old expert instead. (The
    # dependency on ``s`` also lets XLA update the experts in place: every read of the old
    # expert is then ordered before the write, so no copy of the mixture is needed.)
    commit = commit & jnp.isfinite(s)
    # Nor is an expert committed whose own posterior came out non-finite: the sample is
    # skipped, which ``n_seen`` minus the experts' summed ``usage`` counts. (OIESGP's
    # hyper-parameters are bounded by SNGD's box; testing them here too made XLA copy the
    # whole packed expert buffer every step.)
    gp_new = expert.gp(new)
    for leaf in (gp_new.mean, gp_new.cov):
        commit = commit & jnp.all(jnp.isfinite(leaf))
    experts = _put(state.experts, k, new, commit)
    route_basis = state.route_basis
    if _has_copy(state):
        route_basis = _put(route_basis, k, _slot_last(expert.gp(new).basis), commit)
    new_state = MixtureState(
        experts=experts,
        active=state.active.at[k].set(state.active[k] | (commit & spawn)),
        usage=state.usage.at[k].add(commit.astype(jnp.int32)),
        bv_sum=state.bv_sum.at[k].set(jnp.where(commit, s, state.bv_sum[k])),
        route_basis=route_basis,
        w_gen=state.w_gen,
        n_seen=state.n_seen + (1 if gate is None else gate.astype(state.n_seen.dtype)),
    )
    info = MixtureInfo(
        expert=jnp.where(commit, k, -1).astype(jnp.int32),
        spawned=commit & spawn,
        distances=d,
        n_experts=n_active + (commit & spawn).astype(jnp.int32),
        expert_info=einfo,
    )
    return new_state, info


def predict(
    config: MixtureConfig, expert: _Expert, state: MixtureState, x, *, rows=None
) -> Prediction:
    """Latent posterior at window ``x``.

    ``"wta"``: the nearest expert's prediction (eq. 8). ``"precision"``: over the active
    experts, ``var = 1 / sum_k 1/var_k``, ``mean = var sum_k mean_k / var_k`` and ``noise`` the
    same precision-weighted average of the experts' ``sigma_n^2``. With no active expert both
    give the prior of an untouched expert. ``rows``: optional precomputed
    ``kernel_rows(state, x)``.
    """
    k_x, d = kernel_rows(config, expert, state, x) if rows is None else rows
    k = jnp.argmin(d).astype(jnp.int32)
    if config.combine == "wta":
        # The nearest expert's kernel vector is its routing row (unit variance, rescaled):
        # not evaluated again. A non-finite window predicts NaN, as the expert itself would.
        chosen = _take(state.experts, k)
        k_vec = k_x[k] * expert.config.amplitude_fn(expert.gp(chosen).params.kernel)
        finite = jnp.all(jnp.isfinite(check_window(expert.config, x, state.bv_sum.dtype)))
        return expert.predict(chosen, x, k=jnp.where(finite, k_vec, jnp.nan))
    preds = jax.vmap(expert.predict, in_axes=(0, None))(_view(state.experts), x)
    any_active = jnp.any(state.active)
    w = jnp.where(state.active | ~any_active, 1.0 / preds.var, 0.0)
    w = jnp.where(any_active, w, w * (jnp.arange(w.shape[0]) == 0))  # prior: expert 0
    var = 1.0 / jnp.sum(w)
    mean = var * jnp.sum(w[:, None] * preds.mean, axis=0)
    noise = var * jnp.sum(w * preds.noise)
    return Prediction(mean=mean, var=var, noise=noise)


class OnlineMixture(NamedTuple):
    """An online mixture of experts: a static config and pure functions over its state.

    - ``init(params, w_gen=0.4) -> MixtureState``
    - ``update(state, x, y, *, step=None) -> (MixtureState, MixtureInfo)``
    - ``predict(state, x) -> Prediction`` (``ladjax.sogp.probability`` for a classifier)
    - ``route(state, x) -> (expert index, (K,) distances)``
    - ``kernel_rows(state, x) -> ((K, M) rows, (K,) distances)``, reusable by ``predict`` and
      ``update`` through ``rows=``
    - ``params(**values)``: the expert's validated hyper-parameters.
    - ``bv_sums(state) -> (K,)``: every ``S_k`` recomputed from scratch (for checks).
    - ``sync_routing(state)``: the state with its routing copy of the bases re-derived
      (needed only after editing ``state.experts`` by hand).

    All but ``init`` and ``params`` come jitted (once per input shape), so a Python loop over
    samples runs compiled code (see :mod:`ladjax._jit`); inside your own ``jit``,
    ``vmap`` or ``scan`` they are inlined.
    """

    config: MixtureConfig
    expert: Any
    init: Callable
    update: Callable
    predict: Callable
    route: Callable
    kernel_rows: Callable
    params: Callable
    bv_sums: Callable
    sync_routing: Callable


def _bv_sums(expert: _Expert, state: MixtureState) -> Float[Array, " K"]:
    s = jax.vmap(functools.partial(bv_sum, expert.config))(expert.gp(_view(state.experts)))
    return jnp.where(state.active, s, 0.0)


def _scalars(kw: dict) -> dict:
    """Keyword scalars with fixed dtypes, so that an eager call's program does not depend on
    whether they came as Python, numpy or JAX values."""
    out = dict(kw)
    for name, dtype in (("step", np.int32), ("bound", np.int32), ("learn", np.bool_)):
        if out.get(name) is not None:
            out[name] = fixed_scalar(out[name], dtype, name)
    return out


def _check_x(cfg: SOGPConfig, state: MixtureState, x, **kw):
    return (state, validate_window(cfg, x, dtype=state.bv_sum.dtype)), _scalars(kw)


def _check_xy(cfg: SOGPConfig, state: MixtureState, x, y, **kw):
    return (state, *validate_sample(cfg, x, y, state.bv_sum.dtype)), _scalars(kw)


def mixture(
    learner,
    k_max: int = 50,
    *,
    combine: Combine = "wta",
    spawn_test: SpawnTest = "eq7",
    layout: Layout | None = None,
) -> OnlineMixture:
    """An online mixture of ``k_max`` experts of type ``learner``.

    Args:
        learner: a :class:`ladjax.sogp.SparseOnlineGP` (``regressor``/``classifier``) or an
            :class:`ladjax.sogp.OIESGP` (``oiesgp_regressor``/``oiesgp_classifier``).
        k_max: maximum number of experts (Table 1: 50).
        combine: prediction rule, ``"wta"`` (eq. 8) or ``"precision"``.
        spawn_test: ``"eq7"`` (the paper: spawn when ``exp(-d_k) < w_gen`` for every
            expert) or ``"spread"`` (``d_k`` less the expert's own spread; see
            :class:`MixtureConfig`).
        layout: how the state is stored (:class:`Layout`: the routing copy, packed
            experts; speed only). ``None``, or a ``None`` field: the default backend's
            choice (:meth:`Layout.resolved`).

    Example::

        gp = ladjax.sogp.regressor(capacity=50, tau=10, dim=4)
        ome = ladjax.mixture.mixture(gp, k_max=50)
        state = ome.init(gp.params(lengthscale=0.1, amplitude=0.05, noise=0.01), w_gen=0.3)
        state, info = ome.update(state, window, y)
        pred = ome.predict(state, window)
    """
    config = MixtureConfig(k_max, combine, spawn_test, Layout() if layout is None else layout)
    expert = _adapt(learner)
    check_x = functools.partial(_check_x, expert.config)
    check_xy = functools.partial(_check_xy, expert.config)

    return OnlineMixture(
        config=config,
        expert=learner,
        init=functools.partial(init, config, expert),
        update=LazyJit(functools.partial(update, config, expert), check_xy, doc=update),
        predict=LazyJit(functools.partial(predict, config, expert), check_x, doc=predict),
        route=LazyJit(functools.partial(route, config, expert), check_x, doc=route),
        kernel_rows=LazyJit(
            functools.partial(kernel_rows, config, expert), check_x, doc=kernel_rows
        ),
        params=learner.params,
        bv_sums=LazyJit(functools.partial(_bv_sums, expert), doc=_bv_sums),
        sync_routing=LazyJit(functools.partial(sync_routing, config, expert), doc=sync_routing),
    )
