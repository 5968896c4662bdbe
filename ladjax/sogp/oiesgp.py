"""OIESGP: the sparse online GP with online hyper-parameter adaptation by SNGD (DESIGN §3.3).

One learner over windows for regression (all kernel hyper-parameters and the noise adapt)
and classification (the length-scales and ``sigma_f^2`` adapt; probit predictions are
invariant to scaling ``sigma_f^2`` and ``sigma_n^2`` together, so the noise stays fixed, and
so does the recursive kernel's ``rho``).

Each ``update``: (1) the gradient of the log predictive density of the incoming target
(before the update) in the log hyper-parameters; (2) the ordinary sparse online GP update;
(3) the gradient goes to SNGD; (4) when SNGD takes a step, the GP adopts the Polyak-averaged
hyper-parameters and is **rebuilt** on its current BVs (the only O(capacity^3) work). A
rebuild discards what non-BV samples contributed; ``info.rebuild_shift`` reports how far the
posterior mean at the BVs moved.

Schedule: by default from the state's own counter. Under ``vmap`` over configurations pass
``step=`` an unbatched step counter shared by all configurations, so the SNGD step and the
rebuild stay real branches (a batched ``lax.cond`` would run them on every step).
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ladjax._branch import cond_or_keep
from ladjax._jit import LazyJit, fixed_scalar
from ladjax.kernels import Kernel
from ladjax.sogp import predict as _predict
from ladjax.sogp import state as _state
from ladjax.sogp.config import DeletionScore, KernelName, SOGPConfig, SOGPParams, make_params
from ladjax.sogp.objective import log_predictive, log_predictive_and_kernel
from ladjax.sogp.rebuild import rebuild
from ladjax.sogp.sngd import SNGD, SNGDState
from ladjax.sogp.state import SOGPState, UpdateInfo
from ladjax.sogp.update import check_target, check_window, validate_sample, validate_window
from ladjax.sogp.update import update as gp_update


class OIESGPState(NamedTuple):
    """``gp``: the sparse online GP state (its ``params`` are the model's, i.e. the Polyak
    average); ``opt``: the SNGD state over the flat adaptable log hyper-parameters."""

    gp: SOGPState
    opt: SNGDState


class OIESGPInfo(NamedTuple):
    """Per-step diagnostics.

    Attributes:
        gp: the sparse online GP's :class:`UpdateInfo`.
        objective: log predictive density of the target before the update (nats).
        stepped: SNGD took a step and the GP was rebuilt.
        rebuild_shift: max absolute change of the posterior mean at the BVs caused by the
            rebuild (0 when no rebuild ran).
    """

    gp: UpdateInfo
    objective: Float[Array, ""]
    stepped: Bool[Array, ""]
    rebuild_shift: Float[Array, ""]


DEFAULT_SNGD = SNGD()


def _adaptable(params: SOGPParams):
    return (params.kernel, params.log_noise)


@dataclass(frozen=True)
class OIESGP:
    """A sparse online GP whose hyper-parameters adapt online (static and hashable).

    Attributes:
        config: the sparse online GP's static configuration.
        sngd: natural-gradient settings (its ``mask`` is set from ``config``).
        exact: differentiate through the rebuild map (O(m^3) per step; tests, offline use).
        rebuild: how the GP follows a hyper-parameter step (see :func:`rebuild`): ``"bvs"``
            recomputes it from the BVs alone, ``"sites"`` keeps all it has learned.
    """

    config: SOGPConfig
    sngd: SNGD = DEFAULT_SNGD
    exact: bool = False
    rebuild: str = "bvs"

    def __post_init__(self):
        mask = _mask(self.config)
        object.__setattr__(self, "sngd", dataclasses.replace(self.sngd, mask=mask))

    # -- parameters ------------------------------------------------------------------------
    def params(self, **values) -> SOGPParams:
        """Validated initial hyper-parameters (see :func:`ladjax.sogp.make_params`)."""
        return make_params(self.config, **values)

    def _unravel(self, params: SOGPParams):
        flat, unravel = jax.flatten_util.ravel_pytree(_adaptable(params))
        return flat, unravel

    def _with_theta(self, params: SOGPParams, theta) -> SOGPParams:
        _, unravel = self._unravel(params)
        kernel, log_noise = unravel(theta)
        return params._replace(kernel=kernel, log_noise=log_noise)

    # -- learner ---------------------------------------------------------------------------
    def init(self, params: SOGPParams) -> OIESGPState:
        gp = _state.init(self.config, params)
        flat, _ = self._unravel(params)
        return OIESGPState(gp=gp, opt=self.sngd.init(flat))

    def objective(self, state: OIESGPState, theta, x, y):
        """Log predictive density of ``(x, y)`` at flat log hyper-parameters ``theta``."""
        params = self._with_theta(state.gp.params, theta)
        return log_predictive(self.config, state.gp, params, x, y, exact=self.exact)

    def update(self, state: OIESGPState, x, y, *, step=None) -> tuple[OIESGPState, OIESGPInfo]:
        """One sample: gradient, GP update, SNGD accumulate/step, rebuild when it stepped.

        Compiled when called eagerly (once per model object and input shape; see
        :mod:`ladjax._jit`); inlined inside your own ``jit``, ``vmap`` or ``scan``.

        Args:
            state: current state.
            x: ``(tau, dim)`` window.
            y: target (regressor ``(p,)``/scalar) or label (classifier, ``> 0`` positive).
            step: optional *unbatched* int scalar, the number of samples every configuration
                has seen before this one; drives the SNGD and re-factorisation schedules.
        """
        return self._programs.update(state, x, y, step)

    def _update(self, state: OIESGPState, x, y, step) -> tuple[OIESGPState, OIESGPInfo]:
        cfg = self.config
        dtype = state.gp.mean.dtype
        x = check_window(cfg, x, dtype)
        y_n = check_target(cfg, y, dtype)
        theta, _ = self._unravel(state.gp.params)

        def objective(th):
            params = self._with_theta(state.gp.params, th)
            return log_predictive_and_kernel(cfg, state.gp, params, x, y_n, exact=self.exact)

        (value, k), grad = jax.value_and_grad(objective, has_aux=True)(theta)
        ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y_n))
        grad = jnp.where(ok, grad, jnp.nan)  # a skipped sample feeds no gradient either

        refactor_now = None
        step_now = None
        if step is not None:
            step = jnp.asarray(step)
            if cfg.refactor_every > 0:
                refactor_now = (step + 1) % cfg.refactor_every == 0
            step_now = self.rebuild_due(step)
        k = jax.lax.stop_gradient(k)  # the forward pass's kernel vector: not computed twice
        gp, ginfo = gp_update(cfg, state.gp, x, y, refactor_now=refactor_now, k=k)
        opt, oinfo = self.sngd.update(grad, state.opt, step_now=step_now)

        def do_rebuild(g):
            new_params = self._with_theta(g.params, opt.average)
            rebuilt = rebuild(cfg, g, new_params, method=self.rebuild)
            before = g.gram @ _state.alpha(g)
            after = rebuilt.gram @ _state.alpha(rebuilt)
            shift = jnp.max(jnp.where(g.active[:, None], jnp.abs(after - before), 0.0))
            keep = oinfo.stepped
            out = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), rebuilt, g)
            return out, jnp.where(keep, shift, 0.0)

        branch = oinfo.stepped if step_now is None else step_now
        gp, shift = cond_or_keep(branch, do_rebuild, gp)
        info = OIESGPInfo(
            gp=ginfo,
            objective=jnp.where(ok, value, jnp.nan),
            stepped=oinfo.stepped,
            rebuild_shift=shift,
        )
        return OIESGPState(gp=gp, opt=opt), info

    @functools.cached_property
    def _programs(self) -> _Programs:
        """This model's eagerly compiled ``update`` and ``predict`` (built on first use; see
        :mod:`ladjax._jit`), one set per model object."""
        with _PROGRAMS_LOCK:  # threads making the first call at once share one set
            if "_programs" in self.__dict__:  # another thread built it meanwhile
                return self.__dict__["_programs"]
            return _Programs(
                update=LazyJit(self._update, functools.partial(_check_update, self.config)),
                predict=LazyJit(
                    functools.partial(_predict_gp, self.config),
                    functools.partial(_check_predict, self.config),
                ),
            )

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_programs", None)  # rebuilt on first use
        return state

    def rebuild_due(self, step) -> Bool[Array, ""]:
        """Whether the shared schedule lets an SNGD step (and so a rebuild) happen after the
        sample that ``step`` samples preceded: the predicate ``update(..., step=)`` branches
        on, unbatched under ``vmap`` when ``step`` is."""
        return self.sngd.due(jnp.asarray(step) + 1)

    def predict(self, state: OIESGPState, x, *, k=None):
        """Posterior at window ``x`` with the model's (averaged) hyper-parameters; ``k``:
        optional kernel vector of ``x`` computed beforehand (see ``ladjax.sogp.predict``).
        Compiled when called eagerly, like :meth:`update`."""
        return self._programs.predict(state.gp, x, k)

    def lengthscales(self, state: OIESGPState):
        """Current length-scales per input dimension (the paper's Fig. 6), in input units."""
        return jnp.exp(state.gp.params.kernel.log_lengthscale)


_PROGRAMS_LOCK = threading.Lock()


class _Programs(NamedTuple):
    update: LazyJit
    predict: LazyJit


def _check_update(config: SOGPConfig, state: OIESGPState, x, y, step):
    x, y = validate_sample(config, x, y, state.gp.mean.dtype)
    return (state, x, y, fixed_scalar(step, np.int32, "step")), {}


def _predict_gp(config: SOGPConfig, gp: SOGPState, x, k):
    return _predict.predict(config, gp, x, k=k)


def _check_predict(config: SOGPConfig, gp: SOGPState, x, k):
    return (gp, validate_window(config, x, dtype=gp.mean.dtype), k), {}


def _mask(config: SOGPConfig) -> tuple[bool, ...]:
    """Which flat entries adapt: everything for regression; for classification the
    length-scales and sigma_f^2 only (ravel order follows the pytree's field order)."""
    dummy = make_params(config)
    leaves = []

    def mark(path, leaf):
        names = [getattr(k, "name", getattr(k, "key", str(k))) for k in path]
        adapt = config.likelihood == "gaussian" or any(
            n in ("log_lengthscale", "log_amplitude") for n in names
        )
        leaves.append(np.full(np.shape(leaf), adapt))  # numpy: also safe under a trace
        return leaf

    jax.tree_util.tree_map_with_path(mark, _adaptable(dummy))
    flat = np.concatenate([np.ravel(m) for m in leaves])
    return tuple(bool(v) for v in flat)


def oiesgp_regressor(
    capacity: int,
    tau: int,
    dim: int,
    n_outputs: int = 1,
    *,
    kernel: KernelName | Kernel = "recursive_ard",
    deletion: DeletionScore = "kl",
    sngd: SNGD = DEFAULT_SNGD,
    exact: bool = False,
) -> OIESGP:
    """OIESGP regressor: all kernel hyper-parameters and the noise adapt."""
    cfg = SOGPConfig(capacity, tau, dim, n_outputs, "gaussian", kernel, deletion)
    return OIESGP(cfg, sngd, exact)


def oiesgp_classifier(
    capacity: int,
    tau: int,
    dim: int,
    *,
    kernel: KernelName | Kernel = "recursive_ard",
    deletion: DeletionScore = "kl",
    sngd: SNGD = DEFAULT_SNGD,
    exact: bool = False,
) -> OIESGP:
    """OIESGP probit classifier: the length-scales and ``sigma_f^2`` adapt."""
    cfg = SOGPConfig(capacity, tau, dim, 1, "probit", kernel, deletion)
    return OIESGP(cfg, sngd, exact)
