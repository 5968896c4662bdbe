"""Models, courses, assets and config validation of ladjax.sim (no rollouts)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from ladjax.sim import (  # noqa: E402
    SPECS,
    SimConfig,
    available_models,
    episode_params,
    model_path,
    randomized_params,
    write_models,
)
from ladjax.sim.assets import ENV_VAR, mjcf_dir  # noqa: E402
from ladjax.sim.course import Course, centreline, clearance, zone_kind  # noqa: E402
from ladjax.sim.wheelchair import LENGTH, WIDTH  # noqa: E402

COURSES = sorted(SPECS)


def _course(name: str) -> tuple[object, Course]:
    m = mujoco.MjModel.from_xml_path(str(model_path(f"course_{name}")))
    return m, Course.from_model(m, name)


def test_shipped_models_match_the_generator(tmp_path):
    written = write_models(tmp_path)
    assert {p.name for p in written} == {f"{m}.xml" for m in available_models()}
    for p in written:
        assert p.read_text() == (mjcf_dir() / p.name).read_text(), p.name


@pytest.mark.parametrize("name", ["wheelchair", *(f"course_{c}" for c in COURSES)])
def test_models_load_in_plain_mujoco_and_step(name):
    m = mujoco.MjModel.from_xml_path(str(model_path(name)))
    assert m.nmat >= 1  # mjx.ray fails on a model without a material
    d = mujoco.MjData(m)
    d.qvel[:] = [0.3, 0.0, 0.2]
    for _ in range(10):
        mujoco.mj_step(m, d)
    # kinematic drive: no forces, so the joint velocities set are integrated unchanged
    assert d.qpos[:2] == pytest.approx([0.3 * 10 * m.opt.timestep, 0.0], abs=1e-12)
    assert d.qpos[2] == pytest.approx(0.2 * 10 * m.opt.timestep, rel=1e-9)
    assert m.nq == 3 and m.opt.gravity.tolist() == [0.0, 0.0, 0.0]


# Geometry of the models (no timings): issue 6 asks for "few, large boxes" as walls, and the
# chair (half width WIDTH / 2) must keep this gap [m] from every wall on the centreline.
MAX_WALL_BOXES = 16
SIDE_GAP_M = 0.1


@pytest.mark.parametrize("name", COURSES)
def test_walls_are_boxes_and_the_laser_sees_only_walls(name):
    m, c = _course(name)
    world = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0]
    types = {int(m.geom_type[g]) for g in world if m.geom_group[g] == 0}
    assert types == {int(mujoco.mjtGeom.mjGEOM_BOX)}
    assert len(c.walls) <= MAX_WALL_BOXES
    chair = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    assert all(m.geom_group[g] != 0 for g in chair)


@pytest.mark.parametrize("name", COURSES)
def test_centreline_is_a_closed_ccw_loop_clear_of_walls(name):
    _, c = _course(name)
    line = c.line
    step = np.diff(np.concatenate([line.points, line.points[:1]]), axis=0)
    assert np.linalg.norm(step, axis=1).max() < 1.5 * line.ds  # continuous, closed
    assert np.sum(line.turn_angle) == pytest.approx(2 * math.pi, abs=1e-9)
    assert clearance(line.points, c.walls).min() >= WIDTH / 2 + SIDE_GAP_M
    assert LENGTH > WIDTH


def test_fig3a_zones():
    _, c = _course("fig3a")
    kinds = dict(zip(c.zone_names, c.zone_kinds, strict=True))
    assert [n for n, k in kinds.items() if k == "hard_right"] == ["R1", "R2"]
    assert [n for n, k in kinds.items() if k == "soft_right"] == ["S1"]
    assert sum(k == "left" for k in kinds.values()) >= 4
    hard = c.hard
    assert np.all(c.zone_before[hard] == 1.0) and np.all(c.zone_after[hard] == 1.0)


def test_fig3b_zones_soft_rights_between_r3_and_r4():
    _, c = _course("fig3b")
    kinds = dict(zip(c.zone_names, c.zone_kinds, strict=True))
    assert [n for n, k in kinds.items() if k == "hard_right"] == ["R1", "R2", "R3", "R4"]
    s = dict(zip(c.zone_names, c.zone_s, strict=True))
    soft = [n for n, k in kinds.items() if k == "soft_right"]
    assert soft and all(s["R3"] < s[n] < s["R4"] for n in soft)


@pytest.mark.parametrize("name", COURSES)
def test_zones_do_not_overlap(name):
    _, c = _course(name)
    length = c.line.length
    for i in range(c.n_zones):
        j = (i + 1) % c.n_zones
        gap = (c.zone_s[j] - c.zone_before[j]) - (c.zone_s[i] + c.zone_after[i])
        if j == 0:
            gap += length
        assert gap >= 0.0, (c.zone_names[i], c.zone_names[j], gap)


def test_zone_kind_thresholds():
    assert zone_kind(-90) == "hard_right"
    assert zone_kind(-61) == "hard_right"
    assert zone_kind(-59) == "soft_right"
    assert zone_kind(30) == "left"


def test_centreline_geometry_square():
    line = centreline([(0, 0), (2, 0), (2, 2), (0, 2)], [0.5] * 4, start_fraction=0.5)
    # perimeter of a 2 m square with 0.5 m fillets: 8 - 4 * (2 - pi/2) * 0.5
    assert line.length == pytest.approx(8 - 4 * (2 - math.pi / 2) * 0.5, rel=1e-9)
    assert line.points[0] == pytest.approx([1.0, 0.0])
    assert np.abs(line.curvature).max() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="radii"):
        centreline([(0, 0), (1, 0), (1, 1)], [2.0, 2.0, 2.0])


def test_assets_helper(tmp_path, monkeypatch):
    assert model_path("course_fig3a").is_file()
    assert model_path("wheelchair.xml").is_file()
    with pytest.raises(FileNotFoundError, match="available"):
        model_path("no_such_course")
    write_models(tmp_path)
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert mjcf_dir() == tmp_path


def test_config_validation():
    with pytest.raises(ValueError, match="n_substeps"):
        SimConfig(n_substeps=0)
    with pytest.raises(ValueError, match="accel_linear"):
        SimConfig(accel_linear=-1.0)
    with pytest.raises(ValueError, match="condition"):
        episode_params("sleepy")
    with pytest.raises(ValueError, match="clamp"):
        episode_params("impaired", clamp=-0.1)
    with pytest.raises(ValueError, match="onset"):
        episode_params("demonstrator", onset=(0.8, 0.2))
    with pytest.raises(ValueError, match="noise"):
        episode_params("demonstrator", noise=(0.1,))
    with pytest.raises(ValueError, match="n_episodes"):
        randomized_params(0, 0)
    with pytest.raises(ValueError, match="v_max_range"):
        randomized_params(0, 2, v_max_range=(0.7, 0.6))
    p = randomized_params(3, 5, "impaired")
    assert p.v_max.shape == (5,) and bool(p.impaired.all()) and not bool(p.demonstrator.any())
    assert SimConfig().timestep == pytest.approx(0.025)
    # drawn fields given as fixed values used to be dropped silently
    for field in ("v_max", "start_offset", "seed"):
        with pytest.raises(ValueError, match=rf"{field}: drawn per episode"):
            randomized_params(0, 3, **{field: 1})
    fixed = randomized_params(0, 3, v_max_range=(0.3, 0.3), start_offset_range=(1.0, 1.0))
    np.testing.assert_allclose(np.asarray(fixed.v_max), 0.3)
    np.testing.assert_allclose(np.asarray(fixed.start_offset), 1.0)
    # numpy ints are ints
    q = randomized_params(np.int64(3), np.int64(5), "impaired")
    np.testing.assert_array_equal(np.asarray(q.v_max), np.asarray(p.v_max))
    e1, e2 = episode_params(seed=np.int64(1)), episode_params(seed=1)
    np.testing.assert_array_equal(jax.random.key_data(e1.key), jax.random.key_data(e2.key))
    e3 = episode_params(seed=jax.random.key(1))
    np.testing.assert_array_equal(jax.random.key_data(e3.key), jax.random.key_data(e2.key))
    with pytest.raises(TypeError, match="seed"):
        episode_params(seed=1.5)
    for field in ("lookahead", "wall_margin", "safety_margin"):
        with pytest.raises(ValueError, match=field):
            SimConfig(**{field: float("nan")})
    with pytest.raises(ValueError, match="lookahead"):
        SimConfig(lookahead=-1.0)


@pytest.mark.filterwarnings("ignore")  # GLFW warns when there is no display
def test_offscreen_render_if_available(tmp_path):
    from ladjax.sim.plot import render_course

    try:
        render_course("fig3a", tmp_path / "r.png", width=160, height=120)
    except RuntimeError as err:  # no OpenGL context here (set MUJOCO_GL=egl)
        pytest.skip(str(err))
    img = __import__("matplotlib.pyplot", fromlist=["imread"]).imread(tmp_path / "r.png")
    assert img.shape[:2] == (120, 160) and img.std() > 0.01


def test_top_down_picture(tmp_path):
    pytest.importorskip("matplotlib")
    from ladjax.sim.plot import plot_course

    _, c = _course("fig3b")
    poses = np.concatenate([c.line.points, c.line.heading[:, None]], axis=1)
    plot_course(c, tmp_path / "p.png", poses, poses[:, 0] > 3.0)
    assert (tmp_path / "p.png").stat().st_size > 5000
