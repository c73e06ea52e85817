"""Replicated, blocked designs: every design point runs N seeds, and a block (one replicate
of the whole design) shares its seeds, so with shared packings it shares its packings
(common random numbers). ``auto`` sizes N from a pilot of centre runs so that a stated
smallest effect is detected with power 0.8 at the stage's significance level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, ConfigError, OptionError
from ..space import ParameterSpace
from ..verdict import heap_angles

POWER = 0.8
PILOT_SEED_OFFSET = 900  # pilot seeds: campaign.seed + 900 + i, apart from the design's blocks


def parse_replicates(value: Any) -> int | str:
    """``N`` (1-100) or ``"auto"``.

    >>> parse_replicates("3"), parse_replicates("auto")
    (3, 'auto')
    """
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        n = int(str(value).strip())
    except ValueError:
        n = 0
    if not 1 <= n <= 100 or str(value).strip() != str(n):
        raise ConfigError(f"--replicates {value!r} must be a whole number 1-100 or 'auto' (sized by "
                          "a pilot of centre runs for power 0.8 on campaign.smallest_effect_deg)")
    return n


def block_seeds(config: Config, natural: np.ndarray, replicates: int) -> tuple[list[int], list[int]]:
    """Seeds and block labels of ``replicates`` copies of a design (rows of ``natural``): a
    replicated point within a design (the CCD centre) gets successive seeds, and block r
    starts ``r * stride`` further on, so no two runs of a point share a seed."""
    occ: dict[tuple, int] = {}
    within = []
    for row in natural:
        key = tuple(np.round(row, 12))
        within.append(occ.get(key, 0))
        occ[key] = occ.get(key, 0) + 1
    stride = max(occ.values()) if occ else 1
    seeds, blocks = [], []
    for r in range(replicates):
        for k in within:
            seeds.append(config.campaign.seed + r * stride + k)
            blocks.append(r)
    return seeds, blocks


def effect_power(model_matrix: np.ndarray, sigma: float, effect: float, alpha: float,
                 replicates: int, extra_df: int = 0) -> float:
    """The smallest power over the model's non-intercept terms of detecting a high-minus-low
    effect ``effect`` (2 x a coded coefficient) at level ``alpha``, with the design run
    ``replicates`` times (its residual df, less ``extra_df`` per extra block)."""
    X = np.vstack([model_matrix] * replicates)
    n, p = X.shape
    df = n - p - extra_df * (replicates - 1)
    if df < 1 or sigma <= 0:
        return 0.0 if df < 1 else 1.0
    cov = np.linalg.pinv(X.T @ X)
    crit = stats.t.ppf(1 - alpha / 2, df)
    powers = []
    for j in range(1, p):
        se = 2 * sigma * math.sqrt(cov[j, j])
        nc = effect / se
        powers.append(float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc)))
    return min(powers)


@dataclass(frozen=True)
class ReplicationPlan:
    replicates: int
    mode: str                        # "fixed" or "auto"
    noise_sd_deg: float | None = None
    pilot_runs: int = 0
    pilot_angles_deg: tuple[float, ...] = ()
    smallest_effect_deg: float | None = None
    power: float | None = None
    alpha: float | None = None
    simulations: int = 0             # the design's runs over all blocks, pilot included
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        from dataclasses import asdict
        return asdict(self)


def plan_replicates(spec: int | str, config: Config, space: ParameterSpace, model_matrix: np.ndarray,
                    evaluator: Evaluator | None, alpha: float, label: str) -> ReplicationPlan:
    """N fixed, or sized by a pilot: ``campaign.pilot_seeds`` runs at the design centre give the
    noise sd; N is the smallest (up to ``campaign.max_replicates``) with power 0.8 for an
    effect of ``campaign.smallest_effect_deg`` on every term."""
    n_rows = len(model_matrix)
    delta = config.campaign.smallest_effect_deg
    if spec != "auto":
        return ReplicationPlan(int(spec), "fixed", smallest_effect_deg=delta, alpha=alpha,
                               simulations=int(spec) * n_rows)
    if evaluator is None:
        raise OptionError("--replicates auto sizes a simulated design; a replay has its replicates")
    k = config.campaign.pilot_seeds
    centre = space.to_natural(np.zeros((1, len(space))))[0]
    point = dict(zip(space.codes, map(float, centre), strict=True))
    seeds = [config.campaign.seed + PILOT_SEED_OFFSET + i for i in range(k)]
    res = evaluator.evaluate([point] * k, seeds, f"{label} pilot")
    angles = heap_angles(res)
    if len(angles) < 2:
        raise AnalysisError(f"the {label} pilot gave {len(angles)} heap angle(s) from {k} centre runs; the "
                            "noise cannot be estimated (see the runs' reasons), give --replicates N")
    sigma = float(np.std(angles, ddof=1))
    most = config.campaign.max_replicates
    n, pw = most, effect_power(model_matrix, sigma, delta, alpha, most)
    for cand in range(1, most + 1):
        p = effect_power(model_matrix, sigma, delta, alpha, cand)
        if p >= POWER:
            n, pw = cand, p
            break
    note = ("" if pw >= POWER else
            f"even campaign.max_replicates = {most} replicates give power {pw:.2f} only; raise it, "
            "use a larger smallest effect, or a fidelity with less noise")
    return ReplicationPlan(n, "auto", sigma, len(res), tuple(angles), delta, pw, alpha, n * n_rows + k, note)


def replication_text(rep: dict[str, Any]) -> str:
    """One line on how a design was replicated ("" when it was not), for the CLI and the report.

    >>> replication_text({"replicates": 2, "mode": "fixed", "simulations": 24})
    'replicates: 2 (fixed; 24 simulations)'
    """
    if not rep or (rep.get("replicates", 1) == 1 and rep.get("mode") != "auto"):
        return ""
    line = f"replicates: {rep['replicates']} ({rep['mode']}"
    if rep.get("noise_sd_deg") is not None:
        line += (f"; pilot noise sd {rep['noise_sd_deg']:.2f} deg over {rep['pilot_runs']} centre runs, power "
                 f"{rep['power']:.2f} for a {rep['smallest_effect_deg']:g} deg effect at p < {rep['alpha']:g}")
    return line + f"; {rep['simulations']} simulations)"
