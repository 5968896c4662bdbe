"""Save and load a LAD model (its static config and its state) as a versioned ``.npz`` file.

The file holds a JSON header (format name, version, the :class:`LADConfig`, the dtype, the
ladjax version) and every state leaf as an array named by its pytree path, except the mixtures'
``route_basis`` (a slot-last copy of the experts' bases that loading re-derives, so a file
cannot carry one out of step with its experts). Loading rebuilds
the state's structure from the config and checks every leaf's name, shape and dtype, so a
file from a different config, a truncated file or a foreign file fails with a clear error
instead of producing a model that silently predicts something else. Writing goes through a
temporary file and an atomic rename, so an interrupted save never leaves a half-written model.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np

from ladjax import __version__
from ladjax.data.npzfile import read_npz, write_npz
from ladjax.mixture import Layout, unstacked
from ladjax.policy.config import ExpertDefaults, LADConfig
from ladjax.policy.experts import mixtures
from ladjax.policy.model import LADState, init
from ladjax.sogp.sngd import SNGD

FORMAT = "ladjax.policy.model"
FORMAT_VERSION = 1


_OLD_LAYOUT = ("route_copy", "pack_experts")  # top-level keys before ``layout`` held them


def config_to_dict(config: LADConfig) -> dict:
    """A JSON-ready dict of ``config`` (nested ``when``/``how``/``sngd``/``layout`` included;
    ``layout`` is ``None`` where the config leaves it to the backend)."""
    return dataclasses.asdict(config)


def config_from_dict(d: dict) -> LADConfig:
    """The inverse of :func:`config_to_dict` (validated by :class:`LADConfig`).

    Also reads the dicts of earlier versions (saved models, recordings), which held the
    layout as top-level ``route_copy``/``pack_experts`` keys: they become ``layout`` (both
    ``None``: no layout, the backend decides, as it did then).
    """
    d = dict(d)
    d["when"] = ExpertDefaults(**d["when"])
    d["how"] = ExpertDefaults(**d["how"])
    s = {k: tuple(v) if isinstance(v, list) else v for k, v in d["sngd"].items()}
    d["sngd"] = SNGD(**s)
    old = {k: d.pop(k) for k in _OLD_LAYOUT if k in d}
    if old and "layout" in d:
        raise ValueError(
            f"layout: given twice, as 'layout' and as the older top-level {', '.join(old)}"
        )
    layout = d.get("layout")
    if old:
        layout = Layout(**old) if any(v is not None for v in old.values()) else None
    elif isinstance(layout, dict):
        layout = Layout(**layout)
    d["layout"] = layout
    return LADConfig(**d)


def _derived(path) -> bool:
    return any(getattr(key, "name", None) == "route_basis" for key in path)


def _leaves_of(tree) -> dict:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {jax.tree_util.keystr(path): leaf for path, leaf in flat if not _derived(path)}


def _leaves(state: LADState) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in _leaves_of(unstacked(state)).items()}


def _sync_routing(config: LADConfig, state: LADState) -> LADState:
    when, how = mixtures(config)
    return state._replace(when=when.sync_routing(state.when), how=how.sync_routing(state.how))


def save_model(path: str | os.PathLike, config: LADConfig, state: LADState) -> None:
    """Write ``config`` and ``state`` to ``path`` (``.npz``), atomically.

    Raises:
        TypeError: if ``config``/``state`` are not a :class:`LADConfig`/:class:`LADState`.
        ValueError: if ``state`` is batched or is not of the structure ``config`` implies
            (the message names the first mismatching leaf).
    """
    if not isinstance(config, LADConfig):
        raise TypeError(f"config: expected ladjax.policy.LADConfig, got {type(config).__name__}")
    if not isinstance(state, LADState):
        raise TypeError(f"state: expected ladjax.policy.LADState, got {type(state).__name__}")
    if np.ndim(state.w_h) != 0:
        raise ValueError("state: expected one (unbatched) model; save a sweep's models one by one")
    arrays = _leaves(state)
    # the file must load back: check the state against the structure `config` implies
    dtype = np.asarray(state.w_h).dtype
    expected = jax.eval_shape(
        lambda params: _leaves_of(unstacked(init(config, params))), config.params(dtype)
    )
    if set(expected) != set(arrays):
        missing = sorted(set(expected) ^ set(arrays))
        raise ValueError(f"state: its leaves do not match the config's (e.g. {missing[0]})")
    for name, ref in expected.items():
        got = arrays[name]
        if got.shape != ref.shape or got.dtype != ref.dtype:
            raise ValueError(
                f"state: leaf {name}: expected {ref.dtype}{tuple(ref.shape)} for this config, "
                f"got {got.dtype}{got.shape} (a state of another config?)"
            )
    header = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "ladjax": __version__,
        "dtype": np.asarray(state.w_h).dtype.name,
        "config": config_to_dict(config),
    }
    write_npz(path, header, arrays)


MAX_BYTES = 4 * 2**30
"""Default limit on the state a model file may imply [bytes] (Table 1's is about 12 MB)."""


def load_model(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> tuple[LADConfig, LADState]:
    """Read a model written by :func:`save_model`: ``(config, state)``.

    The header's config gives the state's structure through :func:`jax.eval_shape`, checked
    against ``max_bytes`` and against the file's arrays before anything is allocated; a leaf
    holding NaN or inf is refused (such a model would never assist nor learn).

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: if the file is truncated, not a ladjax model, of a newer format version,
            or its arrays do not match the structure its config implies (the message names
            the first mismatching leaf), a leaf is not finite, the implied state exceeds
            ``max_bytes``, or an expert's BV count disagrees with its active slots or exceeds
            the capacity.
    """
    path = os.fspath(path)
    header, data = read_npz(path, FORMAT, FORMAT_VERSION, "model")
    try:
        config = config_from_dict(header["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: the model's config cannot be read: {err}") from err
    try:
        if not isinstance(header["dtype"], str):
            raise TypeError(f"expected a dtype name, got {header['dtype']!r}")
        dtype = np.dtype(header["dtype"])
        if dtype.kind != "f":
            raise TypeError(f"not a float dtype: {dtype}")
    except (KeyError, TypeError) as err:
        raise ValueError(f"{path}: the model's dtype cannot be read: {err!r}") from err
    # Files name the experts' arrays leaf by leaf (the unpacked view), whatever the storage.
    # The structure comes from the header's config through eval_shape: nothing is allocated
    # before the shapes are known to be within limits and to match the file's arrays.
    template = jax.eval_shape(lambda p: unstacked(init(config, p)), config.params(dtype))
    flat, treedef = jax.tree_util.tree_flatten_with_path(template)
    size = sum(int(np.prod(ref.shape)) * np.dtype(ref.dtype).itemsize for _, ref in flat)
    if size > max_bytes:
        raise ValueError(
            f"{path}: the header's config (capacity {config.capacity}, k_max {config.k_max}, "
            f"tau {config.tau}) implies a {size / 2**30:.1f} GiB state, over the "
            f"{max_bytes / 2**30:.1f} GiB limit (max_bytes); the file is not a sane model"
        )
    leaves = []
    for key_path, ref in flat:
        name = jax.tree_util.keystr(key_path)
        if _derived(key_path):
            leaves.append(jax.numpy.zeros(ref.shape, ref.dtype))  # re-derived below
            continue
        if name not in data:
            raise ValueError(f"{path}: model file lacks the state leaf {name}")
        got = data[name]
        if got.shape != tuple(ref.shape) or got.dtype != ref.dtype:
            raise ValueError(
                f"{path}: state leaf {name}: expected {np.dtype(ref.dtype)}"
                f"{tuple(ref.shape)} for this config, got {got.dtype}{got.shape}"
            )
        if got.dtype.kind == "f" and not np.all(np.isfinite(got)):
            bad = int(np.sum(~np.isfinite(got)))
            raise ValueError(
                f"{path}: state leaf {name} holds {bad} non-finite values (NaN or inf): a "
                "poisoned model is refused"
            )
        leaves.append(jax.numpy.asarray(got))
    state = jax.tree_util.tree_unflatten(treedef, leaves)
    _check_bv_counts(path, config, state)
    return config, _sync_routing(config, state)


def _check_bv_counts(path: str, config: LADConfig, state: LADState) -> None:
    """Every expert's BV count must match its active slots and fit its capacity: the updates
    and rebuilds rely on it (a rebuild replays at most ``capacity`` BVs)."""
    for name in ("when", "how"):
        experts = getattr(state, name).experts
        gp = getattr(experts, "gp", experts)  # OIESGPState or SOGPState
        size = np.asarray(gp.size)
        n_active = np.asarray(gp.active).sum(axis=-1)
        if np.any(size != n_active) or np.any(size > config.capacity) or np.any(size < 0):
            raise ValueError(
                f"{path}: {name}.experts: BV counts (size {size.tolist()}) must equal the "
                f"active slots ({n_active.tolist()}) and be at most capacity "
                f"{config.capacity}; the file is not a consistent ladjax model"
            )
