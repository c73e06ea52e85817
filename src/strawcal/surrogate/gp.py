"""The one Gaussian-process model of strawcal (scikit-learn): constant x anisotropic RBF +
white noise on inputs scaled to about [-1, 1], with a normalised response.

BO (``strawcal.stages.bo``) fits it on coded inputs and reads its noise level and the
latent (noise-free) prediction; the surrogate comparison (``strawcal.surrogate.compare``)
uses ``gp_predictor`` on natural inputs, which it scales by the data's range first.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel


def default_kernel(k: int):
    """Signal x anisotropic RBF (length scales 0.05-20 coded units) + white noise."""
    return (ConstantKernel(1.0, (1e-2, 1e3)) * RBF(np.ones(k), (5e-2, 2e1))
            + WhiteKernel(0.05, (1e-6, 1e2)))


def fit_gp(x: np.ndarray, y: np.ndarray, seed: int = 0, kernel=None) -> GaussianProcessRegressor:
    """Fit on coded inputs with learned hyperparameters (or a fixed, given kernel)."""
    if kernel is None:
        gp = GaussianProcessRegressor(default_kernel(x.shape[1]), normalize_y=True,
                                      n_restarts_optimizer=4, random_state=seed)
    else:
        gp = GaussianProcessRegressor(kernel, normalize_y=True, optimizer=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(x, y)
    return gp


def noise_sd(gp: GaussianProcessRegressor) -> float:
    """The GP's white-noise standard deviation in response units (degrees)."""
    params = gp.kernel_.get_params()
    level = next(v for k, v in params.items() if k.endswith("noise_level"))
    return float(math.sqrt(level) * gp._y_train_std)


def latent_predict(gp: GaussianProcessRegressor, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sd of the noise-free response (the white noise removed from the variance)."""
    mu, sd = gp.predict(np.atleast_2d(x), return_std=True)
    var = np.maximum(sd**2 - noise_sd(gp) ** 2, 1e-12)
    return mu, np.sqrt(var)


def gp_predictor(x: np.ndarray, y: np.ndarray, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """Fit on natural inputs (scaled by the data's range to [-1, 1]); returns the mean."""
    lo, hi = x.min(axis=0), x.max(axis=0)
    mid, half = 0.5 * (lo + hi), np.where(hi > lo, 0.5 * (hi - lo), 1.0)
    gp = fit_gp((x - mid) / half, y, seed)
    return lambda z: gp.predict((np.atleast_2d(z) - mid) / half)
