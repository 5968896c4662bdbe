"""Static configuration and traced per-episode parameters of the simulator.

:class:`SimConfig` holds what fixes shapes and code paths (the course, substeps, lap slots,
controller gains that a user does not sweep) and is hashable, so it is a static argument
under ``jax.jit``. :class:`EpisodeParams` holds everything a user may sweep or randomise per
episode (driver speed limits, the impairment clamp, the condition flags, the demonstrator's
onset and noise, the start offset, the seed); it is a pytree of arrays, so a batch of
episodes is the same pytree with a leading ``B`` axis and changing any value never
recompiles.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Key

from ladjax.sim import wheelchair

CONDITIONS = ("baseline", "impaired", "demonstrator", "assisted")
"""Experimental conditions: unimpaired driver; impaired driver; impaired driver with the
scripted demonstrator taking over in hard right turns; impaired driver with an ``assist``
policy hook (for example the learned LAD step) deciding when and how to help."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static simulator configuration (hashable; a ``jax.jit`` static argument).

    Attributes:
        course: name of a shipped course (``"fig3a"``, ``"fig3b"``) or a path to an MJCF file.
        n_substeps: physics steps per 0.1 s control step (timestep ``0.1 / n_substeps``).
        max_laps: number of lap-time slots kept per episode.
        accel_linear: the chair's linear acceleration limit [m/s^2].
        accel_angular: the chair's angular acceleration limit [rad/s^2].
        lookahead: how far ahead along the centreline the driver takes its desired
            heading from [m].
        crosstrack_gain: steering towards the centreline: ``atan(gain * lateral offset)``
            [1/m].
        heading_gain: the driver's turn rate per radian of heading error [1/s].
        heading_stop: heading error [rad] at which the driver stops to turn in place.
        plan_decel: deceleration the driver plans for before turns [m/s^2].
        wall_gain, wall_margin: the driver slows to ``wall_gain * (clear - wall_margin)``
            [m/s] for a clear distance ``clear`` [m] ahead of the laser.
        safety_gain, safety_margin: the safety layer (a limited dynamic window) caps the
            executed forward speed at ``safety_gain * (clear - safety_margin)`` [m/s].
        search_back, search_ahead: localisation window along the centreline [samples].
    """

    course: str = "fig3a"
    n_substeps: int = wheelchair.N_SUBSTEPS
    max_laps: int = 3
    accel_linear: float = 0.7
    accel_angular: float = 2.0
    lookahead: float = 0.2
    crosstrack_gain: float = 2.0
    heading_gain: float = 8.0
    heading_stop: float = 1.0
    plan_decel: float = 0.4
    wall_gain: float = 1.2
    wall_margin: float = 0.25
    safety_gain: float = 2.0
    safety_margin: float = 0.15
    search_back: int = 6
    search_ahead: int = 18

    def __post_init__(self):
        if not isinstance(self.n_substeps, int) or self.n_substeps < 1:
            raise ValueError(f"n_substeps: must be an int >= 1, got {self.n_substeps!r}")
        if not isinstance(self.max_laps, int) or self.max_laps < 1:
            raise ValueError(f"max_laps: must be an int >= 1, got {self.max_laps!r}")
        for name in (
            "accel_linear",
            "accel_angular",
            "crosstrack_gain",
            "heading_gain",
            "heading_stop",
            "plan_decel",
            "wall_gain",
            "safety_gain",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        for name in ("lookahead", "wall_margin", "safety_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite distance >= 0 [m], got {v!r}")
        if self.search_back < 0 or self.search_ahead < 1:
            raise ValueError(
                "search_back, search_ahead: expected >= 0 and >= 1 samples, "
                f"got {self.search_back}, {self.search_ahead}"
            )

    @property
    def control_dt(self) -> float:
        """Control / observation period [s] (10 Hz)."""
        return wheelchair.CONTROL_DT

    @property
    def timestep(self) -> float:
        """Physics timestep [s]."""
        return wheelchair.CONTROL_DT / self.n_substeps


class EpisodeParams(NamedTuple):
    """Traced per-episode parameters (add a leading ``B`` axis for a batch).

    Attributes:
        v_max: ``()`` the driver's top speed [m/s] (paper: 0.7).
        omega_max: ``()`` the driver's top turn rate [rad/s] (paper: 0.5).
        clamp: ``()`` the impairment's right-turn limit [rad/s] (paper: 0.15).
        impaired: ``()`` bool, apply the impairment to the driver's command.
        demonstrator: ``()`` bool, let the scripted demonstrator take over in hard turns.
        onset_low, onset_high: ``()`` the demonstrator's reaction delay, from the first
            step of a hard-turn zone visit on which the user turns right, is uniform in
            ``[onset_low, onset_high]`` [s] (0.2-0.8), drawn per visit.
        noise: ``(2,)`` std of the demonstrator's action noise (0.03 m/s, 0.05 rad/s).
        start_offset: ``()`` how far behind the start line the chair starts, at rest [m].
        n_laps: ``()`` int, laps after which the demonstration's mask ends.
        key: a PRNG key (onsets and noise).
    """

    v_max: Float[Array, ""]
    omega_max: Float[Array, ""]
    clamp: Float[Array, ""]
    impaired: Bool[Array, ""]
    demonstrator: Bool[Array, ""]
    onset_low: Float[Array, ""]
    onset_high: Float[Array, ""]
    noise: Float[Array, 2]
    start_offset: Float[Array, ""]
    n_laps: Array
    key: Key[Array, ""]


def _check_scalar(name, value, lo=None, hi=None, units=""):
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite {units}, got {value!r}")
    if lo is not None and np.any(arr < lo):
        raise ValueError(f"{name}: must be >= {lo} {units}, got {value!r}")
    if hi is not None and np.any(arr > hi):
        raise ValueError(f"{name}: must be <= {hi} {units}, got {value!r}")
    return arr


def _key(name: str, seed):
    """A typed PRNG key from an int seed (numpy ints too) or a key."""
    if isinstance(seed, bool):
        raise TypeError(f"{name}: expected an int seed or a jax.random.key, got {seed!r}")
    if isinstance(seed, int | np.integer):
        return jax.random.key(int(seed))
    if isinstance(seed, jax.Array | np.ndarray):
        if jax.dtypes.issubdtype(seed.dtype, jax.dtypes.prng_key):
            return seed
        if seed.ndim == 0 and np.issubdtype(seed.dtype, np.integer):
            return jax.random.key(seed)  # works on a traced seed too
        return seed  # a key (typed, or the legacy uint32 pair)
    raise TypeError(f"{name}: expected an int seed or a jax.random.key, got {seed!r}")


def condition_flags(condition: str) -> tuple[bool, bool]:
    """``(impaired, demonstrator)`` for a condition name (see :data:`CONDITIONS`)."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition: expected one of {CONDITIONS}, got {condition!r}")
    return condition != "baseline", condition == "demonstrator"


def episode_params(
    condition: str = "baseline",
    *,
    v_max: float = 0.7,
    omega_max: float = 0.5,
    clamp: float = 0.15,
    onset: tuple[float, float] = (0.2, 0.8),
    noise: tuple[float, float] = (0.03, 0.05),
    start_offset: float = 0.0,
    n_laps: int = 1,
    seed: int | Array = 0,
) -> EpisodeParams:
    """Parameters of one episode, validated (the paper's defaults).

    Args:
        condition: one of :data:`CONDITIONS`.
        v_max: driver top speed [m/s], in (0, 2].
        omega_max: driver top turn rate [rad/s], in (0, 3].
        clamp: impairment right-turn limit [rad/s], >= 0.
        onset: demonstrator reaction delay range [s], ``0 <= low <= high``.
        noise: demonstrator action noise std ``(m/s, rad/s)``, >= 0.
        start_offset: start distance behind the start line [m], in [0, 2].
        n_laps: laps in the demonstration (>= 1).
        seed: int seed or a PRNG key.

    Raises:
        ValueError: naming the field, on an out-of-range value.
    """
    impaired, demo = condition_flags(condition)
    _check_scalar("v_max", v_max, 1e-3, 2.0, "[m/s]")
    _check_scalar("omega_max", omega_max, 1e-3, 3.0, "[rad/s]")
    _check_scalar("clamp", clamp, 0.0, None, "[rad/s]")
    on = _check_scalar("onset", onset, 0.0, None, "[s]")
    if on.shape != (2,) or on[0] > on[1]:
        raise ValueError(f"onset: expected (low, high) with 0 <= low <= high [s], got {onset!r}")
    nz = _check_scalar("noise", noise, 0.0, None, "(m/s, rad/s)")
    if nz.shape != (2,):
        raise ValueError(f"noise: expected (std_x [m/s], std_theta [rad/s]), got {noise!r}")
    _check_scalar("start_offset", start_offset, 0.0, 2.0, "[m]")
    if int(n_laps) != n_laps or n_laps < 1:
        raise ValueError(f"n_laps: must be an int >= 1, got {n_laps!r}")
    key = _key("seed", seed)
    f = jnp.asarray
    return EpisodeParams(
        v_max=f(v_max, jnp.float32),
        omega_max=f(omega_max, jnp.float32),
        clamp=f(clamp, jnp.float32),
        impaired=f(impaired),
        demonstrator=f(demo),
        onset_low=f(on[0], jnp.float32),
        onset_high=f(on[1], jnp.float32),
        noise=f(nz, jnp.float32),
        start_offset=f(start_offset, jnp.float32),
        n_laps=f(int(n_laps), jnp.int32),
        key=key,
    )


def randomized_params(
    key: Key[Array, ""] | int,
    n_episodes: int,
    condition: str = "baseline",
    *,
    v_max_range: tuple[float, float] = (0.68, 0.70),
    start_offset_range: tuple[float, float] = (0.0, 0.3),
    n_laps: int = 1,
    **fixed,
) -> EpisodeParams:
    """A batch of ``n_episodes`` parameters with per-episode randomisation.

    Each episode draws its driver top speed from ``v_max_range`` [m/s], its start offset
    from ``start_offset_range`` [m] and its own PRNG key (demonstrator onsets and noise);
    the rest comes from :func:`episode_params` (``fixed`` keyword arguments). For a fixed
    top speed or offset give a range of one value (``v_max_range=(0.5, 0.5)``).
    Leaves have a leading ``(n_episodes,)`` axis.

    Raises:
        ValueError: naming the field, on an out-of-range value, or on ``v_max``,
            ``start_offset`` or ``seed`` among ``fixed`` (they are drawn here).
    """
    drawn = sorted({"v_max", "start_offset", "seed"} & set(fixed))
    if drawn:
        raise ValueError(
            f"{', '.join(drawn)}: drawn per episode by randomized_params; give "
            "v_max_range / start_offset_range (a range of one value fixes it) or the key"
        )
    if isinstance(n_episodes, np.integer):
        n_episodes = int(n_episodes)
    if not isinstance(n_episodes, int) or isinstance(n_episodes, bool) or n_episodes < 1:
        raise ValueError(f"n_episodes: must be an int >= 1, got {n_episodes!r}")
    for name, rng, lo, hi in (
        ("v_max_range", v_max_range, 1e-3, 2.0),
        ("start_offset_range", start_offset_range, 0.0, 2.0),
    ):
        r = _check_scalar(name, rng, lo, hi)
        if r.shape != (2,) or r[0] > r[1]:
            raise ValueError(f"{name}: expected (low, high) with low <= high, got {rng!r}")
    key = _key("key", key)
    base = episode_params(condition, n_laps=n_laps, **fixed)
    k_v, k_s, k_e = jax.random.split(key, 3)
    v = jax.random.uniform(k_v, (n_episodes,), minval=v_max_range[0], maxval=v_max_range[1])
    s = jax.random.uniform(
        k_s, (n_episodes,), minval=start_offset_range[0], maxval=start_offset_range[1]
    )
    batch = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (n_episodes, *x.shape)), base._replace(key=k_e)
    )
    return batch._replace(v_max=v, start_offset=s, key=jax.random.split(k_e, n_episodes))
