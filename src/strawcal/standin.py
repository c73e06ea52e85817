"""An analytic stand-in for the repose test, built from the paper's numbers.

``paper_response(parameters, seed)`` = the CCD quadratic of section 3.3 in C, E, G (coded on
the paper's CCD region, clipped to 1.5 alpha so that it does not extrapolate wildly) + the
Plackett-Burman main effects of A, B, D, F (Table 7 coefficients, coded on the Table 5
ranges) + Gaussian noise of sd 0.25 deg (the pure error of the paper's centre replicates),
seeded by the seed and the parameters. Use it through the Python backend:

    strawcal campaign --backend python:strawcal.standin:paper_response
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

CCD_REGION = {"rolling_friction_straw_straw": (0.17, 0.015),
              "static_friction_straw_steel": (0.45, 0.01),
              "jkr_surface_energy": (0.03, 0.01)}
# coded coefficients of the PB main-effects fit of Table 6 (half the high-minus-low effect)
PB_MAIN = {"restitution_straw_straw": ((0.25, 0.33), 0.3458),
           "static_friction_straw_straw": ((0.46, 0.62), -0.1325),
           "restitution_straw_steel": ((0.41, 0.54), -0.2525),
           "rolling_friction_straw_steel": ((0.11, 0.27), 0.2075)}
DEFAULTS = {"restitution_straw_straw": 0.29, "static_friction_straw_straw": 0.52,
            "rolling_friction_straw_straw": 0.18, "restitution_straw_steel": 0.475,
            "static_friction_straw_steel": 0.47, "rolling_friction_straw_steel": 0.19,
            "jkr_surface_energy": 0.06}
NOISE_SD_DEG = 0.25


def noiseless(parameters: dict[str, float]) -> float:
    p = {**DEFAULTS, **parameters}
    lim = 1.5 * 1.681793
    c, e, g = (np.clip((p[k] - m) / h, -lim, lim) for k, (m, h) in CCD_REGION.items())
    y = (42.0965 + 0.5169 * c + 1.0383 * e + 0.0338 * g - 0.26 * c * e + 0.6925 * c * g
         - 0.7925 * e * g + 0.0218 * c**2 - 0.0719 * e**2 - 0.452 * g**2)
    for k, ((lo, hi), coef) in PB_MAIN.items():
        y += coef * (p[k] - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    return float(y)


def paper_response(parameters: dict[str, float], seed: int) -> float:
    """Noisy stand-in angle (deg) for one simulated repose test."""
    key = json.dumps({k: round(float(v), 12) for k, v in sorted(parameters.items())}) + str(seed)
    rng = np.random.default_rng(int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little"))
    return noiseless(parameters) + float(rng.normal(0.0, NOISE_SD_DEG))
