"""MJX wheelchair-on-track simulator (paper §5): courses, laser, driver, impairment,
scripted demonstrator, batched demonstrations.

Needs the ``[sim]`` extra (mujoco, mujoco-mjx). Typical use::

    from ladjax.sim import WheelchairEnv, randomized_params, batched_rollout, to_demonstration

    env = WheelchairEnv.make(course="fig3a")
    params = randomized_params(seed, n_episodes=20, condition="demonstrator")
    result = batched_rollout(env, params, n_steps=700)        # 70 s at 10 Hz
    demo = to_demonstration(env, result, "demonstrator")       # ladjax.data arrays

Conventions: SI units, REP-103 (x forward, y left, ``u_theta < 0`` a right turn); the
learner's 10 Hz control step runs ``SimConfig.n_substeps`` (default 4, timestep 0.025 s)
physics steps.
"""

from ladjax.sim.assets import available_models, mjcf_dir, model_path
from ladjax.sim.config import (
    CONDITIONS,
    EpisodeParams,
    SimConfig,
    condition_flags,
    episode_params,
    randomized_params,
)
from ladjax.sim.course import Course, CourseSpec, centreline, zone_kind
from ladjax.sim.courses import SPECS, write_models
from ladjax.sim.env import (
    AssistFn,
    SimState,
    StepRecord,
    WheelchairEnv,
    cached_env,
    load_course_model,
)
from ladjax.sim.rollout import (
    Rollout,
    batched_rollout,
    finish_time,
    lap_times,
    load_rollout,
    rollout,
    save_rollout,
    to_demonstration,
)

__all__ = [
    "CONDITIONS",
    "SPECS",
    "AssistFn",
    "Course",
    "CourseSpec",
    "EpisodeParams",
    "Rollout",
    "SimConfig",
    "SimState",
    "StepRecord",
    "WheelchairEnv",
    "available_models",
    "batched_rollout",
    "cached_env",
    "centreline",
    "condition_flags",
    "episode_params",
    "finish_time",
    "lap_times",
    "load_course_model",
    "load_rollout",
    "mjcf_dir",
    "model_path",
    "randomized_params",
    "rollout",
    "save_rollout",
    "to_demonstration",
    "write_models",
    "zone_kind",
]
