"""Sample-efficient calibration: Gaussian-process Bayesian optimisation aimed at a target.

The classical chain spends about 44 simulations. Here:

1. an initial Latin-hypercube design of ``k + 2`` points in the factors' ranges, plus one replicate
   (another seed) of its first point to seed the noise estimate;
2. the GP of ``strawcal.surrogate.gp`` on the coded inputs;
   the white-noise level is the simulation noise, reported beside the pooled variance of
   replicates;
3. the target surface {x : mu(x) = target} of the GP mean is sampled; among its points
   where the GP is confident (P(|f - target| < tol) >= 0.5) the candidate is the one
   closest to the measured physical values of the config (``measured = true`` factors),
   else closest to the centre: that is the stated rule for an unidentifiable surface;
4. if there is such a point (or a point the GP knows better than a full verification set
   could: latent sd below sigma_n / sqrt(max_verify)), or when the budget left would
   otherwise not hold one more batch and a verification set, it is verified with
   replicate seeds, as many as the equivalence test needs to verify a point on target
   with power 0.8 (``strawcal.verdict.seeds_for_equivalence``; at least the config's
   verification seeds, at most ``campaign.bo_max_verify`` and the budget left; the end of
   the budget is kept for one such set), run one batch at a time and stopped early once
   the mean is clearly off; a ``verified`` verdict (the 90 % CI of mean - target inside
   +-tol; the j-th set at ``strawcal.verdict.sequential_alpha(j)``, 2.5, 0.83, 0.42 % ...,
   so that over all its sets the search claims a false ``verified`` at most 5 % of the time,
   and sized at that level) stops the search, and after a first set, one the budget left
   cannot fill to the config's verification seeds is not started. Of several sets the
   summary stands by the best (``strawcal.verdict.best_attempt``: verdict, then heaps, then
   the mean nearest the target) and lists them all. When the noise makes the tolerance
   unresolvable by the largest set, the search says so and what that set resolves, and every verification reports its
   verdict and 95 % interval;
5. otherwise a batch (as many points as workers) is run: the surface point closest to the
   measured values (to firm it up), then points
   chosen by the straddle heuristic 1.96 sigma - |mu - target| (Bryan et al. 2005,
   level-set estimation), one at a time with the GP conditioned on its own prediction
   (kriging believer).
The budget counts every simulation, verification included.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy.stats import norm, qmc

from ..analysis.models import pure_error
from ..analysis.optimize import parameter_intervals, profiles, target_family
from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, OptionError
from ..space import ParameterSpace
from ..surrogate.gp import fit_gp as fit_noisy_gp
from ..surrogate.gp import latent_predict, noise_sd
from ..verdict import (
    ALPHA,
    Target,
    best_attempt,
    heap_angles,
    require_tolerance_percent,
    resolvable_deg,
    resolve_target,
    seeds_for_equivalence,
    sequential_alpha,
    verdict_of_runs,
)
from .artifacts import BOSummary, Optimum, PBSummary
from .common import (
    atomic_stage,
    failed_dir,
    heap_mask,
    history_row,
    savefig,
    write_contact_sheet,
    write_csv,
)


def verification_design(sigma_n: float, tol: float, max_verify: int, min_seeds: int = 1,
                        target: Target | None = None, alpha: float = ALPHA) -> dict[str, Any]:
    """How many fresh seeds verify a candidate whose true mean is the target with power 0.8
    (the equivalence test of ``strawcal.verdict`` at ``alpha``), and the smallest tolerance
    the largest allowed set (``max_verify``) verifies at this noise."""
    need = max(min_seeds, seeds_for_equivalence(sigma_n, tol, target, most=100_000, alpha=alpha))
    return {"noise_sd_deg": sigma_n, "tolerance_deg": tol, "seeds_needed": int(need),
            "max_verify": int(max_verify),
            "resolvable_deg": resolvable_deg(sigma_n, max_verify, target, alpha=alpha),
            "alpha": alpha, "rule": f"TOST at {100 * alpha:.3g} % with power 0.8 at a true difference of 0"}


def pooled_replicate_sd(x: np.ndarray, y: np.ndarray) -> tuple[float | None, int]:
    ss, df = pure_error(x, y)
    return (math.sqrt(ss / df) if df > 0 else None), df


def reference_point(space: ParameterSpace, measured: set[str]) -> tuple[np.ndarray, np.ndarray]:
    """Coded reference (measured values; centre elsewhere) and the weights of its coordinates."""
    defaults = space.to_coded(np.array([[f.default for f in space.factors]]))[0]
    w = np.array([1.0 if f.code in measured else 0.0 for f in space.factors])
    ref = np.where(w > 0, defaults, 0.0)
    if not w.any():
        w[:] = 1.0
    return ref, w


@atomic_stage
def run_bo(config: Config, out_dir: Path, evaluator: Evaluator, *, factors: list[str],
           space: ParameterSpace | None = None, target: float | None = None,
           tolerance_percent: float = 1.0, budget: int = 40, batch: int | None = None,
           seed: int | None = None, max_verify: int | None = None,
           n_init: int | None = None, log=lambda msg: None) -> BOSummary:
    """Calibrate ``factors`` to the target with GP-BO; see the module docstring."""
    out_dir = Path(out_dir)
    target = config.campaign.target_angle_deg if target is None else float(target)
    seed = config.campaign.seed if seed is None else int(seed)
    tol = target * tolerance_percent / 100.0
    space = (space or config.space).subset(factors)
    k = len(space)
    batch = batch or max(1, evaluator.jobs or 2)
    n_init = n_init or k + 2
    if budget < n_init + 1 + config.campaign.verification_seeds:
        raise OptionError(f"a budget of {budget} simulations is too small: the initial design "
                          f"needs {n_init + 1} and one verification {config.campaign.verification_seeds}; "
                          f"give --budget {n_init + 1 + config.campaign.verification_seeds} or more")
    measured = {f.code for f in space.factors if f.code in config.measured}
    ref, weights = reference_point(space, measured)
    rng_seed = seed
    max_verify = config.campaign.bo_max_verify if max_verify is None else int(max_verify)
    history: list[dict[str, Any]] = []
    next_seed = [seed]

    def simulate(points_coded: np.ndarray, kind: str, iteration: int, seeds=None) -> list[dict]:
        nat = space.to_natural(points_coded)
        pts = [dict(zip(space.codes, map(float, row), strict=True)) for row in nat]
        if seeds is None:
            seeds = list(range(next_seed[0], next_seed[0] + len(pts)))
            next_seed[0] += len(pts)
        res = evaluator.evaluate(pts, seeds, f"BO {kind} {iteration}")
        for xc, r in zip(points_coded, res, strict=True):
            history.append({"simulation": len(history) + 1, "iteration": iteration, "kind": kind,
                            **{f"{c}_coded": float(v) for c, v in zip(space.codes, xc, strict=True)},
                            **{c: float(v) for c, v in zip(space.codes, space.to_natural(xc[None, :])[0],
                                                           strict=True)},
                            "seed": r["seed"], **history_row(r), "reason": r.get("reason", ""),
                            "run_dir": r.get("run_dir", "")})
        out_dir.mkdir(parents=True, exist_ok=True)
        write_csv(out_dir / "history.csv", pd.DataFrame(history))  # kept up to date as it goes
        return res

    init = qmc.scale(qmc.LatinHypercube(k, seed=rng_seed).random(n_init), -1, 1)
    simulate(np.vstack([init, init[:1]]), "initial", 0)
    attempts: list[dict[str, Any]] = []
    warned = False  # the noise makes the tolerance unresolvable (said once)
    iteration = 0
    gp = None
    while len(history) < budget:
        iteration += 1
        h = pd.DataFrame(history)
        ok = heap_mask(h).to_numpy()
        X = h.loc[ok, [f"{c}_coded" for c in space.codes]].to_numpy(float)
        y = h.loc[ok, "angle"].to_numpy(float)
        if len(y) < 3:
            raise AnalysisError(f"only {len(y)} of {len(h)} BO simulations gave a heap (an angle, not a "
                                f"partly standing lump); see {failed_dir(out_dir) / 'history.csv'}")
        gp = fit_noisy_gp(X, y, seed)
        sigma_n = noise_sd(gp)
        alpha = sequential_alpha(len(attempts) + 1)  # the level of the next verification set
        design = verification_design(sigma_n, tol, max_verify, config.campaign.verification_seeds,
                                     config.target(), alpha)
        if design["seeds_needed"] > max_verify and not warned:
            warned = True
            log(f"  noise sd {sigma_n:.2f} deg: a verified mean within +-{tol:.2f} deg needs about "
                f"{design['seeds_needed']} seeds, but a verification set holds at most {max_verify} "
                f"(campaign.bo_max_verify, --max-verify), which resolves about +-{design['resolvable_deg']:.2f} deg")
        # the verification the last simulations are kept for: the noise's need, within limits
        n_final = min(max_verify, max(batch, design["seeds_needed"]))
        fam = target_family(lambda z, g=gp: latent_predict(g, z)[0], k, target, bound=1.0,
                            tol=tol / 10, n_samples=1024, seed=seed + iteration)
        if fam.reachable and len(fam.points):
            d = np.sqrt((((fam.points - ref) ** 2) * weights).sum(axis=1))
            mu_f, sd_f = latent_predict(gp, fam.points)
            p_f = norm.cdf((target + tol - mu_f) / sd_f) - norm.cdf((target - tol - mu_f) / sd_f)
            # sure of a point: P(within tol) >= 0.5, or the GP already knows it better than a
            # full verification set could (latent sd below the noise's standard error)
            ok_f = (p_f >= 0.5) | (sd_f <= sigma_n / math.sqrt(max_verify))
            # the rule (closest to the measured values) among the points the GP is sure of;
            # with none, the closest point overall is where to explore next
            pick = int(np.argmin(np.where(ok_f, d, np.inf))) if ok_f.any() else int(np.argmin(d))
            cand, p_in, mu_c = fam.points[pick], float(p_f[pick]), mu_f[pick:pick + 1]
            confident = bool(ok_f[pick])
        else:
            cand, p_in, confident = None, 0.0, False
        left = budget - len(history)
        # the last simulations are kept for verifying the best candidate, sure or not, so a
        # search always ends with a verified mean when the budget allows one
        reserve = cand is not None and left < n_final + batch
        if (confident or reserve) and left >= 1:
            n_v = min(design["seeds_needed"], max_verify, left)  # seeds_needed >= verification_seeds
            if attempts and n_v < min(config.campaign.verification_seeds, max_verify):
                # what is left cannot make a set the size of the smallest verification: a
                # seed or two would only give a verdict with no interval worth the name
                log(f"  {left} simulations left, fewer than a verification set "
                    f"({config.campaign.verification_seeds}); the search stops")
                break
            vseeds = [seed + 100_000 + len(history) + i for i in range(n_v)]
            # in chunks of one batch: stop early once the mean is clearly off the target
            res = []
            while len(res) < n_v:
                chunk = vseeds[len(res):len(res) + batch]
                res += simulate(np.repeat(cand[None, :], len(chunk), axis=0), "verify", iteration, chunk)
                got = heap_angles(res)
                if got and abs(np.mean(got) - target) - tol > 2 * sigma_n / math.sqrt(len(got)):
                    break
            angles = np.array(heap_angles(res))
            if angles.size:
                v = verdict_of_runs(res, config.target(), tol, alpha)
                mean, sd = v.mean_angle_deg, v.sd_angle_deg
                attempt = {"iteration": iteration, "coded": cand.tolist(),
                           "parameters": {f.name: float(v) for f, v in zip(space.factors, space.to_natural(cand[None, :])[0], strict=True)},
                           "verdict": v.verdict, "n": len(res), "n_ok": int(angles.size),
                           "n_standing": v.n_standing, "n_partly_standing": v.n_partly_standing,
                           "mean_angle_deg": mean, "sd_angle_deg": sd,
                           "standard_error_deg": sd / math.sqrt(angles.size) if angles.size > 1 else None,
                           "ci95_deg": v.ci95_deg, "tolerance_deg": tol, "equivalence": v.to_json(),
                           "target_in_ci95": bool(v.ci95_deg is not None and v.ci95_deg[0] <= target <= v.ci95_deg[1]),
                           "relative_error_percent": 100 * abs(mean - target) / target,
                           "predicted_angle_deg": float(mu_c[0]), "p_within_tolerance": p_in,
                           "within_tolerance": abs(mean - target) <= tol,
                           "why": "GP confident" if confident else "budget reserve (GP not confident)"}
                attempts.append(attempt)
                log(f"  verification {iteration}: {v.sentence()}")
                if v.verdict == "verified":
                    break
            continue
        # exploration batch: the candidate itself (to firm it up), then straddle points with
        # the GP conditioned on its own predictions (kriging believer)
        cands = qmc.scale(qmc.Sobol(k, scramble=True, seed=seed + 7 * iteration).random(1024), -1, 1)
        chosen = []
        Xb, yb = X.copy(), y.copy()
        gpb = gp
        if cand is not None:
            chosen.append(cand)
            Xb = np.vstack([Xb, cand])
            yb = np.append(yb, latent_predict(gp, cand[None, :])[0])
            gpb = fit_noisy_gp(Xb, yb, seed, kernel=gp.kernel_)
        for _ in range(min(batch, left) - len(chosen)):
            mu, sd = latent_predict(gpb, cands)
            score = 1.96 * sd - np.abs(mu - target)
            j = int(np.argmax(score))
            chosen.append(cands[j])
            Xb = np.vstack([Xb, cands[j]])
            yb = np.append(yb, mu[j])
            gpb = fit_noisy_gp(Xb, yb, seed, kernel=gp.kernel_)
            cands = np.delete(cands, j, axis=0)
        simulate(np.array(chosen), "explore", iteration)

    best = best_attempt(attempts, target)
    h = pd.DataFrame(history)
    # history.csv is already current: simulate() rewrites it after every batch
    ok = heap_mask(h).to_numpy()
    X = h.loc[ok, [f"{c}_coded" for c in space.codes]].to_numpy(float)
    y = h.loc[ok, "angle"].to_numpy(float)
    gp = fit_noisy_gp(X, y, seed)
    rep_sd, rep_df = pooled_replicate_sd(X, y)
    fam = target_family(lambda z: latent_predict(gp, z)[0], k, target, bound=1.0, tol=tol / 10,
                        n_samples=2048, seed=seed)
    ident: dict[str, Any] = {"reachable": fam.reachable,
                             "reachable_range_deg": [fam.reachable_min, fam.reachable_max]}
    if fam.reachable and len(fam.points):
        nat = space.to_natural(fam.points)
        fam_df = pd.DataFrame(nat, columns=space.names)
        write_csv(out_dir / "target_surface.csv", fam_df)
        # how much of each factor's range the surface spans: a pinned factor is identified,
        # one that spans its whole range is not (the target does not depend on it here)
        span = {f.name: float(100 * (fam_df[f.name].max() - fam_df[f.name].min()) / (2 * f.half_range))
                for f in space.factors}
        ident.update(n_samples=int(len(nat)),
                     ranges={n: [float(fam_df[n].min()), float(fam_df[n].max())] for n in space.names},
                     span_percent=span,
                     correlations=fam_df.corr().round(3).to_dict() if len(nat) > 2 else {},
                     rule="closest to the measured values of "
                          + (", ".join(sorted(measured)) if measured else "none (so: closest to the centre)"))
        _pairs_plot(fam_df, out_dir / "target_surface.png", target)
    _history_plot(h, target, tol, out_dir / "history.png", attempts)
    success = bool(best and best["verdict"] == "verified")
    profs, intervals = {}, {}
    if best:
        def gp_natural(X):
            return latent_predict(gp, space.to_coded(X))[0]
        x_opt = [best["parameters"][n] for n in space.names]
        profs = profiles(gp_natural, [f.low for f in space.factors], [f.high for f in space.factors],
                         x_opt, space.names)
        if best.get("ci95_deg"):
            half = 0.5 * (best["ci95_deg"][1] - best["ci95_deg"][0])
            intervals = parameter_intervals(profs, best["parameters"], target, half)
    summary = BOSummary(
        factors=space.codes, target_angle_deg=target, tolerance_deg=tol,
        tolerance_percent=tolerance_percent, budget=budget, batch=batch,
        simulations_used=int(len(h)), n_failed=int((~ok).sum()), success=success,
        verification=best, parameters=best["parameters"] if best else None,
        noise={"gp_white_noise_sd_deg": noise_sd(gp), "replicate_pooled_sd_deg": rep_sd,
               "replicate_df": rep_df},
        # what a lone verification (strawcal verify, at 5 %) of a set would need at this noise
        verification_design=verification_design(noise_sd(gp), tol, max_verify,
                                                config.campaign.verification_seeds, config.target(), ALPHA),
        attempts=attempts, identifiability=ident,
        ranges={f.code: [f.low, f.high] for f in space.factors},
        optimum=Optimum(model="gp", reachable=True, parameters=best["parameters"],
                        predicted_angle_deg=best["predicted_angle_deg"],
                        rule=ident.get("rule", ""), details={"profiles": profs}) if best else None,
        parameter_intervals=intervals)
    write_contact_sheet(out_dir, history, "BO: the final piles")
    summary.write(out_dir)
    return summary


def _history_plot(h: pd.DataFrame, target: float, tol: float, path: Path,
                  attempts: list[dict[str, Any]] = ()) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for kind, marker in (("initial", "o"), ("explore", "s"), ("verify", "*")):
        d = h[h["kind"] == kind]
        ax.scatter(d["simulation"], d["angle"], marker=marker, label=kind, s=30 if kind != "verify" else 70)
    ax.axhspan(target - tol, target + tol, color="g", alpha=0.2, label="target +- tolerance")
    for i, a in enumerate(attempts):  # each verification's mean and 95 % interval, over its runs
        d = h[(h["kind"] == "verify") & (h["iteration"] == a["iteration"])]
        x0, x1 = float(d["simulation"].min()), float(d["simulation"].max())
        ax.hlines(a["mean_angle_deg"], x0, x1, colors="k", label="verification mean, 95 % CI" if i == 0 else None)
        if a.get("ci95_deg"):
            ax.fill_between([x0, x1], *a["ci95_deg"], color="k", alpha=0.12)
    ax.set_xlabel("simulation")
    ax.set_ylabel("angle (deg)")
    ax.set_title("Bayesian optimisation history")
    ax.legend(fontsize=8)
    savefig(fig, path)


def _pairs_plot(df: pd.DataFrame, path: Path, target: float) -> None:
    cols = list(df.columns)
    n = len(cols)
    if n < 2:
        return
    fig, axes = plt.subplots(n - 1, n - 1, figsize=(3.2 * (n - 1), 3.0 * (n - 1)), squeeze=False)
    for i in range(1, n):
        for j in range(n - 1):
            ax = axes[i - 1][j]
            if j < i:
                ax.scatter(df[cols[j]], df[cols[i]], s=4, alpha=0.5)
                ax.set_xlabel(cols[j], fontsize=7)
                ax.set_ylabel(cols[i], fontsize=7)
            else:
                ax.axis("off")
    fig.suptitle(f"Parameter sets predicted to give {target:g} deg (GP mean)")
    savefig(fig, path)


def run_bo_stage(config: Config, campaign_dir: Path, evaluator: Evaluator, *, out: Path | None = None,
                 factors: list[str] | None = None, budget: int | None = None,
                 tolerance_percent: float | None = None, target: float | None = None,
                 max_verify: int | None = None, log=lambda msg: None) -> BOSummary:
    """BO on the named factors, else on the PB stage's significant ones (with its ranges; at
    most ``campaign.max_surface_factors`` of them, the largest effects), else on the config's
    ``bo_factors``."""
    from .pb import largest_significant, screened_space

    d = Path(campaign_dir)
    space = config.space
    if PBSummary.exists(d / "pb"):
        pb = PBSummary.read(d / "pb")
        space = screened_space(config, pb)
        factors = factors or largest_significant(pb, config.campaign.max_surface_factors) or None
    factors = factors or config.campaign.bo_factors.split(",")
    target = resolve_target(config.campaign.target_angle_deg, target)
    if tolerance_percent is not None:
        require_tolerance_percent(tolerance_percent)
    return run_bo(config, out or d / "bo", evaluator, factors=factors, space=space, target=target,
                  budget=budget or config.campaign.bo_budget,
                  tolerance_percent=tolerance_percent or config.campaign.bo_tolerance_percent,
                  max_verify=max_verify, log=log)
