"""Verification: the calibrated optimum simulated with fresh seeds, judged by an
equivalence test against the target (``strawcal.verdict``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.optimize import parameter_intervals
from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, OptionError
from ..verdict import (
    heap_angles,
    partly_standing,
    require_tolerance_percent,
    seeds_for_equivalence,
    verdict_of_runs,
)
from .artifacts import Optimum, RunStatus, VerifyRun, VerifySummary, read_optimum
from .common import atomic_stage, write_contact_sheet


@atomic_stage
def run_verify(config: Config, out_dir: Path, *, ccd_dir: Path | None, evaluator: Evaluator,
               n_seeds: int | None = None, tolerance_percent: float | None = None,
               at: dict[str, float] | None = None) -> VerifySummary:
    """Simulate an optimum with fresh seeds; the verdict, mean, CI and relative error.

    ``ccd_dir`` is a CCD, PSO-BP (the recommended surrogate's optimum) or BO stage folder.
    ``at`` instead verifies a given set (contact parameters by code or name, the rest at the
    config's defaults): a published set, say, or one whose stage folder is gone.
    """
    if at is not None:
        opt, source = given_point(config, at), "given: " + ", ".join(f"{k}={v:g}" for k, v in at.items())
    else:
        opt, source = read_optimum(ccd_dir)[0], str(ccd_dir)
    if not opt.reachable:
        raise AnalysisError(f"nothing to verify: {opt.message or 'no optimum'}")
    n = n_seeds or config.campaign.verification_seeds
    if n < 1:
        raise OptionError(f"--seeds {n}: a verification needs at least one seed")
    tol_pct = (config.campaign.tolerance_percent if tolerance_percent is None
               else require_tolerance_percent(tolerance_percent))  # before the runs, not after
    seeds = [config.campaign.seed + 1000 + i for i in range(n)]  # fresh: not the design's seed
    results = evaluator.evaluate([opt.parameters] * n, seeds, "verification")
    angles = np.array(heap_angles(results), float)  # what the verdict's mean is made of
    target = config.campaign.target_angle_deg
    v = verdict_of_runs(results, config.target(), target * tol_pct / 100)
    mean = float(angles.mean()) if angles.size else None
    intervals = {}
    if v.ci95_deg and opt.details.get("profiles"):
        half = 0.5 * (v.ci95_deg[1] - v.ci95_deg[0])
        intervals = parameter_intervals(opt.details["profiles"], opt.parameters, target, half)
    summary = VerifySummary(
        source=source, model=opt.model, parameters=opt.parameters, seeds=seeds,
        target_angle_deg=target, predicted_angle_deg=opt.predicted_angle_deg,
        runs=[VerifyRun(r["seed"], RunStatus.of(r["status"]), r.get("angle_deg"), r.get("reason", ""),
                        r.get("run_dir", "")) for r in results],
        n_ok=int(angles.size), mean_angle_deg=mean,
        sd_angle_deg=(float(angles.std(ddof=1)) if angles.size > 1 else 0.0) if angles.size else None,
        relative_error_percent=abs(mean - target) / target * 100 if mean is not None else None,
        verdict=v.verdict, ci95_deg=v.ci95_deg, tolerance_deg=v.tolerance_deg,
        tolerance_percent=tol_pct, equivalence=v.to_json(),
        seeds_needed=seeds_for_equivalence(v.sd_angle_deg, v.tolerance_deg, config.target())
        if v.sd_angle_deg else None,
        parameter_intervals=intervals)
    write_contact_sheet(out_dir, [{"seed": r["seed"], "run_dir": r.get("run_dir", ""), "angle": r.get("angle_deg"),
                                   "status": r["status"], "partly_standing": partly_standing(r)}
                                  for r in results], "Verification: the final piles")
    summary.write(out_dir)
    return summary


def given_point(config: Config, at: dict[str, float]) -> Optimum:
    """The config's defaults with the values of ``at``, as an optimum with no model behind it."""
    space = config.space
    point = space.defaults() | {space.factor(k).name: v for k, v in at.items()}
    space.validate_point(point)
    return Optimum(model="given", reachable=True, parameters=point, rule="given on the command line")
