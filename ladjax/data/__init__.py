"""Observation and label pytrees, demonstration arrays, validation and the window buffer."""

from ladjax.data.demonstration import (
    Demonstration,
    demonstration,
    load_demonstrations,
    pad_to,
    save_demonstrations,
    stack_demonstrations,
)
from ladjax.data.synthetic import assistance_task, delay_embedding, mackey_glass
from ladjax.data.types import (
    N_LASER,
    AssistantState,
    EnvironmentState,
    Label,
    Observation,
    UserState,
    feature_dim,
    feature_names,
    features,
    group_lengthscales,
)
from ladjax.data.validate import (
    check_array,
    label_vector,
    observation,
    observation_vector,
    validate_label,
    validate_observation,
)
from ladjax.data.window import Window, WindowState, window_init, window_push, windows_of

__all__ = [
    "N_LASER",
    "AssistantState",
    "Demonstration",
    "EnvironmentState",
    "Label",
    "Observation",
    "UserState",
    "Window",
    "WindowState",
    "assistance_task",
    "check_array",
    "delay_embedding",
    "demonstration",
    "feature_dim",
    "feature_names",
    "features",
    "group_lengthscales",
    "label_vector",
    "load_demonstrations",
    "mackey_glass",
    "observation",
    "observation_vector",
    "pad_to",
    "save_demonstrations",
    "stack_demonstrations",
    "validate_label",
    "validate_observation",
    "window_init",
    "window_push",
    "windows_of",
]
