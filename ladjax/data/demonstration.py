"""Demonstration arrays: time-major, padded, with a mask and metadata.

A :class:`Demonstration` holds ``T`` steps of observations and labels at the learner's
sample rate (10 Hz by default), optionally with a leading batch axis ``B`` (several
demonstrations padded to a common length). ``mask[t]`` is true for real steps; masked steps
must be ignored by consumers. Padding after the last real step repeats it (so features stay
finite and plausible); a masked gap inside a drive (a recording's stale ticks) keeps its own
finite values. Because every demonstration of a batch has the same shape, ``lax.scan``
consumes any of them without recompiling.

Files: :func:`save_demonstrations` writes a versioned ``.npz``; :func:`load_demonstrations`
reads it back and fails with a clear error on a truncated or foreign file.
"""

from __future__ import annotations

import dataclasses
import operator
import os
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ladjax._compat import Tracer
from ladjax.data.npzfile import read_npz, write_npz
from ladjax.data.types import (
    AssistantState,
    EnvironmentState,
    Label,
    Observation,
    UserState,
    features,
)
from ladjax.data.validate import check_array, validate_label, validate_observation

FORMAT = "ladjax.demonstration"
FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class Demonstration:
    """Padded, time-major demonstration arrays (a pytree; ``metadata`` is static).

    Attributes:
        observation: :class:`Observation` with leaves ``(..., T, k)``.
        label: :class:`Label` with ``h``: ``(..., T)`` and ``a``: ``(..., T, 2)``.
        mask: ``(..., T)`` bool, true on real (not padded) steps.
        time: ``(..., T)`` seconds since the start of the demonstration.
        metadata: hashable tuple of ``(key, value)`` pairs (course, rate_hz, source, seed ...);
            use :attr:`meta` for a dict view.
    """

    observation: Observation
    label: Label
    mask: Bool[Array, "... T"]
    time: Float[Array, "... T"]
    metadata: tuple[tuple[str, Any], ...] = ()

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.metadata)

    @property
    def n_steps(self) -> int:
        """Padded length ``T``."""
        return int(self.mask.shape[-1])

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return tuple(self.mask.shape[:-1])

    def inputs(self) -> Float[Array, "... T d"]:
        """The learner's input vectors ``u_t`` (see :func:`ladjax.data.features`)."""
        return features(self.observation)

    def __getitem__(self, idx) -> Demonstration:
        """Index the leading batch axis (``demo[i]`` is demonstration ``i``)."""
        if not self.batch_shape:
            raise IndexError("this Demonstration has no batch axis to index")
        return jax.tree_util.tree_map(lambda x: x[idx], self)


jax.tree_util.register_dataclass(
    Demonstration,
    data_fields=["observation", "label", "mask", "time"],
    meta_fields=["metadata"],
)


def _frozen_value(key: str, v):
    """A hashable, JSON-stable form of one metadata value: lists (at any depth) become
    tuples, numpy scalars Python scalars."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, list | tuple):
        return tuple(_frozen_value(key, x) for x in v)
    try:
        hash(v)
    except TypeError as err:
        raise TypeError(f"metadata[{key!r}]: value must be hashable (str, number, tuple)") from err
    return v


def _freeze(metadata: Mapping[str, Any] | None) -> tuple[tuple[str, Any], ...]:
    if metadata is None:
        return ()
    if not isinstance(metadata, Mapping):
        raise TypeError(f"metadata: expected a mapping, got {type(metadata).__name__}")
    for k in metadata:
        if not isinstance(k, str):
            raise TypeError(f"metadata: keys must be str, got {type(k).__name__} ({k!r})")
    return tuple((k, _frozen_value(k, v)) for k, v in sorted(metadata.items()))


def demonstration(
    observation: Observation,
    label: Label,
    *,
    time=None,
    mask=None,
    rate_hz: float = 10.0,
    metadata: Mapping[str, Any] | None = None,
) -> Demonstration:
    """Build a validated :class:`Demonstration` of one or a batch of recordings.

    Args:
        observation: leaves ``(..., T, k)``.
        label: ``h``: ``(..., T)``, ``a``: ``(..., T, 2)``.
        time: ``(..., T)`` seconds; default ``t / rate_hz``.
        mask: ``(..., T)`` bool; default all true.
        rate_hz: sample rate used for the default time axis and stored in the metadata.
        metadata: str-keyed hashable values (course name, seed, source file ...).
    """
    obs = validate_observation(observation)
    lead = obs.user.velocity.shape[:-1]
    if len(lead) < 1:
        raise ValueError("observation: expected a time axis, leaves of shape (..., T, k)")
    lab = validate_label(label, batch_shape=lead)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz: must be finite and > 0 [Hz], got {rate_hz!r}")
    if time is None:
        time = np.broadcast_to(np.arange(lead[-1]) / rate_hz, lead)
    time = check_array("time", time, (), units="[s]")
    if time.shape != lead:
        raise ValueError(f"time: expected shape {lead} [s], got {time.shape}")
    if mask is None:
        mask = np.ones(lead, bool)
    mask = check_array("mask", mask, (), kind="bool")
    if mask.shape != lead:
        raise ValueError(f"mask: expected shape {lead} (bool), got {mask.shape}")
    h = lab.h
    if not any(isinstance(x, Tracer) for x in (h, mask, time)):
        h_np = np.asarray(h)
        _check_values(h_np, np.asarray(mask), np.asarray(time))
        h = jax.device_put(h_np != 0)
    else:  # under a trace nothing can be refused: a step whose flag is NaN is masked out
        labelled = jnp.isfinite(h.astype(float))
        h, mask = (h != 0) & labelled, mask.astype(bool) & labelled
    meta = dict(metadata or {})
    meta.setdefault("rate_hz", float(rate_hz))
    return Demonstration(
        observation=obs,
        label=Label(h=h, a=lab.a),  # bool on both paths above
        mask=mask.astype(bool),
        time=time,
        metadata=_freeze(meta),
    )


def _check_values(h: np.ndarray, mask: np.ndarray, time: np.ndarray) -> None:
    """Values that shapes cannot catch: flags that are not 0/1, a time axis that is not
    finite and non-decreasing."""
    if h.size and not np.all((h == 0) | (h == 1)):
        bad = h[~((h == 0) | (h == 1))]
        raise ValueError(
            f"label.h: expected 0/1 (the assist flag), got {bad.flat[0].item()!r}; a "
            "demonstration step has a label, so mask an unlabelled step out instead"
        )
    if mask.size and not np.all((mask == 0) | (mask == 1)):
        raise ValueError("mask: expected 0/1 (bool) values")
    if not np.all(np.isfinite(time)):
        raise ValueError("time: expected finite times [s]")
    if time.shape[-1] > 1 and np.any(np.diff(time, axis=-1) < 0):
        raise ValueError("time: expected non-decreasing times along T [s]")


def pad_to(demo: Demonstration, length: int) -> Demonstration:
    """Pad a single (unbatched) demonstration to ``length`` steps.

    Steps up to the last real one are kept as they are, masked gaps included (a recording
    compiled with stale ticks masked out has them); the steps after it repeat it, masked and
    with ``h`` false.
    """
    return jax.device_put(_pad_host(demo, length))


def _pad_host(demo: Demonstration, length: int) -> Demonstration:
    """:func:`pad_to` in numpy (leaves are numpy arrays): eager ``jnp`` indexing, and even
    ``jnp.asarray``, compiles small programs for every new length (about 0.7 s a
    demonstration on a CPU); numpy and one ``device_put`` compile nothing."""
    if demo.batch_shape:
        raise ValueError("pad_to: expected an unbatched Demonstration (mask of shape (T,))")
    try:
        length = operator.index(length)
    except TypeError as err:
        raise TypeError(f"length: expected an int number of steps, got {length!r}") from err
    t = demo.n_steps
    if length < t:
        raise ValueError(f"length: must be >= the demonstration's {t} steps, got {length}")
    if t == 0 and length > 0:
        raise ValueError("demo: has no steps to pad from (T = 0)")
    real = np.flatnonzero(np.asarray(demo.mask))
    last = int(real[-1]) if real.size else 0
    idx = np.minimum(np.arange(length), last)
    padded = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], demo)
    mask = padded.mask & (np.arange(length) <= last)
    return dataclasses.replace(
        padded, mask=mask, label=padded.label._replace(h=padded.label.h & mask)
    )


def stack_demonstrations(
    demos: Sequence[Demonstration], length: int | None = None
) -> Demonstration:
    """Pad unbatched demonstrations to a common length and stack them: leaves ``(B, T, ...)``.

    Metadata of the result keeps the keys whose values agree, plus ``n_steps_each``.
    """
    if not demos:
        raise ValueError("demos: expected at least one Demonstration")
    if len({jax.tree_util.tree_structure(dataclasses.replace(d, metadata=())) for d in demos}) != 1:
        raise ValueError(
            "demos: all demonstrations must have the same fields (assistant state or not)"
        )
    rates = {d.meta.get("rate_hz") for d in demos}
    if len(rates) > 1:
        raise ValueError(
            f"demos: sample rates differ ({sorted(rates, key=str)} Hz); resample them to one "
            "rate before stacking"
        )
    n_real = [int(np.asarray(d.mask).sum()) for d in demos]
    length = max(d.n_steps for d in demos) if length is None else length
    padded = [_pad_host(dataclasses.replace(d, metadata=()), length) for d in demos]
    stacked = jax.device_put(jax.tree_util.tree_map(lambda *xs: np.stack(xs), *padded))
    common = dict(demos[0].metadata)
    for d in demos[1:]:
        m = d.meta
        common = {k: v for k, v in common.items() if k in m and m[k] == v}
    common["n_steps_each"] = tuple(n_real)
    return dataclasses.replace(stacked, metadata=_freeze(common))


def save_demonstrations(path: str | os.PathLike, demo: Demonstration) -> None:
    """Write a demonstration (batched or not) to a versioned ``.npz`` file, atomically."""
    arrays = {
        "user.velocity": demo.observation.user.velocity,
        "user.command": demo.observation.user.command,
        "environment.laser": demo.observation.environment.laser,
        "label.h": demo.label.h,
        "label.a": demo.label.a,
        "mask": demo.mask,
        "time": demo.time,
    }
    if demo.observation.assistant is not None:
        arrays["assistant.command"] = demo.observation.assistant.command
    header = {"format": FORMAT, "version": FORMAT_VERSION, "metadata": demo.meta}
    write_npz(path, header, arrays)


def load_demonstrations(path: str | os.PathLike) -> Demonstration:
    """Read a file written by :func:`save_demonstrations`.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: if the file is truncated, not a ladjax demonstration, or of a newer version.
    """
    header, data = read_npz(path, FORMAT, FORMAT_VERSION, "demonstration")
    required = [
        "user.velocity",
        "user.command",
        "environment.laser",
        "label.h",
        "label.a",
        "mask",
        "time",
    ]
    missing = [k for k in required if k not in data]
    if missing:
        raise ValueError(f"{path}: demonstration file lacks arrays {missing}")
    obs = Observation(
        user=UserState(data["user.velocity"], data["user.command"]),
        environment=EnvironmentState(data["environment.laser"]),
        assistant=AssistantState(data["assistant.command"])
        if "assistant.command" in data
        else None,
    )
    meta = header.get("metadata", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: corrupt header (metadata is not a JSON object)")
    try:
        return demonstration(
            obs,
            Label(h=data["label.h"], a=data["label.a"]),
            time=data["time"],
            mask=data["mask"],
            rate_hz=float(meta.get("rate_hz", 10.0)),
            metadata=meta,
        )
    except (TypeError, ValueError, AttributeError) as err:
        raise ValueError(f"{path}: not a consistent demonstration file: {err}") from err
