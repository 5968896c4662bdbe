"""Online mixture of sparse-GP experts routed by online kernel k-means (paper §4.2).

Quick use::

    gp = ladjax.sogp.regressor(capacity=50, tau=10, dim=4)
    ome = ladjax.mixture.mixture(gp, k_max=50)
    state = ome.init(gp.params(lengthscale=0.1, amplitude=0.05, noise=0.01), w_gen=0.3)
    state, info = ome.update(state, window, y)   # info.expert, info.spawned
    pred = ome.predict(state, window)            # Prediction(mean, var, noise)

How the state is stored (a routing copy of the bases, the experts packed one buffer per dtype)
is a speed-only choice made per backend; :class:`Layout` overrides it
(``mixture(gp, layout=Layout(route_copy=False))``).
"""

from ladjax.mixture.layout import Layout, default_pack_experts, default_route_copy
from ladjax.mixture.ome import (
    MixtureConfig,
    MixtureInfo,
    MixtureState,
    OnlineMixture,
    bv_sum,
    mixture,
    route_prefixes,
)
from ladjax.mixture.stacked import Stacked, unstacked

__all__ = [
    "Layout",
    "MixtureConfig",
    "MixtureInfo",
    "MixtureState",
    "OnlineMixture",
    "Stacked",
    "bv_sum",
    "default_pack_experts",
    "default_route_copy",
    "mixture",
    "route_prefixes",
    "unstacked",
]
