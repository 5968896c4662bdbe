"""Sparse online Gaussian processes over windows (Csato & Opper 2002), fixed-shape and jittable.

Quick use::

    gp = ladjax.sogp.regressor(capacity=50, tau=10, dim=19)
    state = gp.init(gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01))
    state, info = gp.update(state, window, y)   # compiled once per shape; or inside lax.scan
    pred = gp.predict(state, window)            # Prediction(mean (p,), var, noise)

For a host loop that feeds one sample at a time with numpy data, :func:`live` runs the same
update on a packed state (a few buffers in and out instead of the state's 18 arrays)::

    live = ladjax.sogp.live(gp)
    packed = live.pack(state)
    packed, info = live.update(packed, window, y)
"""

from ladjax._packed import HostVector, PackedState
from ladjax.sogp.config import SOGPConfig, SOGPParams, make_params
from ladjax.sogp.learner import SparseOnlineGP, classifier, from_config, regressor
from ladjax.sogp.likelihoods import (
    gaussian_coefficients,
    gaussian_log_density,
    probit_coefficients,
    probit_log_density,
    probit_probability,
)
from ladjax.sogp.live import LiveGP, live
from ladjax.sogp.objective import log_predictive
from ladjax.sogp.oiesgp import (
    OIESGP,
    OIESGPInfo,
    OIESGPState,
    oiesgp_classifier,
    oiesgp_regressor,
)
from ladjax.sogp.predict import predict, probability
from ladjax.sogp.rebuild import bv_gram, rebuild
from ladjax.sogp.sngd import SNGD, SNGDInfo, SNGDState, SNGDTransformState, sngd
from ladjax.sogp.state import (
    Prediction,
    SOGPState,
    UpdateInfo,
    active_mask,
    alpha,
    covariance_correction,
    init,
    precision,
)
from ladjax.sogp.update import delete, kernel_vector, refactor, update

__all__ = [
    "OIESGP",
    "SNGD",
    "HostVector",
    "LiveGP",
    "OIESGPInfo",
    "OIESGPState",
    "PackedState",
    "Prediction",
    "SNGDInfo",
    "SNGDState",
    "SNGDTransformState",
    "SOGPConfig",
    "SOGPParams",
    "SOGPState",
    "SparseOnlineGP",
    "UpdateInfo",
    "active_mask",
    "alpha",
    "bv_gram",
    "classifier",
    "covariance_correction",
    "delete",
    "from_config",
    "gaussian_coefficients",
    "gaussian_log_density",
    "init",
    "kernel_vector",
    "live",
    "log_predictive",
    "make_params",
    "oiesgp_classifier",
    "oiesgp_regressor",
    "precision",
    "predict",
    "probability",
    "probit_coefficients",
    "probit_log_density",
    "probit_probability",
    "rebuild",
    "refactor",
    "regressor",
    "sngd",
    "update",
]
