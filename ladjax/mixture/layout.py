"""How a mixture stores its state: speed-only choices, one object (:class:`Layout`).

Two layouts of the same numbers are fastest on different backends, so the choice is made per
backend unless told: what a CPU runs fastest is the default where JAX's default backend is a
CPU, and the other layout everywhere else. Results do not depend on the choice (see each
field for how closely), so it stays out of the mixture's and the LAD model's other settings.
"""

from __future__ import annotations

import dataclasses

import jax


def default_route_copy() -> bool:
    """Whether a mixture keeps its slot-last routing copy when not told: where JAX's default
    backend is a CPU (the layout that is fastest there; see :class:`Layout`)."""
    return jax.default_backend() == "cpu"


def default_pack_experts() -> bool:
    """Whether a mixture stores its experts packed (:class:`~ladjax.mixture.Stacked`) when
    not told: where JAX's default backend is a CPU (see :class:`Layout`)."""
    return jax.default_backend() == "cpu"


@dataclasses.dataclass(frozen=True)
class Layout:
    """How a mixture stores its state (static, hashable). Speed only: results agree
    (``route_copy``: up to the order of a sum; ``pack_experts``: bit-identical).

    ``None`` in a field means "the backend's default", filled in by :meth:`resolved` when the
    mixture is built (:func:`ladjax.mixture.mixture`, or a LAD model from its
    :class:`~ladjax.policy.LADConfig`), so a config written on one machine runs with the
    layout that is fastest where it runs.

    Attributes:
        route_copy: keep a slot-last copy of the experts' bases for routing
            (``MixtureState.route_basis``, ``(K, tau, d, M)``). ``None`` (default): on where
            JAX's default backend is a CPU (:func:`default_route_copy`). On a CPU the copy
            makes routing faster: a kernel row sums over the ``d`` features, and with the
            slots minor that sum vectorises. On a GPU, routing from the experts' own
            feature-minor bases is the faster one (``bench/bench_routing.py``), and it saves
            the copy's upkeep (a transpose and a scatter per update;
            ``bench/bench_sweep_scaling.py``). Only speed depends on it: results agree up to
            the order of a sum.
        pack_experts: store the experts as a :class:`~ladjax.mixture.Stacked`, one buffer
            per dtype, instead of one stacked array per leaf. ``None`` (default): on where
            JAX's default backend is a CPU (:func:`default_pack_experts`). On a CPU a LAD step
            then passes 26 arrays instead of 74 and reads or writes an expert with one slice
            per dtype. On a GPU the per-leaf layout measured
            a little faster (``bench/bench_sweep_scaling.py``; the docs' *Performance* page).
            Only speed and the number of state arrays depend on it: results are
            bit-identical.

    Example::

        ome = ladjax.mixture.mixture(gp, k_max=50, layout=Layout(route_copy=False))
        cfg = ladjax.policy.LADConfig(layout=Layout(pack_experts=False))
    """

    route_copy: bool | None = None
    pack_experts: bool | None = None

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None and not isinstance(v, bool):
                raise ValueError(
                    f"{f.name}: expected None (the backend's default) or a bool, got {v!r}"
                )

    def resolved(self) -> Layout:
        """This layout with every ``None`` replaced by the default backend's choice
        (:func:`default_route_copy`, :func:`default_pack_experts`)."""
        return Layout(
            route_copy=default_route_copy() if self.route_copy is None else self.route_copy,
            pack_experts=default_pack_experts() if self.pack_experts is None else self.pack_experts,
        )
