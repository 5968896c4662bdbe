"""The MJX wheelchair-on-track environment: pure ``reset`` / ``step`` over fixed-shape pytrees.

One control step (0.1 s, the learner's 10 Hz) does, in order:

1. read the laser from the current pose (the pose in ``qpos``, so rays and pose agree);
2. the autonomous driver computes its desired command ``d_t`` (:mod:`ladjax.sim.driver`);
3. the impairment turns it into the user's command ``u_t`` (right turns limited);
4. the observation ``x_t = (v_t, u_t, laser_t)`` is formed;
5. the scripted demonstrator and/or an ``assist`` policy hook may take over (``h_t, a_t``).
   The demonstrator acts only in hard-right-turn zones (1.0 m before to 1.0 m after the
   apex of a right turn sharper than 60 degrees): once the user starts turning right there,
   it waits its reaction delay (uniform 0.2-0.8 s) and then commands what the unimpaired
   driver wants plus noise (0.03 m/s, 0.05 rad/s) to the zone's end. Soft right turns, left
   turns and straights are never assisted;
6. the safety layer caps the executed forward speed near walls;
7. ``n_substeps`` physics steps: the drive rate-limits the chair's velocity towards the
   command (acceleration limits, so the measured velocity lags the command), sets the
   planar joint velocities and calls ``mjx.step``;
8. localisation on the centreline, lap timing with checkpoints, collision counting.

The environment object (:class:`WheelchairEnv`) holds only constants (the MJX model, the
sampled course, the static config); every function is pure and jit/vmap/scan-friendly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ladjax.data.types import EnvironmentState, Label, Observation, UserState
from ladjax.sim import driver as drv
from ladjax.sim import wheelchair
from ladjax.sim.config import EpisodeParams, SimConfig
from ladjax.sim.course import Course

_WARP_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def import_mjx():
    """``mujoco.mjx``, imported without the notices MJX prints when the optional NVIDIA Warp
    backend is not installed (ladjax runs MJX's JAX backend); anything else it prints
    passes through."""
    if "mujoco.mjx" not in sys.modules:
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                from mujoco import mjx
        finally:  # also when the import fails: what it printed may say why
            for line in out.getvalue().splitlines():
                if not line.startswith(_WARP_NOTICES):
                    print(line)
    from mujoco import mjx

    return mjx


AssistFn = Callable[[Any, Observation], tuple[Any, Bool[Array, ""], Float[Array, "2"]]]
"""An assist policy hook: ``assist(policy_state, obs) -> (policy_state, flag, command)``.

``obs`` is the :class:`~ladjax.data.Observation` of the current step (unbatched; the
rollout vmaps over episodes), ``flag`` a bool scalar (take over) and ``command`` the
``(2,)`` assistive ``(a_x [m/s], a_theta [rad/s])``. Must be a pure JAX function."""


class SimState(NamedTuple):
    """The environment state of one episode (add a leading ``B`` axis for a batch).

    Attributes:
        data: the ``mjx.Data`` (pose in ``qpos = (x [m], y [m], yaw [rad])``).
        velocity: ``(2,)`` the chair's measured ``(v_x [m/s], v_theta [rad/s])``.
        index: ``()`` int, nearest centreline sample.
        progress: ``()`` arc length driven past the start line [m] (negative before it).
        time: ``()`` seconds since reset.
        step: ``()`` int, control steps since reset.
        lap_cross: ``(max_laps + 1,)`` time [s] the chair crossed the line for the k-th time
            after completing the checkpoints (NaN until it has).
        checkpoints: ``()`` int, checkpoints (quarter laps) passed in order.
        zone_time: ``(Z,)`` time since the user started turning right during the current
            visit of each zone [s] (0 until then).
        zone_visits: ``(Z,)`` int, entries into each zone.
        in_zone: ``(Z,)`` bool, inside each zone at the last step.
        zone_armed: ``(Z,)`` bool, the user has turned right during this visit.
        onsets: ``(max_laps + 1, Z)`` the demonstrator's reaction delay for each visit [s].
        in_collision: ``()`` bool, the footprint overlaps a wall.
        collisions: ``()`` int, collision onsets.
        collision_steps: ``()`` int, steps spent in collision.
        assist_steps: ``()`` int, steps on which someone took over.
        params: the episode's :class:`EpisodeParams`.
    """

    data: Any
    velocity: Float[Array, 2]
    index: Int[Array, ""]
    progress: Float[Array, ""]
    time: Float[Array, ""]
    step: Int[Array, ""]
    lap_cross: Float[Array, " K"]
    checkpoints: Int[Array, ""]
    zone_time: Float[Array, " Z"]
    zone_visits: Int[Array, " Z"]
    in_zone: Bool[Array, " Z"]
    zone_armed: Bool[Array, " Z"]
    onsets: Float[Array, "K Z"]
    in_collision: Bool[Array, ""]
    collisions: Int[Array, ""]
    collision_steps: Int[Array, ""]
    assist_steps: Int[Array, ""]
    params: EpisodeParams


class StepRecord(NamedTuple):
    """What one control step records (leaves gain ``(..., T)`` axes in a rollout).

    Attributes:
        observation: the :class:`~ladjax.data.Observation` ``x_t`` the learner sees.
        label: :class:`~ladjax.data.Label` ``(h_t, a_t)``: whether someone took over, and
            the assistive command (zeros where ``h_t`` is false).
        pose: ``(3,)`` ``(x [m], y [m], yaw [rad])`` at the start of the step.
        desired: ``(2,)`` the driver's unimpaired desired command.
        executed: ``(2,)`` the command sent to the drive after the safety layer.
        demonstrator_h: ``()`` bool, whether the scripted demonstrator *would* take over.
        zone: ``()`` int, index of the turn zone the chair is in (``-1``: none).
        progress: ``()`` arc length past the start line [m].
        in_collision: ``()`` bool, after the step.
    """

    observation: Observation
    label: Label
    pose: Float[Array, 3]
    desired: Float[Array, 2]
    executed: Float[Array, 2]
    demonstrator_h: Bool[Array, ""]
    zone: Int[Array, ""]
    progress: Float[Array, ""]
    in_collision: Bool[Array, ""]


def load_course_model(course: str):
    """``(mujoco.MjModel, Course)`` for a shipped course name or an MJCF path."""
    import mujoco

    from ladjax.sim.assets import model_path

    if os.path.sep in course or course.endswith(".xml"):
        path = course
        name = os.path.splitext(os.path.basename(course))[0].removeprefix("course_")
    else:
        path = model_path(f"course_{course}")
        name = course
    model = mujoco.MjModel.from_xml_path(str(path))
    return model, Course.from_model(model, name)


@dataclasses.dataclass(frozen=True, eq=False)
class WheelchairEnv:
    """The environment constants (hashed by identity: a static argument under ``jit``).

    Build with :meth:`make`. Attributes: ``config`` (:class:`SimConfig`), ``course``
    (:class:`Course`), ``mj_model`` (the MuJoCo model, CPU), ``model`` (the MJX model),
    ``chair_body`` (body id), ``laser_offset`` ``(15, 2)`` and ``laser_dir`` ``(15, 2)``
    (laser origins and unit directions in the chair frame, read from the model's sites),
    ``laser_z`` [m], ``template`` (an ``mjx.Data`` after ``mjx.forward`` at the origin).
    """

    config: SimConfig
    course: Course
    mj_model: Any
    model: Any
    chair_body: int
    laser_offset: np.ndarray
    laser_dir: np.ndarray
    laser_z: float
    template: Any

    @classmethod
    def make(cls, config: SimConfig | None = None, **overrides) -> WheelchairEnv:
        """Load the course model and build the MJX model (``impl="jax"``)."""
        import mujoco

        mjx = import_mjx()

        config = config or SimConfig()
        if overrides:
            config = dataclasses.replace(config, **overrides)
        mj_model, course = load_course_model(config.course)
        mj_model.opt.timestep = config.timestep
        chair = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "chair")
        if chair < 0:
            raise ValueError(f"course {config.course!r}: the model has no body named 'chair'")
        if mj_model.nq != 3 or mj_model.nv != 3:
            raise ValueError(
                f"course {config.course!r}: expected the chair's 3 planar joints "
                f"(nq = nv = 3), got nq={mj_model.nq}, nv={mj_model.nv}"
            )
        sites = [
            mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, f"laser_{j:02d}")
            for j in range(drv.N_LASER)
        ]
        if min(sites) < 0:
            raise ValueError(f"course {config.course!r}: missing laser_00..laser_14 sites")
        d = mujoco.MjData(mj_model)
        mujoco.mj_forward(mj_model, d)  # chair at the origin, yaw 0: world = chair frame
        pos = np.array([d.site_xpos[s] for s in sites])
        zax = np.array([d.site_xmat[s].reshape(3, 3)[:, 2] for s in sites])
        if np.any(np.abs(zax[:, 2]) > 1e-6):
            raise ValueError("laser sites: their +z axes must be horizontal")
        model = mjx.put_model(mj_model, impl="jax")
        # jitted: op by op, MJX's forward compiles hundreds of tiny programs (11 s on the
        # project's CPU against 2.3 s for one program; the result is the same, bit for bit)
        template = jax.jit(mjx.forward)(model, mjx.make_data(model, impl="jax"))
        return cls(
            config=config,
            course=course,
            mj_model=mj_model,
            model=model,
            chair_body=int(chair),
            laser_offset=pos[:, :2],
            laser_dir=zax[:, :2] / np.linalg.norm(zax[:, :2], axis=1, keepdims=True),
            laser_z=float(pos[0, 2]),
            template=template,
        )

    # ------------------------------------------------------------------ sensing

    def laser_rays(self, pose: Float[Array, 3]) -> tuple[Array, Array]:
        """World-frame laser origins ``(15, 3)`` and unit directions ``(15, 3)`` at ``pose``."""
        x, y, th = pose[0], pose[1], pose[2]
        c, s = jnp.cos(th), jnp.sin(th)
        off = jnp.asarray(self.laser_offset, pose.dtype)
        dr = jnp.asarray(self.laser_dir, pose.dtype)
        ox = x + c * off[:, 0] - s * off[:, 1]
        oy = y + s * off[:, 0] + c * off[:, 1]
        dx = c * dr[:, 0] - s * dr[:, 1]
        dy = s * dr[:, 0] + c * dr[:, 1]
        z = jnp.full_like(ox, self.laser_z)
        return jnp.stack([ox, oy, z], -1), jnp.stack([dx, dy, jnp.zeros_like(dx)], -1)

    def laser(self, data, pose: Float[Array, 3]) -> Float[Array, 15]:
        """Laser ranges [m] at ``pose`` (``mjx.ray`` on the walls; no return -> max range)."""
        mjx = import_mjx()

        pnt, vec = self.laser_rays(pose)
        group = (1, 0, 0, 0, 0, 0)  # walls only (floor: group 2, chair: group 1)

        def one(p, v):
            dist, _ = mjx.ray(self.model, data, p, v, group, True, self.chair_body)
            return dist

        dist = jax.vmap(one)(pnt, vec)
        rmax = wheelchair.LASER_MAX_RANGE
        return jnp.where(dist < 0, rmax, jnp.minimum(dist, rmax)).astype(jnp.float32)

    # ------------------------------------------------------------------ reset / step

    def reset(self, params: EpisodeParams) -> SimState:
        """The state of one episode at rest, ``start_offset`` behind the start line.

        ``params`` is unbatched (``jax.vmap`` this for a batch).
        """
        cfg, line = self.config, self.course.line
        n = len(line.s)
        pts = jnp.asarray(line.points, jnp.float32)
        head = jnp.asarray(line.heading, jnp.float32)
        back = params.start_offset / line.ds
        i0 = jnp.floor(back).astype(jnp.int32)
        frac = back - i0
        ia = (-i0) % n
        ib = (-i0 - 1) % n
        p = pts[ia] * (1 - frac) + pts[ib] * frac
        th = head[ia]
        qpos = jnp.stack([p[0], p[1], th]).astype(self.template.qpos.dtype)
        data = self.template.replace(qpos=qpos, qvel=jnp.zeros_like(self.template.qvel))
        k = cfg.max_laps + 1
        z = self.course.n_zones
        k_on, _ = jax.random.split(params.key)
        u = jax.random.uniform(k_on, (k, z))
        onsets = params.onset_low + (params.onset_high - params.onset_low) * u
        idx = drv.localise(self, pts, p, ia)
        return SimState(
            data=data,
            velocity=jnp.zeros(2, jnp.float32),
            index=idx,
            progress=-params.start_offset.astype(jnp.float32),
            time=jnp.zeros((), jnp.float32),
            step=jnp.zeros((), jnp.int32),
            # a chair that starts on the line has crossed it at t = 0 (progress is -0.0, so
            # the step's `progress < line` test would never see that crossing)
            lap_cross=jnp.full((k,), jnp.nan, jnp.float32)
            .at[0]
            .set(jnp.where(params.start_offset <= 0.0, 0.0, jnp.nan)),
            checkpoints=jnp.zeros((), jnp.int32),
            zone_time=jnp.zeros((z,), jnp.float32),
            zone_visits=jnp.zeros((z,), jnp.int32),
            in_zone=jnp.zeros((z,), bool),
            zone_armed=jnp.zeros((z,), bool),
            onsets=onsets.astype(jnp.float32),
            in_collision=jnp.zeros((), bool),
            collisions=jnp.zeros((), jnp.int32),
            collision_steps=jnp.zeros((), jnp.int32),
            assist_steps=jnp.zeros((), jnp.int32),
            params=params,
        )

    def pose(self, state: SimState) -> Float[Array, 3]:
        """``(x, y, yaw)`` from ``qpos`` (the integrated pose)."""
        return state.data.qpos[:3].astype(jnp.float32)

    def step(
        self,
        state: SimState,
        assist: AssistFn | None = None,
        assist_state: Any = None,
    ) -> tuple[SimState, Any, StepRecord]:
        """Advance one episode by one control step (unbatched; ``jax.vmap`` for a batch).

        Args:
            state: the current :class:`SimState`.
            assist: optional policy hook (see :data:`AssistFn`); a Python callable, so it is
                part of the traced program, not a traced value.
            assist_state: the hook's state (any pytree; ``None`` without a hook).

        Returns:
            ``(state, assist_state, record)``.
        """
        mjx = import_mjx()

        cfg, course, params = self.config, self.course, state.params
        dt = cfg.control_dt
        pose = self.pose(state)
        laser = self.laser(state.data, pose)
        desired = drv.driver_command(self, state.index, pose, state.velocity, laser, params)
        desired = desired.astype(jnp.float32)
        user = drv.impair(desired, params.clamp, params.impaired).astype(jnp.float32)
        obs = Observation(
            user=UserState(velocity=state.velocity, command=user),
            environment=EnvironmentState(laser=laser),
        )
        # -- the scripted demonstrator
        # It watches the user's command: in a hard-turn zone, once the user starts turning
        # right it reacts after the visit's onset delay and keeps control to the zone's end.
        in_zone, zone = drv.zones(self, state.progress)
        entered = in_zone & ~state.in_zone
        visits = state.zone_visits + entered.astype(jnp.int32)
        visit = jnp.clip(visits - 1, 0, cfg.max_laps)
        onset = jnp.take_along_axis(state.onsets, visit[None, :], axis=0)[0]
        hard = jnp.asarray(course.hard)
        armed = in_zone & (state.zone_armed | (user[1] < -drv.RIGHT_TURN_NOTICE))
        demo_h = jnp.any(armed & hard & (state.zone_time >= onset - 1e-6))
        k_noise = jax.random.fold_in(jax.random.split(params.key)[1], state.step)
        noise = jax.random.normal(k_noise, (2,), jnp.float32)
        demo_a = (desired + params.noise * noise).astype(jnp.float32)
        demo_on = demo_h & params.demonstrator
        cmd = jnp.where(demo_on, demo_a, user)
        h = demo_on
        a = jnp.where(demo_on, demo_a, 0.0)
        if assist is not None:
            assist_state, flag, acmd = assist(assist_state, obs)
            if jnp.shape(flag) not in ((), (1,)) or jnp.shape(acmd) != (2,):
                raise ValueError(
                    "assist: the hook must return (state, flag of shape (), command of shape "
                    f"(2,) (a_x [m/s], a_theta [rad/s])), got flag {jnp.shape(flag)}, "
                    f"command {jnp.shape(acmd)}"
                )
            flag = jnp.asarray(flag, bool).reshape(())
            acmd = jnp.asarray(acmd, jnp.float32).reshape(2)
            cmd = jnp.where(flag, acmd, cmd)
            a = jnp.where(flag, acmd, a)
            h = h | flag
        executed = drv.safety(self, cmd, laser).astype(jnp.float32)
        # -- physics
        a_lin = cfg.accel_linear * cfg.timestep
        a_ang = cfg.accel_angular * cfg.timestep
        limit = jnp.array([a_lin, a_ang], jnp.float32)

        def substep(carry, _):
            data, vel = carry
            vel = vel + jnp.clip(executed - vel, -limit, limit)
            th = data.qpos[2]
            qvel = jnp.stack([vel[0] * jnp.cos(th), vel[0] * jnp.sin(th), vel[1]])
            data = mjx.step(self.model, data.replace(qvel=qvel.astype(data.qvel.dtype)))
            return (data, vel), None

        (data, vel), _ = jax.lax.scan(
            substep, (state.data, state.velocity), None, length=cfg.n_substeps, unroll=True
        )
        # -- bookkeeping
        new_pose = data.qpos[:3].astype(jnp.float32)
        idx = drv.localise(
            self, jnp.asarray(course.line.points, jnp.float32), new_pose[:2], state.index
        )
        n = len(course.line.s)
        di = (idx - state.index + n // 2) % n - n // 2
        progress = state.progress + di.astype(jnp.float32) * course.line.ds
        length = course.line.length
        # checkpoints at quarter laps, in order; a lap counts once its three checkpoints passed
        marks = state.checkpoints + 1
        passed = progress >= marks.astype(jnp.float32) * (length / 4.0)
        checkpoints = jnp.where(passed, marks, state.checkpoints)
        k = jnp.arange(cfg.max_laps + 1)
        line_at = k.astype(jnp.float32) * length
        crossing = (
            (state.progress < line_at)
            & (progress >= line_at)
            & jnp.isnan(state.lap_cross)
            & (checkpoints >= 4 * k)
        )
        frac = (line_at - state.progress) / jnp.maximum(progress - state.progress, 1e-9)
        lap_cross = jnp.where(crossing, state.time + dt * frac, state.lap_cross)
        collide = drv.footprint_hits(self, new_pose)
        zone_time = jnp.where(armed, state.zone_time + dt, 0.0)
        new_state = state._replace(
            data=data,
            velocity=vel,
            index=idx,
            progress=progress,
            time=state.time + dt,
            step=state.step + 1,
            lap_cross=lap_cross,
            checkpoints=checkpoints,
            zone_time=zone_time,
            zone_visits=visits,
            in_zone=in_zone,
            zone_armed=armed,
            in_collision=collide,
            collisions=state.collisions + (collide & ~state.in_collision).astype(jnp.int32),
            collision_steps=state.collision_steps + collide.astype(jnp.int32),
            assist_steps=state.assist_steps + h.astype(jnp.int32),
        )
        record = StepRecord(
            observation=obs,
            label=Label(h=h, a=a),
            pose=pose,
            desired=desired,
            executed=executed,
            demonstrator_h=demo_h,
            zone=zone,
            progress=state.progress,
            in_collision=collide,
        )
        return new_state, assist_state, record


_ENVS: dict[tuple[SimConfig, tuple], WheelchairEnv] = {}


def cached_env(config: SimConfig | None = None, **overrides) -> WheelchairEnv:
    """Like :meth:`WheelchairEnv.make`, but returns the same object for the same config, so
    jitted rollouts (keyed by the environment's identity) compile once per process."""
    config = config or SimConfig()
    if overrides:
        config = dataclasses.replace(config, **overrides)
    key = (config, ())
    if key not in _ENVS:
        _ENVS[key] = WheelchairEnv.make(config)
    return _ENVS[key]
