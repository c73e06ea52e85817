"""Multi-fidelity calibration: a cheap fidelity maps the response, the dear one corrects it.

Model (autoregressive co-kriging, Kennedy & O'Hagan 2000): f_high(x) = rho * f_low(x) +
delta(x), with a GP for f_low on the low-fidelity runs and a GP for delta on the residuals
y_high - rho * mu_low(x_high); rho maximises delta's marginal likelihood over a grid once
the high fidelity has 6 points (before that rho = 1: three points cannot tell rho from a
trend of delta, and a wrong rho sent early verifications astray in the benchmark). Both
GPs are ``strawcal.surrogate.gp`` (scikit-learn): the problem has 1-3 inputs and tens of
points, where an exact GP per fidelity is cheap and its pieces (rho, each noise level) can be
reported; botorch's multi-fidelity models would add a second GP stack for no gain here.

Loop, with the budget in cost units (one run costs its fidelity's cost):
1. a Latin hypercube of k + 3 points at the low fidelity and 3 of them at the high one;
2. the target set of the high-fidelity mean; its point closest to the measured values (else
   the centre) is the candidate. When its high-fidelity latent sd is below half the goal
   half-width, it is verified at the high fidelity only, with as many fresh seeds as the
   noise needs for a 95 % CI half-width of ``ci_half_width_deg`` (``seeds_for_half_width``).
   A verdict of verified or consistent (``strawcal.verdict``; the j-th set's equivalence at
   ``sequential_alpha(j)`` = 5 %/(j (j + 1)), so that a false ``verified`` over all sets
   stays under 5 %) at that width ends the search;
   the runs join the data. Of several sets the summary stands by the best
   (``strawcal.verdict.best_attempt``, those at the goal's width first) and lists them all;
3. otherwise a batch: the straddle points 1.96 sd - |mu - target| of the high-fidelity
   posterior (spread apart), each at the fidelity whose share of the predictive variance
   per unit cost is larger: rho^2 var_low / cost_low against var_delta / cost_high. Once the
   budget left cannot pay for a verification (two high-fidelity runs), the search stops.
4. when the target lies outside the high-fidelity posterior's 95 % band everywhere in the
   search box, a batch of high-fidelity runs measures the point where the band comes
   closest; once that point has been measured and the band still misses, the search stops
   and the summary's ``out_of_range`` names the bound to widen, rather than spending the
   budget on runs that cannot reach the target.

The fits and the verification take heaps only: a column that stood has no angle, and one
that partly stood (``strawcal.verdict.partly_standing``) keeps its angle in ``history.csv``
(column ``partly_standing``) but stays out of the model, as out of the verdict's mean. At
standard one such lump (53.96 deg at G = 0.172, among heaps of 35-46 deg) made G's effect
look steep (docs/standard_probes.md).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import qmc

from ..analysis.optimize import parameter_intervals, profiles, target_family
from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, OptionError
from ..space import ParameterSpace
from ..surrogate.gp import fit_gp, latent_predict, noise_sd
from ..verdict import (
    best_attempt,
    ci95_half_width,
    heap_angles,
    require_positive,
    require_tolerance_percent,
    resolve_target,
    seeds_for_half_width,
    sequential_alpha,
    verdict_of_runs,
)
from .artifacts import MFBOSummary, Optimum, out_of_range_sentence
from .bo import reference_point
from .common import atomic_stage, heap_mask, history_row, write_contact_sheet, write_csv

# seconds per run on the 2-core build machine (README fidelity table): the default costs
MEASURED_RUN_S = {"tiny": 4.8, "quick": 15.6, "standard": 600.0}
RHO_GRID = np.linspace(0.25, 2.0, 15)
MIN_HIGH_FOR_RHO = 6


def default_costs(fidelities: list[str]) -> dict[str, float]:
    """Relative costs from the measured run times, the cheapest fidelity 1.

    >>> default_costs(["quick", "standard"])["standard"]
    38.46153846153846
    """
    missing = [f for f in fidelities if f not in MEASURED_RUN_S]
    if missing:
        from ..errors import ConfigError
        raise ConfigError(f"no measured run time for fidelity {', '.join(missing)}; give --costs "
                          "NAME=COST,... (relative cost per run)")
    return {f: MEASURED_RUN_S[f] / MEASURED_RUN_S[fidelities[0]] for f in fidelities}


class CoKriging:
    """f_high = rho f_low + delta on coded inputs."""

    def __init__(self, x_low, y_low, x_high, y_high, seed: int = 0):
        self.low = fit_gp(x_low, y_low, seed)
        mu_h = latent_predict(self.low, x_high)[0]
        if len(y_high) < 3:  # too few for a GP of delta: a constant offset at rho = 1
            self.rho, self.delta = 1.0, None
            self.offset = float(np.mean(y_high - mu_h)) if len(y_high) else 0.0
            self.delta_sd = float(np.std(y_high - mu_h, ddof=1)) if len(y_high) > 1 else 5.0
            return
        best = None
        # rho is fitted once the high fidelity has points enough to tell it from delta's trend
        for rho in (RHO_GRID if len(y_high) >= MIN_HIGH_FOR_RHO else [1.0]):
            g = fit_gp(x_high, y_high - rho * mu_h, seed)
            # the likelihood of the residuals in degrees (normalize_y fits them rescaled)
            lml = g.log_marginal_likelihood_value_ - len(y_high) * math.log(g._y_train_std)
            if best is None or lml > best[0]:
                best = (lml, rho, g)
        _, self.rho, self.delta = best
        self.offset, self.delta_sd = 0.0, 0.0

    def predict(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """High-fidelity latent mean and sd, and the variance parts: rho^2 var_low, var_delta."""
        x = np.atleast_2d(x)
        mu_l, sd_l = latent_predict(self.low, x)
        if self.delta is None:
            mu_d, var_d = np.full(len(x), self.offset), np.full(len(x), self.delta_sd**2)
        else:
            m, s = latent_predict(self.delta, x)
            mu_d, var_d = m, s**2
        var_l = (self.rho * sd_l) ** 2
        return self.rho * mu_l + mu_d, np.sqrt(var_l + var_d), var_l, var_d

    def noise_high(self) -> float:
        return noise_sd(self.delta) if self.delta is not None else self.delta_sd


EDGE_RADIUS = 0.15  # coded distance within which a high-fidelity run measured a point
N_INIT_HIGH = 3  # initial design points also run at the high fidelity (two fidelities)


def _out_of_range(predict, space: ParameterSpace, target: float, tol: float, seed: int) -> dict[str, Any] | None:
    """Where the high-fidelity 95 % band (latent mean +- 1.96 sd) misses target +- tol over
    the whole box: the side the target lies on and the point where the band comes closest;
    None when the band reaches the target somewhere."""
    k = len(space)
    x = np.vstack([qmc.scale(qmc.Sobol(k, scramble=True, seed=seed).random(1024), -1, 1),
                   np.array(list(itertools.product((-1.0, 1.0), repeat=k)))])
    mu, sd = predict(x)[:2]
    upper, lower = mu + 1.96 * sd, mu - 1.96 * sd
    if upper.max() < target - tol:
        j, side, bound = int(np.argmax(upper)), "above", float(upper.max())
    elif lower.min() > target + tol:
        j, side, bound = int(np.argmin(lower)), "below", float(lower.min())
    else:
        return None
    band = upper if side == "above" else -lower
    # per factor, the face of the box (coded beyond +-0.9) where the band comes closer to the target
    at = [f"parameters.{f.name}.{'high' if band[x[:, i] >= 0.9].max() >= band[x[:, i] <= -0.9].max() else 'low'}"
          for i, f in enumerate(space.factors)]
    return {"side": side, "coded": x[j].tolist(),
            "parameters": dict(zip(space.names, map(float, space.to_natural(x[j][None, :])[0]), strict=True)),
            "predicted_angle_deg": float(mu[j]), "bound95_deg": bound, "bounds_to_widen": at}


def _half_width(angles: np.ndarray) -> float:
    return ci95_half_width(float(angles.std(ddof=1)), len(angles)) if len(angles) > 1 else math.inf


def _clearly_off(angles: np.ndarray, target: float, tol: float) -> bool:
    """Whether a verification set under way may stop: at least 3 heaps whose mean lies
    farther than the tolerance and 3 standard errors from the target, with a 95 % half-width
    under half that distance. The tolerance counts: a mean inside it is never cut short
    (before 2026-12-25 a tight set 0.3 deg off a +-0.42 deg tolerance was).

    >>> _clearly_off(np.array([42.55, 42.6, 42.65]), 42.3, 0.42), _clearly_off(np.array([42.55, 42.6, 42.65]), 42.3, 0.1)
    (False, True)
    """
    if len(angles) < 3:
        return False
    d = abs(float(angles.mean()) - target)
    return d - tol - 3 * float(angles.std(ddof=1)) / math.sqrt(len(angles)) > 0 and _half_width(angles) < d / 2


def _fit(x_low, y_low, x_high, y_high, two: bool, seed: int):
    """(predict, high-fidelity noise sd, rho): co-kriging over two fidelities, else a GP."""
    if two:
        m = CoKriging(x_low, y_low, x_high, y_high, seed)
        return m.predict, m.noise_high(), m.rho
    gp = fit_gp(x_high, y_high, seed)

    def predict(x):
        mu, sd = latent_predict(gp, x)
        return mu, sd, np.zeros_like(sd), sd**2
    return predict, noise_sd(gp), 1.0


def mfbo_evaluators(evaluator: Evaluator, fidelities: list[str]) -> dict[str, Evaluator]:
    """The evaluators ``run_mfbo`` takes, one per fidelity (cheap first), from the campaign's.

    Every mfbo run has a seed of its own, so a shared packing would be filled for one run
    only: each run fills its own, which also skips the packing's re-settle.
    """
    return {f: evaluator.at_fidelity(f, shared_packings=False) for f in fidelities}


def _check_budget(budget: float, n_init: int, low: str, high: str, costs: dict[str, float]) -> None:
    """Refuse a budget that cannot pay for the initial design and the smallest verification
    (2 runs at ``high``) before any run: the initial runs would spend it and stop unverified.

    >>> _check_budget(200, 4, "quick", "standard", {"quick": 1, "standard": 38})
    >>> _check_budget(100, 4, "quick", "standard", {"quick": 1, "standard": 38})
    Traceback (most recent call last):
    ...
    strawcal.errors.OptionError: --budget 100 cannot pay for the initial design (4 quick runs and 3 standard runs, cost 118) and the smallest verification (2 standard runs, cost 76); give --budget 194 or more
    """
    runs = {high: n_init} if low == high else {low: n_init, high: N_INIT_HIGH}
    initial = sum(n * costs[f] for f, n in runs.items())
    least = initial + 2 * costs[high]
    if budget < least:
        raise OptionError(f"--budget {budget:g} cannot pay for the initial design ("
                          + " and ".join(f"{n} {f} runs" for f, n in runs.items())
                          + f", cost {initial:g}) and the smallest verification (2 {high} runs, cost "
                          f"{2 * costs[high]:g}); give --budget {math.ceil(least)} or more")


@atomic_stage
def run_mfbo(config: Config, out_dir: Path, evaluators: dict[str, Evaluator], *, factors: list[str],
             costs: dict[str, float], space: ParameterSpace | None = None, target: float | None = None,
             tolerance_percent: float = 1.0, budget: float = 400.0, ci_half_width_deg: float = 2.0,
             max_verify: int = 40, seed: int | None = None, batch: int | None = None,
             log=lambda msg: None) -> MFBOSummary:
    """Calibrate ``factors`` with runs at two fidelities (``evaluators``: low first, then high;
    one fidelity is single-fidelity BO with the same rules), within ``budget`` cost units."""
    names = list(evaluators)
    if not 1 <= len(names) <= 2:
        raise OptionError(f"--fidelities needs one or two fidelities, got {', '.join(names)}")
    low, high = names[0], names[-1]
    if any(not (c > 0 and math.isfinite(c)) for c in costs.values()) or set(costs) != set(names):
        raise OptionError(f"costs {costs} must give each fidelity ({', '.join(names)}) a positive cost")
    if len(names) == 2 and costs[low] > costs[high]:
        raise OptionError(f"--fidelities {low},{high} names the dearer fidelity first ({low} costs "
                          f"{costs[low]:g} a run, {high} {costs[high]:g}); name the cheap one first: "
                          f"{high},{low}")
    require_positive("--ci-half-width", ci_half_width_deg, "2")
    require_tolerance_percent(tolerance_percent)
    target = resolve_target(config.campaign.target_angle_deg, target)
    tol = target * tolerance_percent / 100.0
    seed = config.campaign.seed if seed is None else int(seed)
    space = (space or config.space).subset(factors)
    k = len(space)
    _check_budget(budget, k + 3, low, high, costs)
    batch = batch or max(1, evaluators[high].jobs or 2)
    measured = {f.code for f in space.factors if f.code in config.measured}
    ref, weights = reference_point(space, measured)
    history: list[dict[str, Any]] = []
    next_seed = [seed]
    spent = [0.0]

    def simulate(points_coded, fidelity, kind, iteration, seeds=None):
        nat = space.to_natural(np.atleast_2d(points_coded))
        pts = [dict(zip(space.codes, map(float, row), strict=True)) for row in nat]
        if seeds is None:
            seeds = list(range(next_seed[0], next_seed[0] + len(pts)))
            next_seed[0] += len(pts)
        res = evaluators[fidelity].evaluate(pts, seeds, f"MFBO {kind} {iteration} ({fidelity})")
        for xc, xn, r in zip(np.atleast_2d(points_coded), nat, res, strict=True):
            history.append({"simulation": len(history) + 1, "iteration": iteration, "kind": kind,
                            "fidelity": fidelity, "cost": costs[fidelity], "seed": r["seed"],
                            **{f"{c}_coded": float(v) for c, v in zip(space.codes, xc, strict=True)},
                            **{c: float(v) for c, v in zip(space.codes, xn, strict=True)},
                            **history_row(r), "reason": r.get("reason", ""), "run_dir": r.get("run_dir", "")})
            spent[0] += costs[fidelity]
        write_csv(out_dir / "history.csv", pd.DataFrame(history))
        return res

    init = qmc.scale(qmc.LatinHypercube(k, seed=seed).random(k + 3), -1, 1)
    if low != high:
        simulate(init, low, "initial", 0)
    simulate(init[:N_INIT_HIGH] if low != high else init, high, "initial", 0)
    out_of_range: dict[str, Any] | None = None
    attempts: list[dict[str, Any]] = []
    iteration, predict, sigma_h, rho = 0, None, None, 1.0
    while spent[0] < budget:
        iteration += 1
        h = pd.DataFrame(history)
        ok = heap_mask(h)
        lo_rows, hi_rows = h[ok & (h["fidelity"] == low)], h[ok & (h["fidelity"] == high)]
        cols = [f"{c}_coded" for c in space.codes]
        if low == high:
            lo_rows = hi_rows
        if len(lo_rows) < 3:
            raise AnalysisError(f"only {len(lo_rows)} runs at {low} gave an angle; see "
                                f"{out_dir / 'history.csv'}")
        predict, sigma_h, rho = _fit(lo_rows[cols].to_numpy(float), lo_rows["angle"].to_numpy(float),
                                     hi_rows[cols].to_numpy(float), hi_rows["angle"].to_numpy(float),
                                     low != high, seed)
        fam = target_family(lambda z, p=predict: p(z)[0], k, target, bound=1.0, tol=0.05, n_samples=1024,
                            seed=seed + iteration)
        cand = None
        if fam.reachable and len(fam.points):
            d = np.sqrt((((fam.points - ref) ** 2) * weights).sum(axis=1))
            cand = fam.points[int(np.argmin(d))]
        left = budget - spent[0]
        edge = _out_of_range(predict, space, target, tol, seed + iteration) if cand is None else None
        if edge is not None:
            tried = h[h["fidelity"] == high]  # standing or failed runs there count as tried
            near = tried[np.linalg.norm(tried[cols].to_numpy(float) - np.array(edge["coded"]), axis=1) <= EDGE_RADIUS]
            got = near.loc[heap_mask(near), "angle"]
            edge["n_measured"], edge["n_tried"] = len(got), len(near)
            edge["measured_mean_deg"] = float(got.mean()) if len(got) else None
            if len(near) < batch and left >= batch * costs[high]:
                log(f"  the target looks out of range at {high}; measuring the nearest point "
                    f"({', '.join(f'{n} = {v:.4g}' for n, v in edge['parameters'].items())}) there")
                simulate(np.repeat(np.array(edge["coded"])[None, :], batch, axis=0), high, "edge", iteration)
                continue
            out_of_range = edge
            log("  stopped: " + out_of_range_sentence(edge, target, high))
            break
        n_need = min(max_verify, max(3, seeds_for_half_width(sigma_h, ci_half_width_deg, most=max_verify)))
        confident = cand is not None and predict(cand[None, :])[1][0] <= ci_half_width_deg / 2
        reserve = cand is not None and left < (n_need + batch) * costs[high]
        if (confident or reserve) and left >= 2 * costs[high]:
            n_v = int(min(n_need, left // costs[high]))
            vseeds = [seed + 100_000 + len(history) + i for i in range(n_v)]
            res = []
            while True:
                chunk = vseeds[len(res):len(res) + batch]
                res += simulate(np.repeat(cand[None, :], len(chunk), axis=0), high, "verify", iteration, chunk)
                got = np.array(heap_angles(res))
                if _clearly_off(got, target, tol):
                    break
                if len(res) >= n_v:
                    # sized by the model's noise; the set's own scatter says whether it needs more
                    more = (len(got) >= 3 and _half_width(got) > ci_half_width_deg
                            and len(res) < max_verify and budget - spent[0] >= batch * costs[high])
                    if not more:
                        break
                    n_v = min(max_verify, len(res) + batch)
                    vseeds += [seed + 100_000 + len(history) + i for i in range(batch)]
            angles = np.array(heap_angles(res))
            v = verdict_of_runs(res, config.target(), tol, sequential_alpha(len(attempts) + 1))
            width = _half_width(angles)
            attempt = {"iteration": iteration, "fidelity": high, "coded": cand.tolist(),
                       "parameters": dict(zip(space.names, map(float, space.to_natural(cand[None, :])[0]),
                                              strict=True)),
                       "predicted_angle_deg": float(predict(cand[None, :])[0][0]),
                       "verdict": v.verdict, "mean_angle_deg": v.mean_angle_deg,
                       "sd_angle_deg": v.sd_angle_deg, "n_ok": v.n_ok, "n_standing": v.n_standing,
                       "n_partly_standing": v.n_partly_standing,
                       "ci95_deg": v.ci95_deg,
                       "ci95_half_width_deg": width, "tolerance_deg": tol, "equivalence": v.to_json(),
                       "why": "confident" if confident else "budget reserve"}
            attempts.append(attempt)
            log(f"  verification {iteration} at {high}: {v.sentence()} (half-width {width:.2f} deg)")
            if v.verdict in ("verified", "consistent") and width <= ci_half_width_deg:
                break
            continue
        if left < 2 * costs[high]:
            break  # no verification could follow: an exploration would only spend the rest
        # exploration: straddle points of the high-fidelity posterior, each at its fidelity
        cands = qmc.scale(qmc.Sobol(k, scramble=True, seed=seed + 7 * iteration).random(512), -1, 1)
        mu, sd, var_l, var_d = predict(cands)
        score = 1.96 * sd - np.abs(mu - target)
        chosen: list[int] = []
        for j in np.argsort(-score):
            if all(np.linalg.norm(cands[j] - cands[i]) > 0.15 for i in chosen):
                chosen.append(int(j))
            if len(chosen) == batch:
                break
        plan, planned = [], spent[0]
        for j in chosen:
            fid = high if low == high or var_d[j] / costs[high] >= var_l[j] / costs[low] else low
            if planned + costs[fid] > budget:
                fid = low if planned + costs[low] <= budget else None
            if fid is None:
                break
            plan.append((j, fid, next_seed[0] + len(plan)))
            planned += costs[fid]
        next_seed[0] += len(plan)
        for fid in dict.fromkeys(f for _, f, _ in plan):  # one parallel batch per fidelity
            group = [(j, run_seed) for j, f, run_seed in plan if f == fid]
            simulate(cands[[j for j, _ in group]], fid, "explore", iteration, [s for _, s in group])
    h = pd.DataFrame(history)
    per = {f: {"simulations": int((h["fidelity"] == f).sum()), "cost": float(h.loc[h["fidelity"] == f, "cost"].sum())}
           for f in names}
    # the set the search stands by: a later set cut short by the budget does not displace a fuller one
    verification = best_attempt(attempts, target, ci_half_width_deg)
    intervals, profs = {}, {}
    if verification and verification["ci95_deg"]:
        def pred_nat(X, p=predict):
            return p(space.to_coded(X))[0]
        x_opt = [verification["parameters"][n] for n in space.names]
        profs = profiles(pred_nat, [f.low for f in space.factors], [f.high for f in space.factors], x_opt,
                         space.names)
        half = 0.5 * (verification["ci95_deg"][1] - verification["ci95_deg"][0])
        intervals = parameter_intervals(profs, verification["parameters"], target, half)
    success = bool(verification and verification["verdict"] in ("verified", "consistent")
                   and verification["ci95_half_width_deg"] <= ci_half_width_deg)
    summary = MFBOSummary(
        factors=space.codes, fidelities=names, costs=costs, target_angle_deg=target, tolerance_deg=tol,
        budget=budget, cost_used=float(spent[0]), per_fidelity=per, ci_half_width_goal_deg=ci_half_width_deg,
        success=success, rho=float(rho),
        noise={"high_sd_deg": float(sigma_h) if sigma_h is not None else None},
        verification=verification, attempts=attempts,
        parameters=verification["parameters"] if verification else None,
        parameter_intervals=intervals, out_of_range=out_of_range,
        optimum=Optimum(model="co-kriging" if low != high else "gp", reachable=True,
                        parameters=verification["parameters"],
                        predicted_angle_deg=verification["predicted_angle_deg"],
                        details={"profiles": profs}) if verification else None)
    write_contact_sheet(out_dir, [h for h in history if h["fidelity"] == high],
                        f"MFBO: the final piles at {high}")
    summary.write(out_dir)
    return summary
