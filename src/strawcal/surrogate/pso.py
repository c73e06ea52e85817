"""Particle swarm optimisation with the paper's schedule (section 4.3.3).

Inertia w falls linearly 0.9 -> 0.4, the cognitive factor c1 falls 2.0 -> 1.5 and the
social factor c2 rises 1.5 -> 2.0 over the iterations; velocities are clipped to
``vmax`` and positions to the bounds. The objective takes the whole swarm at once
(``f(X) -> (n_particles,)``), so a neural network's fitness is one batched forward pass.
Hand-written (about 40 lines) because the schedule and the batched objective are the
point; no maintained Python PSO offers both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PSOSettings:
    n_particles: int = 50
    iterations: int = 100
    c1: tuple[float, float] = (2.0, 1.5)
    c2: tuple[float, float] = (1.5, 2.0)
    w: tuple[float, float] = (0.9, 0.4)
    vmax: float = 0.2


@dataclass(frozen=True)
class PSOResult:
    x: np.ndarray
    fun: float
    history: np.ndarray   # best fitness after each iteration


def pso_minimize(f: Callable[[np.ndarray], np.ndarray], lower: np.ndarray, upper: np.ndarray,
                 settings: PSOSettings = PSOSettings(), rng: np.random.Generator | int = 0,
                 x0: np.ndarray | None = None) -> PSOResult:
    """Minimise ``f`` over the box [lower, upper]; ``vmax`` is in units of the box width."""
    rng = np.random.default_rng(rng)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    n, d = settings.n_particles, len(lower)
    x = lower + rng.random((n, d)) * span
    if x0 is not None:
        x[0] = np.clip(x0, lower, upper)
    vmax = settings.vmax * span
    v = rng.uniform(-1, 1, (n, d)) * vmax
    fx = np.asarray(f(x), float)
    pbest, pbest_f = x.copy(), fx.copy()
    g = int(np.argmin(pbest_f))
    gbest, gbest_f = pbest[g].copy(), float(pbest_f[g])
    history = np.empty(settings.iterations)
    for k in range(settings.iterations):
        t = k / max(settings.iterations - 1, 1)
        w = settings.w[0] + (settings.w[1] - settings.w[0]) * t
        c1 = settings.c1[0] + (settings.c1[1] - settings.c1[0]) * t
        c2 = settings.c2[0] + (settings.c2[1] - settings.c2[0]) * t
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        v = np.clip(w * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x), -vmax, vmax)
        x = np.clip(x + v, lower, upper)
        fx = np.asarray(f(x), float)
        better = fx < pbest_f
        pbest[better], pbest_f[better] = x[better], fx[better]
        g = int(np.argmin(pbest_f))
        if pbest_f[g] < gbest_f:
            gbest, gbest_f = pbest[g].copy(), float(pbest_f[g])
        history[k] = gbest_f
    return PSOResult(gbest, gbest_f, history)
