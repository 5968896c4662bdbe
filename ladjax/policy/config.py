"""Static configuration and traced hyper-parameters of the LAD model (paper Table 1).

:class:`LADConfig` is static and hashable: it fixes shapes (capacity, ``tau``, ``K_max``, the
feature set) and code paths (adaptive experts or not, the rebuild rule), and it carries the
paper's Table 1 values as the *initial* hyper-parameters. :meth:`LADConfig.params` turns those
values into a :class:`LADParams` pytree of traced arrays: that is what ``init`` consumes and
what a sweep batches, so changing a threshold or a length-scale never recompiles.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax.data.types import feature_dim, group_lengthscales
from ladjax.mixture.layout import Layout
from ladjax.sogp.config import SOGPParams, make_params
from ladjax.sogp.sngd import SNGD

DEFAULT_SNGD = SNGD()


@dataclass(frozen=True)
class ExpertDefaults:
    """Initial hyper-parameters of one mixture's experts (a column of the paper's Table 1).

    Attributes:
        l_user: length-scale ``l_U`` of the user features ``(v_x, v_theta, u_x, u_theta)``
            [m/s, rad/s] (Table 1 "Lengthscale (l_U)").
        l_assistant: length-scale ``l_A`` of the assistant's command, used only with
            ``LADConfig.with_assistant`` [m/s, rad/s] (Table 1 "Lengthscale (l_A)").
        l_environment: length-scale ``l_E`` of the 15 laser ranges [m]
            (Table 1 "Lengthscale (l_E)").
        amplitude: signal variance ``sigma_f^2`` (Table 1 "Signal Variance"); latent units^2.
        noise: noise variance ``sigma_n^2`` (Table 1 "Noise"); for the How-to-Help regressor in
            (m/s)^2 and (rad/s)^2, for the probit classifier dimensionless.
        w_gen: expert-creation threshold on ``exp(-d_k)``, in ``(0, 1]``
            (Table 1 "Expert Creation Threshold").
    """

    l_user: float
    l_assistant: float
    l_environment: float
    amplitude: float
    noise: float
    w_gen: float

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{f.name}: must be finite and > 0, got {v!r}")
        if self.w_gen > 1:
            raise ValueError(
                f"w_gen: expected a value in (0, 1] (exp(-d) threshold), got {self.w_gen}"
            )


WHEN_TO_HELP = ExpertDefaults(
    l_user=1.0, l_assistant=1.0, l_environment=2.0, amplitude=0.1, noise=0.1, w_gen=0.4
)
"""Table 1, When-to-Help column (the probit GP classifier mixture)."""

HOW_TO_HELP = ExpertDefaults(
    l_user=0.1, l_assistant=0.1, l_environment=2.0, amplitude=0.05, noise=0.01, w_gen=0.3
)
"""Table 1, How-to-Help column (the GP regressor mixture over ``(a_x, a_theta)``)."""


@dataclass(frozen=True)
class LADConfig:
    """Static LAD model configuration; defaults are the paper's Table 1 plus ``eps``.

    Attributes:
        capacity: BVs per expert (Table 1 "Capacity (C)": 50).
        tau: window length in samples, the recursive kernel's depth (Table 1 "Recursion
            Depth": 10, i.e. one second at the 10 Hz sample rate).
        k_max: most experts per mixture (Table 1 "Maximum Number of Experts": 50).
        rho: temporal scale ``sigma_rho^2`` of the recursive kernel, dimensionless
            (Table 1 "Temporal scale": 1.01).
        when: initial values of the When-to-Help classifier experts (:data:`WHEN_TO_HELP`).
        how: initial values of the How-to-Help regressor experts (:data:`HOW_TO_HELP`).
        w_h: assistance threshold: assist iff ``p(h = 1 | x) > w_h`` (Table 1 "Assistance
            Threshold": 0.5).
        eps: relative novelty threshold of the sparse GPs (not in Table 1; default 1e-3).
        with_assistant: include the assistant's own command ``x_A`` in the features
            (``d = 21`` instead of 19; the paper's simulation drops it).
        adapt: experts adapt their hyper-parameters online by SNGD (OIESGP, the paper's
            model); ``False`` keeps Table 1's values fixed (cheaper).
        sngd: natural-gradient settings of the adaptive experts.
        rebuild: how an adaptive expert follows a hyper-parameter step (``"bvs"``: the exact
            GP on its BVs; ``"sites"``: keep what every sample contributed).
        combine: mixture prediction rule, ``"wta"`` (paper eq. 8) or ``"precision"``.
        spawn_test: the mixtures' expert-creation test (:class:`ladjax.mixture.MixtureConfig`):
            ``"eq7"`` (the paper) or ``"spread"`` (eq. 7's distance less the expert's own
            spread; not in the paper).
        layout: how both mixtures store their state, a :class:`ladjax.mixture.Layout`
            (a slot-last routing copy of the experts' bases, the experts packed one buffer
            per dtype): speed only, the results agree. ``None`` (default), or a ``None``
            field: decided where the model is built, by JAX's default backend there
            (:meth:`ladjax.mixture.Layout.resolved`), so a saved config runs with the
            layout that is fastest where it is loaded.
        rate_hz: the learner's sample rate [Hz] (10 in the paper; faster loops decimate).
        assist_max_var: optional confidence gate (not in the paper; default off): assist only
            where the How-to-Help latent variance ``V[f(x)]`` is below this fraction of the
            regressor's prior ``sigma_f^2`` (``how.amplitude``: the static value, so a
            sweep over ``how_amplitude`` keeps this config's threshold in every
            configuration). Near the edge of the data the
            probit ``p`` can sit a hair above 0.5 while the action has shrunk to zero; the
            paper's rule then takes over with a stop. How strict to be depends on the data:
            in the Fig. 3a closed loop (models after one demonstration) ``0.5`` also cut the
            takeovers off mid-turn, while ``0.7`` kept them and stopped the early takeovers
            at the end of a left turn (``ladjax reproduce`` sets it from the demonstrations,
            :func:`ladjax.experiments.reproduce.calibrate_gate`; see the docs' *Reproducing
            the paper* page).
        max_speed: physical bound on every linear velocity the model sees [m/s]: the chair's
            measured ``v_x``, the user's ``u_x`` and the demonstrated ``a_x`` (5 m/s is
            beyond any powered wheelchair; a reading past it is a fault, not data).
        max_turn_rate: the same bound on every angular velocity [rad/s].
        max_range: physical bound on a laser range [m] (readings must lie in
            ``[0, max_range]``; no return reads the sensor's maximum range).

    An observation outside the bounds is held and counted (``n_invalid``) as a non-finite
    one is; a demonstrated action outside them is not learned from.
    """

    capacity: int = 50
    tau: int = 10
    k_max: int = 50
    rho: float = 1.01
    when: ExpertDefaults = WHEN_TO_HELP
    how: ExpertDefaults = HOW_TO_HELP
    w_h: float = 0.5
    eps: float = 1e-3
    with_assistant: bool = False
    adapt: bool = True
    sngd: SNGD = DEFAULT_SNGD
    rebuild: Literal["bvs", "sites"] = "bvs"
    combine: Literal["wta", "precision"] = "wta"
    spawn_test: Literal["eq7", "spread"] = "eq7"
    layout: Layout | None = None
    rate_hz: float = 10.0
    assist_max_var: float | None = None
    max_speed: float = 5.0
    max_turn_rate: float = 10.0
    max_range: float = 100.0

    def __post_init__(self):
        for name in ("with_assistant", "adapt"):
            v = getattr(self, name)
            if not isinstance(v, bool | np.bool_):
                raise TypeError(f"{name}: expected a bool (True or False), got {v!r}")
        for name in ("capacity", "tau", "k_max"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        if not isinstance(self.when, ExpertDefaults) or not isinstance(self.how, ExpertDefaults):
            raise TypeError("when, how: expected ladjax.policy.ExpertDefaults")
        if not isinstance(self.sngd, SNGD):
            raise TypeError(
                f"sngd: expected ladjax.sogp.SNGD (its settings), got {type(self.sngd).__name__}"
            )
        for name, units in (("max_speed", "m/s"), ("max_turn_rate", "rad/s"), ("max_range", "m")):
            v = getattr(self, name)
            if not isinstance(v, int | float | np.floating | np.integer) or isinstance(v, bool):
                raise TypeError(f"{name}: expected a number [{units}], got {v!r}")
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: expected a finite bound > 0 [{units}], got {v!r}")
        if not np.isfinite(self.rho) or self.rho <= 0:
            raise ValueError(f"rho: must be finite and > 0 (sigma_rho^2), got {self.rho!r}")
        if not 0.0 <= self.w_h < 1.0:
            raise ValueError(f"w_h: expected a probability threshold in [0, 1), got {self.w_h!r}")
        if not np.isfinite(self.eps) or self.eps < 0:
            raise ValueError(
                f"eps: expected a finite value >= 0 (relative novelty), got {self.eps!r}"
            )
        if self.rebuild not in ("bvs", "sites"):
            raise ValueError(f"rebuild: expected 'bvs' or 'sites', got {self.rebuild!r}")
        if self.combine not in ("wta", "precision"):
            raise ValueError(f"combine: expected 'wta' or 'precision', got {self.combine!r}")
        if self.spawn_test not in ("eq7", "spread"):
            raise ValueError(f"spawn_test: expected 'eq7' or 'spread', got {self.spawn_test!r}")
        if not np.isfinite(self.rate_hz) or self.rate_hz <= 0:
            raise ValueError(f"rate_hz: must be finite and > 0 [Hz], got {self.rate_hz!r}")
        g = self.assist_max_var
        if g is not None and not (np.isfinite(g) and 0 < g <= 1):
            raise ValueError(
                f"assist_max_var: expected None or a fraction of sigma_f^2 in (0, 1], got {g!r}"
            )
        if self.layout is not None and not isinstance(self.layout, Layout):
            got = type(self.layout).__name__
            raise TypeError(f"layout: expected None or a ladjax.mixture.Layout, got {got}")

    @property
    def dim(self) -> int:
        """Features per sample: 19 (4 user + 15 laser), or 21 with the assistant's command."""
        return feature_dim(self.with_assistant)

    def replace(self, **changes) -> LADConfig:
        """A copy with fields changed; ``when_<field>`` / ``how_<field>`` reach the experts'
        defaults (``config.replace(k_max=10, when_w_gen=0.5)``)."""
        when, how, top = {}, {}, {}
        for key, value in changes.items():
            if key.startswith("when_"):
                when[key[5:]] = value
            elif key.startswith("how_"):
                how[key[4:]] = value
            else:
                top[key] = value
        if when:
            top["when"] = dataclasses.replace(self.when, **when)
        if how:
            top["how"] = dataclasses.replace(self.how, **how)
        return dataclasses.replace(self, **top)

    def params(self, dtype=None, **overrides) -> LADParams:
        """The traced hyper-parameters, from this config's values (and ``overrides``, named as in
        :meth:`replace`: ``w_h``, ``eps``, ``rho``, ``when_l_user``, ``how_w_gen`` ...).

        Args:
            dtype: float dtype of every leaf (default JAX's float: float32 unless x64 is on).

        Raises:
            ValueError: an override names a field that is not traced (see
                :data:`TRACED_FIELDS`): a static field such as ``k_max`` or
                ``assist_max_var`` belongs in :meth:`replace`, and changing it means another
                compiled program, not another value.
        """
        check_traced(overrides)
        cfg = self.replace(**overrides) if overrides else self
        return jax.tree_util.tree_map(jnp.asarray, cfg.host_params(dtype))

    def host_params(self, dtype=None, experts: dict | None = None) -> LADParams:
        """:meth:`params` of this config (no overrides) with numpy leaves, for building many on
        the host (:func:`ladjax.policy.grid` stacks them and puts them on a device once).

        Args:
            dtype: float dtype of every leaf (default JAX's float).
            experts: a cache of the experts' parameters, filled and reused across calls. They
                depend only on the expert's defaults other than ``w_gen``, on ``rho``,
                ``eps``, the feature set and ``tau``, so a grid over other fields builds
                them once.
        """
        dtype = jnp.result_type(float) if dtype is None else dtype
        experts = {} if experts is None else experts

        def expert(e: ExpertDefaults, likelihood: str) -> SOGPParams:
            gp = (e.l_user, e.l_assistant, e.l_environment, e.amplitude, e.noise)  # not w_gen
            key = (likelihood, *gp, self.rho, self.eps, self.with_assistant, self.tau, dtype)
            if key not in experts:
                one = _expert_params(self, e, likelihood, dtype)
                experts[key] = jax.tree_util.tree_map(np.asarray, one)
            return experts[key]

        return LADParams(
            when=expert(self.when, "probit"),
            how=expert(self.how, "gaussian"),
            w_gen_when=np.asarray(self.when.w_gen, dtype),
            w_gen_how=np.asarray(self.how.w_gen, dtype),
            w_h=np.asarray(self.w_h, dtype),
        )


def check_traced(names) -> None:
    """Raise a ``ValueError`` naming any of ``names`` that is not in :data:`TRACED_FIELDS`."""
    static = sorted(set(names) - set(TRACED_FIELDS))
    if static:
        raise ValueError(
            f"{', '.join(static)}: not a traced hyper-parameter, so it cannot be given "
            f"per configuration (traced: {', '.join(TRACED_FIELDS)}); use "
            "LADConfig.replace for a static field"
        )


TRACED_FIELDS: tuple[str, ...] = (
    "w_h",
    "eps",
    "rho",
    *(f"{m}_{f.name}" for m in ("when", "how") for f in dataclasses.fields(ExpertDefaults)),
)
"""The fields :meth:`LADConfig.params` (and so :func:`ladjax.policy.grid`) can set per
configuration: they become traced values, so every setting runs in one compiled program."""


class LADParams(NamedTuple):
    """Traced hyper-parameters of a LAD model (add a leading axis to sweep them).

    Attributes:
        when: the When-to-Help experts' initial :class:`~ladjax.sogp.SOGPParams` (log-values).
        how: the How-to-Help experts' initial :class:`~ladjax.sogp.SOGPParams`.
        w_gen_when, w_gen_how: ``()`` expert-creation thresholds in ``(0, 1]``.
        w_h: ``()`` assistance threshold on ``p(h = 1 | x)``.
    """

    when: SOGPParams
    how: SOGPParams
    w_gen_when: Float[Array, ""]
    w_gen_how: Float[Array, ""]
    w_h: Float[Array, ""]


def _expert_params(cfg: LADConfig, e: ExpertDefaults, likelihood: str, dtype) -> SOGPParams:
    from ladjax.policy.experts import gp_config

    ls = group_lengthscales(e.l_user, e.l_assistant, e.l_environment, cfg.with_assistant)
    return make_params(
        gp_config(cfg, likelihood),
        lengthscale=np.asarray(ls),
        amplitude=e.amplitude,
        noise=e.noise,
        rho=cfg.rho,
        eps=cfg.eps,
        dtype=dtype,
    )
