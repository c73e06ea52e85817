"""Plackett-Burman, central composite and steepest-ascent designs in coded units.

pyDOE3 builds the PB and CCD matrices; this module only picks columns, orders runs and
labels point types. Scaling to natural units happens in ``strawcal.space`` alone.
"""

from __future__ import annotations

import numpy as np
import pyDOE3

from ..errors import AnalysisError


def plackett_burman(n_factors: int) -> np.ndarray:
    """A two-level PB design (rows = runs, -1/+1): the fewest runs (a multiple of 4) that
    leave at least one residual degree of freedom, i.e. runs >= n_factors + 2.

    For the paper's seven factors this is the 12-run design (pyDOE3 ``pbdesign(11)``,
    first seven columns), whose columns are orthogonal.
    """
    if not 2 <= n_factors <= 47:
        raise AnalysisError(f"a Plackett-Burman design needs 2-47 factors, got {n_factors}")
    runs = 4 * (-(-(n_factors + 2) // 4))
    return pyDOE3.pbdesign(runs - 1)[:, :n_factors].astype(float)


def rotatable_alpha(n_factors: int) -> float:
    """alpha = (2^k)^(1/4): 1.68179 for k = 3."""
    return float((2**n_factors) ** 0.25)


def central_composite(n_factors: int, center_points: int = 9) -> tuple[np.ndarray, list[str]]:
    """Rotatable circumscribed CCD: 2^k factorial, 2k axial at +-alpha, centre points."""
    if not 2 <= n_factors <= 6:
        raise AnalysisError(f"a central composite design here takes 2-6 factors, got {n_factors}")
    if center_points < 1:
        raise AnalysisError("a CCD needs at least one centre point (for pure error: several)")
    m = pyDOE3.ccdesign(n_factors, center=(0, center_points), alpha="r", face="ccc")
    a = rotatable_alpha(n_factors)
    m[np.isclose(np.abs(m), a, atol=1e-6)] = np.sign(m[np.isclose(np.abs(m), a, atol=1e-6)]) * a
    return m, point_types(m)


def point_types(coded: np.ndarray) -> list[str]:
    """'centre', 'factorial' (all +-1) or 'axial' for each coded CCD row."""
    kinds = []
    for row in np.atleast_2d(coded):
        if np.allclose(row, 0, atol=1e-6):
            kinds.append("centre")
        elif np.all(np.isclose(np.abs(row), 1, atol=1e-3)):
            kinds.append("factorial")
        else:
            kinds.append("axial")
    return kinds


def steepest_ascent_path(effects: np.ndarray, n_steps: int, mode: str = "paper",
                         step_coded: float = 0.4) -> np.ndarray:
    """Coded points along the direction of the effect signs (rows = steps).

    ``paper``: equal coded steps spanning the design range, from the low end (against the
    effect signs) to the high end, as in the paper's Table 8. ``gradient``: from the centre,
    each factor moves ``step_coded * effect / max|effect|`` per step (Box-Wilson).
    """
    effects = np.asarray(effects, float)
    if not np.any(effects):
        raise AnalysisError("all effects are zero: there is no direction of steepest ascent")
    if n_steps < 2:
        raise AnalysisError("a steepest-ascent path needs at least 2 steps")
    sign = np.where(effects >= 0, 1.0, -1.0)
    if mode == "paper":
        t = np.linspace(-1.0, 1.0, n_steps)
        return t[:, None] * sign[None, :]
    if mode == "gradient":
        unit = effects / np.max(np.abs(effects))
        return np.arange(n_steps)[:, None] * step_coded * unit[None, :]
    raise AnalysisError(f"steepest-ascent mode {mode!r} unknown; use 'paper' or 'gradient'")
