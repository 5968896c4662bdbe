"""A model is never poisoned: absurd or non-finite samples are held or skipped and counted,
float32 stays finite at tiny noise, ``ladjax train`` reports what it skipped, and model files
are checked (shapes from the header, before allocating; non-finite leaves refused)."""

from __future__ import annotations

import json
import zipfile

import jax
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from ladjax import data, policy
from ladjax.cli import main
from ladjax.data.types import EnvironmentState, Label, Observation, UserState
from ladjax.policy import LADConfig

SMALL = LADConfig(k_max=3, capacity=6, tau=3)


def _finite(state) -> bool:
    return all(
        bool(np.all(np.isfinite(np.asarray(leaf))))
        for leaf in jax.tree_util.tree_leaves(state)
        if np.issubdtype(np.asarray(leaf).dtype, np.floating)
    )


def _obs(v, c, laser, dtype=np.float32):
    return Observation(
        UserState(np.asarray(v, dtype), np.asarray(c, dtype)),
        EnvironmentState(np.asarray(laser, dtype)),
    )


def _stream(n, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        v = 0.3 * np.sin(0.1 * k + np.arange(2)) + 0.01 * rng.normal(size=2)
        yield v, v + 0.05, np.full(15, 2.0) + 0.1 * np.sin(0.05 * k)


@pytest.mark.parametrize("absurd", [1e10, 1e19, 1e30])
def test_item5_an_absurd_demonstrated_action_does_not_poison_the_state(absurd):
    model = policy.lad(SMALL)
    state = model.init(model.params(np.float32))
    for k, (v, c, laser) in enumerate(_stream(40)):
        a = np.array([absurd, 0.0]) if k == 20 else c
        state, _ = model.step(
            state, _obs(v, c, laser), Label(h=np.asarray(True), a=a.astype(np.float32))
        )
        assert _finite(state), f"non-finite state after step {k}"
    assert int(state.n_help) == 39  # the absurd sample was not learned from


def test_item5_an_out_of_bounds_observation_is_held_and_counted():
    model = policy.lad(SMALL)
    state = model.init(model.params(np.float32))
    for k, (v, c, laser) in enumerate(_stream(30)):
        if k == 10:
            v = np.array([1e6, 0.0])  # far beyond any wheelchair's speed
        state, out = model.step(state, _obs(v, c, laser), Label(h=np.asarray(k % 2 == 0), a=c))
        if k == 10:
            assert not bool(out.valid)
    assert _finite(state)
    assert int(state.n_invalid) == 1


def test_item5_tiny_noise_stays_finite_in_float32():
    cfg = SMALL.replace(how_noise=1e-8, when_noise=1e-8)
    model = policy.lad(cfg)
    state = model.init(model.params(np.float32))
    for k, (v, c, laser) in enumerate(_stream(60)):
        state, out = model.step(state, _obs(v, c, laser), Label(h=np.asarray(True), a=c))
        assert _finite(state), f"non-finite state after step {k}"
        assert np.all(np.isfinite(np.asarray(out.command)))


_VALUES = st.one_of(
    st.floats(-1.0, 1.0, width=32),
    st.sampled_from([np.nan, np.inf, -np.inf, 1e10, -1e19, 3e38, 1e-30]),
)


@settings(max_examples=15)
@given(
    st.lists(
        st.tuples(
            st.lists(_VALUES, min_size=4, max_size=4),
            st.sampled_from([0.5, 2.0, np.nan, np.inf, 1e12, -5.0]),
            st.booleans(),
            st.lists(_VALUES, min_size=2, max_size=2),
            st.booleans(),
        ),
        min_size=1,
        max_size=25,
    )
)
def test_property_random_samples_never_leave_a_non_finite_state(samples):
    model = policy.lad(SMALL)
    state = model.init(model.params(np.float32))
    for vc, laser, h, a, labelled in samples:
        obs = _obs(vc[:2], vc[2:], np.full(15, laser))
        label = Label(h=np.asarray(h), a=np.asarray(a, np.float32)) if labelled else None
        state, out = model.step(state, obs, label)
        assert np.all(np.isfinite(np.asarray(out.command)))
    assert _finite(state)


def test_item5_train_reports_skipped_samples_and_fails_when_nothing_valid(tmp_path):
    demo, _ = data.assistance_task(120, seed=0)
    a, h = np.array(demo.label.a), np.array(demo.label.h)
    a[50], h[50] = [1e10, 0.0], True
    bad = demo.__class__(**{**demo.__dict__, "label": demo.label._replace(a=a, h=h)})
    data.save_demonstrations(tmp_path / "one_bad.npz", bad)
    res = CliRunner().invoke(
        main,
        [
            "train",
            str(tmp_path / "one_bad.npz"),
            "-o",
            str(tmp_path / "m.npz"),
            "--k-max",
            "3",
            "--capacity",
            "8",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "skipped 1 " in res.output
    _, state = policy.load_model(tmp_path / "m.npz")
    assert _finite(state)

    vel = np.full(np.shape(demo.observation.user.velocity), np.nan, np.float32)
    obs = demo.observation._replace(user=demo.observation.user._replace(velocity=vel))
    junk = demo.__class__(**{**demo.__dict__, "observation": obs})
    data.save_demonstrations(tmp_path / "junk.npz", junk)
    res = CliRunner().invoke(
        main, ["train", str(tmp_path / "junk.npz"), "-o", str(tmp_path / "j.npz")]
    )
    assert res.exit_code == 1, res.output
    assert "nothing valid" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "j.npz").exists()


def _saved(tmp_path):
    model = policy.lad(SMALL)
    state = model.init(model.params(np.float32))
    for v, c, laser in _stream(20):
        state, _ = model.step(state, _obs(v, c, laser), Label(h=np.asarray(True), a=c))
    path = tmp_path / "m.npz"
    policy.save_model(path, SMALL, state)
    return path


def _rewrite(path, edit):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in arrays.items():
            with zf.open(k + ".npy", "w") as f:
                np.lib.format.write_array(f, v, allow_pickle=False)


def test_item6_non_finite_leaves_are_refused(tmp_path):
    path = _saved(tmp_path)

    def poison(arrays):
        name = next(k for k, v in arrays.items() if v.dtype.kind == "f" and v.size > 4)
        arrays[name] = arrays[name].copy()
        arrays[name].flat[0] = np.nan

    _rewrite(path, poison)
    with pytest.raises(ValueError, match="non-finite"):
        policy.load_model(path)


def test_item6_a_header_claiming_a_huge_capacity_fails_before_allocating(tmp_path, monkeypatch):
    from ladjax.policy import checkpoint

    path = _saved(tmp_path)

    def huge(arrays):
        key = next(k for k in arrays if arrays[k].dtype.kind in "SUV" or k.startswith("__"))
        header = json.loads(bytes(arrays[key]).decode())
        header["config"]["capacity"] = 20_000
        arrays[key] = np.frombuffer(json.dumps(header).encode(), np.uint8)

    _rewrite(path, huge)
    real_init = checkpoint.init

    def init_without_allocating(config, params=None):
        leaves = jax.tree_util.tree_leaves(params)
        assert all(isinstance(x, jax.core.Tracer) for x in leaves), "allocated a model"
        return real_init(config, params)

    monkeypatch.setattr(checkpoint, "init", init_without_allocating)
    with pytest.raises(ValueError, match="capacity|expected"):
        policy.load_model(path)
