"""Recording sessions as MCAP, reading them back, importing logs, and replay: the one import
path for all of it (the code lives in one module per concept, re-exported here).

* :mod:`ladjax.io.mcap_write` - :class:`Recorder` (the topics of a recording, flushing);
* :mod:`ladjax.io.mcap_read` - :func:`read_recording`, :class:`Recording`,
  :func:`haptic_samples`;
* :mod:`ladjax.io.compile` - :func:`compile_demonstration` (a recording as demonstration
  arrays);
* :mod:`ladjax.io.importers` - :func:`import_can_log`, :func:`import_rosbag`;
* :mod:`ladjax.io.replay` - :func:`replay`, :func:`replay_lad`, :func:`recorded_model`;
* :mod:`ladjax.io.lad_model` and :mod:`ladjax.io.digest` - the recorded model's config as
  JSON and the learner state's digest.
"""

from __future__ import annotations

from ladjax.io.compile import compile_demonstration
from ladjax.io.digest import state_digest
from ladjax.io.importers import ROS_TOPICS, import_can_log, import_rosbag, laser_segments
from ladjax.io.lad_model import lad_config_from_json, lad_config_json
from ladjax.io.mcap_read import Recording, haptic_samples, read_recording
from ladjax.io.mcap_write import FORMAT_VERSION, PROFILE, SCHEMA_NAME, Recorder, encode_payload
from ladjax.io.replay import ReplayResult, learner_inputs, recorded_model, replay, replay_lad

__all__ = [
    "FORMAT_VERSION",
    "PROFILE",
    "ROS_TOPICS",
    "SCHEMA_NAME",
    "Recorder",
    "Recording",
    "ReplayResult",
    "compile_demonstration",
    "encode_payload",
    "haptic_samples",
    "import_can_log",
    "import_rosbag",
    "lad_config_from_json",
    "lad_config_json",
    "laser_segments",
    "learner_inputs",
    "read_recording",
    "recorded_model",
    "replay",
    "replay_lad",
    "state_digest",
]
