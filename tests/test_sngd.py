"""SNGD as an optax transformation: it chains, and the adaptation it drives is unchanged.

``data/adaptation_trajectories.npz`` holds float64 trajectories recorded by the functions
below from the code before SNGD became an ``optax.GradientTransformation`` (when ``SNGD``
kept the iterate itself); they must be reproduced bitwise, or to 1e-12 where a box bound
clamps a step (the iterate is now ``theta + (bound - theta)``, which may round).
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from ladjax import data, policy, sogp

_RECORDED = os.path.join(os.path.dirname(__file__), "data", "adaptation_trajectories.npz")

SETTINGS = {
    "default": dict(warmup=10, opt_interval=5),
    "none": dict(warmup=0, opt_interval=3, averaging="none", clip=0.05),
    "beta": dict(warmup=5, opt_interval=4, averaging=0.3, lower=-0.2, upper=0.3),
    "mask": dict(warmup=5, opt_interval=4, mask=(True, False, True, True)),
    "stop": dict(warmup=0, opt_interval=2, stop_tol=0.2, stop_patience=2, learning_rate=0.01),
}


def _grads():
    g = np.random.default_rng(0).normal(size=(120, 4))
    g[17] = np.nan  # a non-finite gradient is ignored
    return g


def sngd_trajectory(name, external):
    opt = sogp.SNGD(**SETTINGS[name])

    def body(s, gi):
        g, i = gi
        step_now = opt.due(i + 1) if external else None
        s, info = opt.update(g, s, step_now=step_now)
        return s, (s.theta, s.average, info.stepped, info.delta)

    grads = jnp.asarray(_grads())
    s0 = opt.init(jnp.asarray([0.1, -0.3, 0.2, 0.0]))
    run = jax.jit(lambda s, g: jax.lax.scan(body, s, (g, jnp.arange(len(g)))))
    _, tr = run(s0, grads)
    return dict(zip(("theta", "average", "stepped", "delta"), tr, strict=True))


def _stream():
    series = np.asarray(data.mackey_glass(400, seed=0), float).reshape(-1)
    tau = 3
    xs = np.stack([series[i : i + tau] for i in range(len(series) - tau)])[:, :, None]
    return jnp.asarray(xs[:300]), jnp.asarray(series[tau:][:300]), tau


def oiesgp_trajectory(kind, kernel, rebuild, external):
    xs, ys, tau = _stream()
    sng = sogp.SNGD(warmup=20, opt_interval=10)
    if kind == "reg":
        cfg = sogp.oiesgp_regressor(15, tau, 1, kernel=kernel, sngd=sng).config
    else:
        cfg = sogp.oiesgp_classifier(15, tau, 1, kernel=kernel, sngd=sng).config
        ys = jnp.sign(ys - jnp.median(ys))
    m = sogp.OIESGP(cfg, sng, rebuild=rebuild)
    p = m.params(lengthscale=0.5, amplitude=0.5, noise=0.05, rho=1.2, dtype=jnp.float64)

    def body(s, xyi):
        x, y, i = xyi
        s, info = m.update(s, x, y, step=i if external else None)
        pr = m.predict(s, x)
        return s, (
            s.opt.average,
            s.opt.theta,
            info.objective,
            info.stepped,
            info.rebuild_shift,
            pr.mean,
            pr.var,
        )

    run = jax.jit(lambda s: jax.lax.scan(body, s, (xs, ys, jnp.arange(len(ys)))))
    _, tr = run(m.init(p))
    names = ("average", "theta", "objective", "stepped", "shift", "mean", "var")
    return dict(zip(names, tr, strict=True))


def lad_outputs():
    demo, _ = data.assistance_task(300, seed=0)
    cfg = policy.LADConfig(k_max=3, capacity=8, sngd=sogp.SNGD(warmup=10, opt_interval=5))
    state = policy.init(cfg, policy.lad(cfg).params(jnp.float64))
    _, out = policy.replay(cfg, state, demo)
    return out._asdict()


def _same(recorded, got, prefix, tol=0.0):
    for key, value in got.items():
        want = recorded[f"{prefix}/{key}"]
        if tol == 0.0:
            np.testing.assert_array_equal(np.asarray(value), want, err_msg=f"{prefix}/{key}")
        else:
            np.testing.assert_allclose(
                np.asarray(value), want, rtol=tol, atol=tol, err_msg=f"{prefix}/{key}"
            )


@pytest.fixture(scope="module")
def recorded():
    with np.load(_RECORDED) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("external", [False, True])
@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_sngd_trajectories_equal_the_recorded_ones(recorded, name, external):
    tol = 1e-12 if name == "beta" else 0.0  # "beta" has a box that clamps steps
    _same(recorded, sngd_trajectory(name, external), f"sngd/{name}/{int(external)}", tol)


_OIESGP_CASES = [
    pytest.param(kind, kernel, rebuild, ext, marks=[] if fast else [pytest.mark.slow])
    for kind in ("reg", "cls")
    for kernel in ("recursive_ard", "ard")
    for rebuild in ("bvs", "sites")
    for ext in (False, True)
    for fast in [(kernel, rebuild, ext) == ("recursive_ard", "bvs", True)]
]


@pytest.mark.parametrize("kind,kernel,rebuild,external", _OIESGP_CASES)
def test_oiesgp_trajectories_equal_the_recorded_ones(recorded, kind, kernel, rebuild, external):
    got = oiesgp_trajectory(kind, kernel, rebuild, external)
    assert int(np.sum(got["stepped"])) > 10  # the adaptation did run
    _same(recorded, got, f"oiesgp/{kind}/{kernel}/{rebuild}/{int(external)}")


@pytest.mark.slow
def test_adaptive_lad_model_outputs_equal_the_recorded_ones(recorded):
    _same(recorded, lad_outputs(), "lad/out")


def test_sngd_is_an_optax_transformation_that_chains():
    """``optax.chain(sngd(...), optax.clip(c))`` runs inside ``lax.scan`` and gives SNGD's
    step clipped at ``c``; ``sngd`` alone gives ``SNGD``'s step (descent on a loss, so the
    negative of an ascent step on the objective)."""
    settings = dict(learning_rate=0.5, opt_interval=3, warmup=0, lower=None, upper=None)
    tx = sogp.sngd(**settings)
    assert isinstance(tx, optax.GradientTransformationExtraArgs)
    chained = optax.chain(sogp.sngd(**settings), optax.clip(0.01))
    params = {"a": jnp.array([0.2, -0.1]), "b": jnp.array(0.3)}
    grads = jnp.asarray(np.random.default_rng(1).normal(size=(9, 3)))

    def run(t):
        def body(carry, g):
            p, s = carry
            tree = {"a": g[:2], "b": g[2]}
            u, s = t.update(tree, s, p)
            return (optax.apply_updates(p, u), s), u

        return jax.jit(lambda p: jax.lax.scan(body, (p, t.init(p)), grads))(params)

    (p_plain, _), u_plain = run(tx)
    _, u_chain = run(chained)
    flat = jax.vmap(lambda u: jax.flatten_util.ravel_pytree(u)[0])
    plain, chain = np.asarray(flat(u_plain)), np.asarray(flat(u_chain))
    steps = np.flatnonzero(np.abs(plain).max(axis=1) > 0)
    np.testing.assert_array_equal(steps, [2, 5, 8])  # every opt_interval gradients
    np.testing.assert_array_equal(chain, np.clip(plain, -0.01, 0.01))
    assert np.abs(plain[steps]).max() > 0.01  # the clip did bite

    # the same steps as the SNGD settings' own ascent on the negated gradients
    opt = sogp.SNGD(**settings)
    state = opt.init(jnp.array([0.2, -0.1, 0.3]))
    for i, g in enumerate(grads):
        state, info = opt.update(-g, state)
        np.testing.assert_allclose(info.delta, plain[i], rtol=1e-12, atol=0)
    leaves = jax.flatten_util.ravel_pytree(p_plain)[0]
    np.testing.assert_allclose(leaves, state.theta, rtol=1e-12)


def test_sngd_step_now_is_an_extra_argument_through_a_chain():
    tx = optax.chain(sogp.sngd(warmup=0, opt_interval=100, lower=None, upper=None))
    p = jnp.zeros(2)
    s = tx.init(p)
    u, s = tx.update(jnp.ones(2), s, p, step_now=jnp.asarray(True))
    assert float(jnp.abs(u).max()) > 0  # stepped although the schedule was not due
    u, s = tx.update(jnp.ones(2), s, p, step_now=jnp.asarray(False))
    assert float(jnp.abs(u).max()) == 0.0


def test_sngd_bounds_need_params():
    tx = sogp.sngd()
    with pytest.raises(ValueError, match="params"):
        tx.update(jnp.ones(2), tx.init(jnp.zeros(2)))
    with pytest.raises(ValueError, match="opt_interval"):
        sogp.sngd(opt_interval=0)
