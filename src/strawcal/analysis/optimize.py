"""Inverse optimisation of a surrogate to a target angle, inside the fitted region.

Many parameter sets reach the target: the solutions form a level set (a surface in
3 factors). ``target_family`` samples it; ``best_to_target`` picks the best point with a
Design-Expert-style target desirability. A surrogate is any ``f(X_coded) -> y``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.stats import qmc

from ..errors import AnalysisError

Surrogate = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TargetFamily:
    """Coded points on the surrogate's target level set, and the reachable range."""

    points: np.ndarray            # (m, k) coded
    predictions: np.ndarray       # (m,)
    reachable_min: float
    reachable_max: float
    reachable: bool


def desirability_target(y: np.ndarray, target: float, low: float, high: float) -> np.ndarray:
    """Design-Expert 'target' desirability: 1 at the target, 0 at the low/high limits."""
    y = np.asarray(y, float)
    d = np.where(y <= target, (y - low) / (target - low), (high - y) / (high - target))
    return np.clip(d, 0.0, 1.0)


def target_family(f: Surrogate, k: int, target: float, *, bound: float = 1.0,
                  n_samples: int = 4096, tol: float = 0.01, seed: int = 0) -> TargetFamily:
    """Project quasi-random points of the cube [-bound, bound]^k onto f = target.

    Each Sobol point is moved along the surrogate's gradient by Newton steps (clipped to the
    cube); points that end within ``tol`` of the target are kept.
    """
    sampler = qmc.Sobol(k, scramble=True, seed=seed)
    x = qmc.scale(sampler.random(n_samples), -bound, bound)
    y = f(x)
    lo, hi = float(np.min(y)), float(np.max(y))
    # widen the reachable range with a few local optimisations from the extremes
    for sign in (1.0, -1.0):
        x0 = x[np.argmin(sign * y)]
        r = optimize.minimize(lambda z, s=sign: s * f(z[None, :])[0], x0, bounds=[(-bound, bound)] * k)
        if sign > 0:
            lo = min(lo, float(r.fun))
        else:
            hi = max(hi, float(-r.fun))
    if not lo - tol <= target <= hi + tol:
        return TargetFamily(np.zeros((0, k)), np.zeros(0), lo, hi, False)
    eps = 1e-4
    for _ in range(30):
        y = f(x)
        grad = np.stack([(f(x + eps * np.eye(k)[j]) - f(x - eps * np.eye(k)[j])) / (2 * eps)
                         for j in range(k)], axis=1)
        g2 = np.sum(grad**2, axis=1)
        step = np.where(g2 > 1e-12, (y - target) / np.maximum(g2, 1e-12), 0.0)
        x = np.clip(x - step[:, None] * grad, -bound, bound)
    y = f(x)
    keep = np.abs(y - target) <= tol
    return TargetFamily(x[keep], y[keep], lo, hi, True)


def closest_to(points: np.ndarray, reference: np.ndarray) -> int:
    """Index of the point nearest to ``reference`` (coded Euclidean distance)."""
    if len(points) == 0:
        raise AnalysisError("no points on the target surface to choose from")
    return int(np.argmin(np.linalg.norm(points - reference[None, :], axis=1)))
