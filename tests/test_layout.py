"""The mixtures' storage layout (``ladjax.mixture.Layout``): validation, backend defaults,
how the mixture and the LAD model take it, and configs and model files that carry it, those
of earlier versions (top-level ``route_copy``/``pack_experts`` keys) included."""

from __future__ import annotations

import dataclasses
import json
from unittest import mock

import jax
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ladjax import mixture, policy, sogp
from ladjax.data.npzfile import _HEADER
from ladjax.mixture import Layout, MixtureConfig
from ladjax.policy.experts import mixtures

CHOICE = st.sampled_from([None, True, False])
BACKEND = st.sampled_from(["cpu", "gpu", "tpu"])
LAYOUTS = [None] + [Layout(r, p) for r in (None, True, False) for p in (None, True, False)]


@given(field=st.sampled_from(["route_copy", "pack_experts"]))
def test_each_field_must_be_none_or_a_bool(field):
    for bad in (1, 0, "yes", np.bool_(True), 1.0):
        with pytest.raises(ValueError, match=rf"^{field}: expected None .* or a bool") as err:
            Layout(**{field: bad})
        assert "\n" not in str(err.value)


@given(route_copy=CHOICE, pack_experts=CHOICE, backend=BACKEND)
def test_resolved_fills_only_the_none_fields_with_the_backends_choice(
    route_copy, pack_experts, backend
):
    on_cpu = backend == "cpu"
    given_ = Layout(route_copy, pack_experts)
    with mock.patch.object(jax, "default_backend", return_value=backend):
        got = given_.resolved()
        assert mixture.default_route_copy() is on_cpu and mixture.default_pack_experts() is on_cpu
        config = MixtureConfig(2, layout=given_)
    assert got.route_copy is (on_cpu if route_copy is None else route_copy)
    assert got.pack_experts is (on_cpu if pack_experts is None else pack_experts)
    assert got.resolved() == got  # resolving twice changes nothing, on any backend
    assert config.layout == got  # a config holds its layout resolved
    assert hash(config) == hash(MixtureConfig(2, layout=got)) and config == MixtureConfig(
        2, layout=got
    )
    assert given_ == Layout(route_copy, pack_experts) and hash(given_) == hash(
        Layout(route_copy, pack_experts)
    )


def test_mixture_takes_a_layout_and_rejects_anything_else():
    learner = sogp.classifier(capacity=4, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=2, layout=Layout(route_copy=False, pack_experts=True))
    assert ome.config.layout == Layout(route_copy=False, pack_experts=True)
    state = ome.init(learner.params(lengthscale=1.0))
    assert state.route_basis.shape[-1] == 0 and isinstance(state.experts, mixture.Stacked)
    assert mixture.mixture(learner, k_max=2).config.layout == Layout().resolved()
    with pytest.raises(TypeError, match=r"^layout: expected a ladjax.mixture.Layout, got dict$"):
        mixture.mixture(learner, k_max=2, layout={"route_copy": False})
    with pytest.raises(TypeError, match="layout"):
        MixtureConfig(2, layout=None)


@pytest.mark.parametrize("layout", LAYOUTS, ids=str)
def test_lad_config_carries_its_layout_to_both_mixtures(layout):
    cfg = policy.LADConfig(k_max=3, capacity=4, layout=layout)
    assert hash(cfg) == hash(policy.LADConfig(k_max=3, capacity=4, layout=layout))
    want = (layout or Layout()).resolved()
    for m in mixtures(cfg):
        assert m.config.layout == want
    assert cfg.replace(layout=Layout(route_copy=True)).layout == Layout(route_copy=True)
    assert policy.LADConfig(layout=None).layout is None


def test_lad_config_rejects_a_layout_that_is_not_one():
    with pytest.raises(TypeError, match=r"^layout: expected None or a ladjax.mixture.Layout"):
        policy.LADConfig(layout={"route_copy": True})
    with pytest.raises(TypeError, match="layout"):
        policy.LADConfig(layout=True)


@pytest.mark.parametrize("layout", LAYOUTS, ids=str)
def test_config_dict_round_trips_the_layout_through_json(layout):
    cfg = policy.LADConfig(k_max=3, layout=layout, spawn_test="spread")
    d = json.loads(json.dumps(policy.config_to_dict(cfg)))
    want = None if layout is None else dataclasses.asdict(layout)
    assert d["layout"] == want and "route_copy" not in d and "pack_experts" not in d
    assert policy.config_from_dict(d) == cfg


def _old_style(cfg: policy.LADConfig, route_copy, pack_experts) -> dict:
    """``config_to_dict(cfg)`` as versions before ``Layout`` wrote it."""
    d = json.loads(json.dumps(policy.config_to_dict(cfg)))
    del d["layout"]
    d["route_copy"], d["pack_experts"] = route_copy, pack_experts
    return d


@given(route_copy=CHOICE, pack_experts=CHOICE)
def test_config_dicts_of_earlier_versions_load(route_copy, pack_experts):
    cfg = policy.LADConfig(k_max=3, capacity=4)
    got = policy.config_from_dict(_old_style(cfg, route_copy, pack_experts))
    if route_copy is None and pack_experts is None:
        assert got == cfg and got.layout is None  # the backend decides, as it did then
    else:
        assert got == cfg.replace(layout=Layout(route_copy, pack_experts))
    one = _old_style(cfg, route_copy, pack_experts)
    del one["pack_experts"]  # a dict from before pack_experts existed
    assert policy.config_from_dict(one).layout == (
        None if route_copy is None else Layout(route_copy=route_copy)
    )
    both = {**_old_style(cfg, route_copy, pack_experts), "layout": None}
    with pytest.raises(ValueError, match=r"^layout: given twice"):
        policy.config_from_dict(both)


@pytest.mark.parametrize(("route_copy", "pack_experts"), [(None, None), (False, True)])
def test_model_files_of_earlier_versions_load(tmp_path, route_copy, pack_experts):
    cfg = policy.LADConfig(k_max=3, capacity=4, tau=3, adapt=False)
    state = policy.init(cfg)
    path = tmp_path / "model.npz"
    policy.save_model(path, cfg, state)
    with np.load(path) as z:
        arrays = dict(z)
    header = json.loads(bytes(arrays[_HEADER]).decode())
    header["config"] = _old_style(cfg, route_copy, pack_experts)
    arrays[_HEADER] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    cfg2, state2 = policy.load_model(old)
    if route_copy is None and pack_experts is None:
        assert cfg2 == cfg
    else:
        assert cfg2 == cfg.replace(layout=Layout(route_copy, pack_experts))
        assert state2.when.route_basis.shape[-1] == 0
        assert isinstance(state2.when.experts, mixture.Stacked)
    # the routing copy is derived (not in the file) and follows the layout; the rest is equal
    state2 = mixture.unstacked(state2)
    state2 = state2._replace(
        when=state2.when._replace(route_basis=state.when.route_basis),
        how=state2.how._replace(route_basis=state.how.route_basis),
    )
    for a, b in zip(
        jax.tree.leaves(mixture.unstacked(state)), jax.tree.leaves(state2), strict=True
    ):
        np.testing.assert_array_equal(a, b)
