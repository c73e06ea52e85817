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


def in_region(x: np.ndarray, bound: float, shape: str = "cube") -> np.ndarray:
    """Which coded points lie in the cube [-bound, bound]^k or the ball of radius ``bound``.

    >>> in_region(np.array([[1.0, 1.0], [0.5, 0.5]]), 1.2, "ball").tolist()
    [False, True]
    """
    x = np.atleast_2d(x)
    if shape == "ball":
        return np.linalg.norm(x, axis=1) <= bound + 1e-9
    return np.all(np.abs(x) <= bound + 1e-9, axis=1)


def _project(x: np.ndarray, bound: float, shape: str) -> np.ndarray:
    if shape == "ball":
        r = np.linalg.norm(x, axis=1, keepdims=True)
        return np.where(r > bound, x * (bound / np.maximum(r, 1e-300)), x)
    return np.clip(x, -bound, bound)


def target_family(f: Surrogate, k: int, target: float, *, bound: float = 1.0, shape: str = "cube",
                  n_samples: int = 4096, tol: float = 0.01, seed: int = 0) -> TargetFamily:
    """Project quasi-random points of the region onto f = target.

    The region is the cube [-bound, bound]^k (``shape="cube"``, a face-centred design or
    the factorial box) or the ball of radius ``bound`` (``shape="ball"``, a rotatable CCD's
    sphere of radius alpha). Each Sobol point inside it is moved along the surrogate's
    gradient by Newton steps (projected back into the region); points that end within
    ``tol`` of the target are kept.
    """
    if shape not in ("cube", "ball"):
        raise AnalysisError(f"region shape {shape!r} unknown; use 'cube' or 'ball'")
    sampler = qmc.Sobol(k, scramble=True, seed=seed)
    x = qmc.scale(sampler.random(n_samples), -bound, bound)
    x = x[in_region(x, bound, shape)]
    y = f(x)
    lo, hi = float(np.min(y)), float(np.max(y))
    # widen the reachable range with a few local optimisations from the extremes
    cons = ({"type": "ineq", "fun": lambda z: bound**2 - z @ z},) if shape == "ball" else ()
    for sign in (1.0, -1.0):
        x0 = x[np.argmin(sign * y)]
        r = optimize.minimize(lambda z, s=sign: s * f(z[None, :])[0], x0, bounds=[(-bound, bound)] * k,
                              constraints=cons, method="SLSQP" if cons else None)
        if not in_region(r.x[None, :], bound * (1 + 1e-6), shape)[0]:
            continue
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
        x = _project(x - step[:, None] * grad, bound, shape)
    y = f(x)
    keep = np.abs(y - target) <= tol
    return TargetFamily(x[keep], y[keep], lo, hi, True)


def closest_to(points: np.ndarray, reference: np.ndarray) -> int:
    """Index of the point nearest to ``reference`` (coded Euclidean distance)."""
    if len(points) == 0:
        raise AnalysisError("no points on the target surface to choose from")
    return int(np.argmin(np.linalg.norm(points - reference[None, :], axis=1)))


def profiles(predict, lower, upper, x_opt, names: list[str], n: int = 201) -> dict[str, dict[str, list[float]]]:
    """Each factor's profile through ``x_opt``: the model's prediction along a grid of that
    factor over [lower, upper], the others held at ``x_opt`` (natural units)."""
    x_opt = np.asarray(x_opt, float)
    out = {}
    for j, name in enumerate(names):
        grid = np.linspace(lower[j], upper[j], n)
        X = np.repeat(x_opt[None, :], n, axis=0)
        X[:, j] = grid
        out[name] = {"x": grid.tolist(), "angle": np.asarray(predict(X), float).tolist()}
    return out


def parameter_intervals(profs: dict[str, dict[str, list[float]]], x_opt: dict[str, float],
                        target: float, half_width: float) -> dict[str, dict[str, float | bool]]:
    """Per factor, the values whose predicted angle lies within ``half_width`` of the target,
    along its profile, as one interval around the calibrated value; ``clipped`` when the
    interval reaches the end of the searched range (it may go on beyond it).

    >>> p = {"G": {"x": [0.0, 0.05, 0.1, 0.15, 0.2], "angle": [30.0, 36.0, 42.0, 48.0, 54.0]}}
    >>> parameter_intervals(p, {"G": 0.1}, 42.0, 6.0)["G"]
    {'value': 0.1, 'low': 0.05, 'high': 0.15, 'clipped': False}
    >>> parameter_intervals(p, {"G": 0.1}, 60.0, 2.0)["G"]["off_target"]  # the model misses the target there
    True
    """
    out = {}
    for name, pr in profs.items():
        x, y = np.asarray(pr["x"]), np.asarray(pr["angle"])
        ok = np.abs(y - target) <= half_width + 1e-12
        i = int(np.argmin(np.abs(x - x_opt[name])))
        if not ok[i]:  # the model no longer puts the target here: no interval, only the value
            out[name] = {"value": float(x_opt[name]), "low": float(x_opt[name]), "high": float(x_opt[name]),
                         "clipped": False, "off_target": True}
            continue
        lo = hi = i
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < len(x) - 1 and ok[hi + 1]:
            hi += 1
        out[name] = {"value": float(x_opt[name]), "low": float(x[lo]), "high": float(x[hi]),
                     "clipped": bool(lo == 0 or hi == len(x) - 1)}
    return out
