"""Central composite design (paper sections 3.3-3.5): the design around the steepest-ascent
optimum, the quadratic response surface, its stationary point and the optimum to the target
inside the design's region."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..analysis.models import fit_rsm, quadratic_matrix, stationary_point
from ..analysis.optimize import closest_to, in_region, profiles, target_family
from ..campaign import Evaluator
from ..config import Config
from ..design.doe import central_composite, rotatable_alpha
from ..errors import AnalysisError, OptionError
from ..responses import read_responses
from ..space import ParameterSpace
from ..verdict import resolve_target
from .artifacts import CCDSummary, Optimum, SteepestSummary
from .common import atomic_stage, predicted_vs_actual, savefig, write_contact_sheet, write_csv
from .replicates import ReplicationPlan, parse_replicates, plan_replicates
from .tables import design_frame, simulate_design, usable

REGIONS = ("design", "factorial")


def region_space(config: Config, region: dict[str, dict[str, float]]) -> ParameterSpace:
    """The factors of ``region`` with coded +-1 at centre +- half_range."""
    space = config.space.subset(list(region))
    for code, r in region.items():
        space = space.with_range(code, r["center"] - r["half_range"], r["center"] + r["half_range"])
    return space


def feasible_region(config: Config, region: dict[str, dict[str, float]],
                    alpha: float) -> tuple[dict[str, dict[str, float]], list[str]]:
    """Shift a CCD region inwards so that its axial points (+-alpha) stay physically admissible
    (a steepest-ascent optimum at the end of the path would put one below zero otherwise)."""
    out, notes = {}, []
    for code, r in region.items():
        f = config.space.factor(code)
        lo, hi, lo_excluded = ParameterSpace.admissible(f.name)
        # keep the axial points a hair inside, so that rounding cannot put one at -3e-17; off an
        # excluded low (an axial point on it would be refused) by 1 % of the span
        lo, hi = lo + (0.01 if lo_excluded else 1e-9) * (hi - lo), hi - 1e-9 * (hi - lo)
        c, h = r["center"], r["half_range"]
        if 2 * alpha * h > hi - lo:
            h = (hi - lo) / (2 * alpha)
        new_c = min(max(c, lo + alpha * h), hi - alpha * h)
        if new_c != c or h != r["half_range"]:
            notes.append(f"{code}: centre {c:.6g} -> {new_c:.6g} so that the axial points stay in "
                         f"[{lo:g}, {hi:g}]")
        out[code] = {"center": new_c, "half_range": h}
    return out, notes


def infer_region(natural: pd.DataFrame) -> dict[str, dict[str, float]]:
    """A replayed CCD's region: centre mid-range, half-range the smallest offset from it (the
    factorial level, inside the axial ones)."""
    region = {}
    for c in natural.columns:
        levels = np.unique(np.round(natural[c].to_numpy(float), 10))
        center = 0.5 * (levels.min() + levels.max())
        dist = np.abs(levels - center)
        dist = dist[dist > 1e-12 * max(1.0, abs(center))]
        if dist.size == 0:
            raise AnalysisError(f"factor {c} has a single level in the responses: it cannot be fitted")
        region[c] = {"center": float(center), "half_range": float(dist.min())}
    return region


def design_of(coded: np.ndarray) -> dict[str, Any]:
    """The data's alpha (the axial points' distance; 1 without axial points), its kind and
    the region in which the surface is supported: the ball of radius alpha for a rotatable
    or circumscribed CCD, the cube for a face-centred one.

    >>> design_of(np.array([[1, 1], [-1, 1], [1.41421, 0], [0, 0]]))["kind"]
    'rotatable'
    """
    coded = np.atleast_2d(np.asarray(coded, float))
    k = coded.shape[1]
    axial = (np.abs(coded) > 1e-6).sum(axis=1) == 1
    alpha = float(np.abs(coded[axial]).max()) if axial.any() else 1.0
    rot = rotatable_alpha(k)
    if abs(alpha - 1.0) < 1e-3:
        kind, shape, bound = "face-centred", "cube", 1.0
    elif abs(alpha - rot) < 1e-3:
        kind, shape, bound = "rotatable", "ball", alpha
    elif alpha > 1:
        kind, shape, bound = "circumscribed", "ball", alpha
    else:
        kind, shape, bound = "inscribed or other", "cube", float(np.abs(coded).max())
    return {"alpha": alpha, "rotatable_alpha": rot, "kind": kind, "region_shape": shape,
            "region_bound_coded": bound}


@atomic_stage
def run_ccd(config: Config, out_dir: Path, *, steepest_dir: Path | None = None,
            factors: list[str] | None = None, responses: Path | None = None, coded: bool = False,
            evaluator: Evaluator | None = None, target: float | None = None,
            region: str = "design", replicates: int | str | None = None) -> CCDSummary:
    """Rotatable CCD, quadratic response surface, optimisation to the target (sections 3.3-3.5).

    ``region``: ``design`` searches the design's own region (the ball of radius alpha of a
    rotatable CCD, the cube of a face-centred one); ``factorial`` the cube +-1. An optimum
    outside the design's region is flagged. ``replicates`` (N or "auto"; default
    ``campaign.replicates``) runs the design in N blocks of shared seeds; the fit then has a
    block term and its pure error comes from every replicate. A replayed file's ``block``
    column is used the same way.
    """
    out_dir = Path(out_dir)
    target = resolve_target(config.campaign.target_angle_deg, target)
    if region not in REGIONS:
        raise OptionError(f"--region {region!r} unknown; use one of {', '.join(REGIONS)}")
    ccd_region: dict[str, dict[str, float]] | None = None
    region_notes: list[str] = []
    spec = parse_replicates(config.campaign.replicates if replicates is None else replicates)
    plan = ReplicationPlan(1, "fixed")
    if responses is not None and spec != 1:
        raise OptionError("--replicates applies to simulated designs; a replayed file holds its "
                          "replicates as rows (with a 'block' column for their blocks)")
    if steepest_dir is not None and SteepestSummary.exists(steepest_dir):
        ccd_region = SteepestSummary.read(steepest_dir).ccd_region
    if responses is not None:
        keys = factors or (list(ccd_region) if ccd_region else None)
        base = config.space.subset(keys) if keys else config.space
        resp = read_responses(responses, base, coded=coded, factors=keys,
                              coded_limit=lambda k: max(rotatable_alpha(k), math.sqrt(k)))
        if coded:
            space = config.space.subset(list(resp.coded.columns)) if not ccd_region \
                else region_space(config, ccd_region)
            coded_x = resp.coded
        else:
            ccd_region = ccd_region or infer_region(resp.natural)
            space = region_space(config, ccd_region)
            coded_x = pd.DataFrame(space.to_coded(resp.natural.to_numpy(float)), columns=space.codes)
        natural = pd.DataFrame(space.to_natural(coded_x.to_numpy(float)), columns=space.codes)
        # the file's own run numbers where it has them (warnings and drops name runs by them)
        table = pd.DataFrame({"run": resp.extra["run"].to_numpy() if "run" in resp.extra
                              else np.arange(1, len(resp.angle) + 1)})
        for c in space.codes:
            table[c] = natural[c]
        for c in space.codes:
            table[f"{c}_coded"] = coded_x[c].to_numpy()
        if "point_type" in resp.extra:
            table["point_type"] = resp.extra["point_type"].to_numpy()
        if "block" in resp.extra:
            table["block"] = resp.extra["block"].to_numpy()
        table["angle"] = resp.angle
        table["status"] = "replayed"
        design = table.drop(columns=["angle", "status"])
        dropped_extra = list(resp.dropped)
    else:
        if evaluator is None:
            raise AnalysisError("ccd needs either --responses or a simulator")
        if ccd_region is None:
            if not factors:
                raise AnalysisError("no CCD region: run `strawcal steepest` first, or name --factors "
                                    "to use their config ranges")
            sub = config.space.subset(factors)
            ccd_region = {f.code: {"center": f.center, "half_range": f.half_range} for f in sub.factors}
        ccd_region, region_notes = feasible_region(config, ccd_region, rotatable_alpha(len(ccd_region)))
        space = region_space(config, ccd_region)
        coded_m, kinds = central_composite(len(space), config.campaign.ccd_center_points)
        design = design_frame(space, coded_m, {"point_type": kinds})
        write_csv(out_dir / "design.csv", design)
        model = np.column_stack([np.ones(len(coded_m)),
                                 quadratic_matrix(coded_m, space.codes).to_numpy()])
        plan = plan_replicates(spec, config, space, model, evaluator,
                               config.campaign.significance_level, "CCD")
        table = simulate_design(config, space, design, space.to_natural(coded_m), evaluator, "CCD",
                                plan.replicates)
        dropped_extra = []
    write_csv(out_dir / "design.csv", design)
    write_csv(out_dir / "results.csv", table)
    write_contact_sheet(out_dir, table.to_dict("records"), "CCD: the final piles")
    k = len(space)
    n_terms = 1 + 2 * k + k * (k - 1) // 2
    good, dropped = usable(table, n_terms + 1, "CCD")
    X = good[[f"{c}_coded" for c in space.codes]].copy()
    X.columns = space.codes
    blocks = good["block"].to_numpy() if "block" in good and good["block"].nunique() > 1 else None
    rsm = fit_rsm(X, good["angle"].to_numpy(), space, blocks=blocks)
    write_csv(out_dir / "anova.csv", rsm.anova)

    info = design_of(X.to_numpy(float))
    shape, bound = ((info["region_shape"], info["region_bound_coded"]) if region == "design"
                    else ("cube", 1.0))
    info.update(search_region=f"{'ball of radius' if shape == 'ball' else 'cube +-'} {bound:.5g} (coded)",
                search_shape=shape, search_bound_coded=bound)
    optimum = optimise_to_target(rsm.predict_coded, space, target, config, shape=shape, bound=bound,
                                 design=info, pi=rsm.prediction_interval, seed=config.campaign.seed)
    stat = stationary_point(rsm.coefficients_coded, space.codes)
    if stat["coded"] is not None:
        xs = np.array([stat["coded"][c] for c in space.codes])
        stat["natural"] = dict(zip(space.names, map(float, space.to_natural(xs[None, :])[0]), strict=True))
        stat["inside_design_region"] = bool(in_region(xs[None, :], info["region_bound_coded"],
                                                      info["region_shape"])[0])
    _ccd_figures(rsm, space, X.to_numpy(float), good["angle"].to_numpy(), out_dir, target)
    warnings_ = []
    model_p = float(rsm.anova.iloc[0]["p"])
    if not model_p < 0.05:
        warnings_.append(f"the quadratic model is not significant (p = {model_p:.3g}): noise dominates "
                         "the response at this fidelity; the optimum is not trustworthy")
    if rsm.adeq_precision < 4:
        warnings_.append(f"adequate precision {rsm.adeq_precision:.2f} is below 4 (Design-Expert's "
                         "threshold): the signal does not stand out of the noise")
    if rsm.leverage_one:
        runs = ", ".join(str(good["run"].iloc[i]) for i in rsm.leverage_one)
        warnings_.append(f"predicted R2 and PRESS are undefined: run(s) {runs} have leverage 1 (each alone "
                         "pins a model term, so leaving it out predicts nothing), usually because runs "
                         "beside them were dropped; add replicates, or rerun the dropped points")
    elif rsm.pred_r2 < 0:
        warnings_.append(f"predicted R2 is negative ({rsm.pred_r2:.3f}): the model predicts new runs worse "
                         "than their mean; add replicates, use a higher fidelity, or `campaign --method bo`")
    if not optimum.inside_design_region:
        warnings_.append(optimum.message)
    summary = CCDSummary(
        source=str(responses) if responses else "simulated", target_angle_deg=float(target),
        factors=space.codes, factor_names={f.code: f.name for f in space.factors},
        region={f.code: {"center": f.center, "half_range": f.half_range, "low": f.low, "high": f.high}
                for f in space.factors},
        design=info, stationary_point=stat, n_runs=int(len(table)), n_used=int(len(good)),
        r2=rsm.r2, adj_r2=rsm.adj_r2, pred_r2=rsm.pred_r2, press=rsm.press,
        cv_percent=rsm.cv_percent, adeq_precision=rsm.adeq_precision, std_dev=rsm.std_dev,
        mean=rsm.mean, lack_of_fit=rsm.lack_of_fit,
        coefficients_coded=rsm.coefficients_coded.to_dict(),
        coefficients_natural=rsm.coefficients_natural.to_dict(),
        equation_coded=rsm.equation("coded"), equation_natural=rsm.equation("natural"),
        optimum=optimum, warnings=warnings_, region_adjustments=region_notes,
        dropped=dropped + dropped_extra,
        replication={**plan.to_json(), "blocks_in_fit": blocks is not None})
    summary.write(out_dir)
    return summary


def optimise_to_target(predict, space: ParameterSpace, target: float, config: Config, *,
                       shape: str, bound: float, design: dict[str, Any], pi=None,
                       seed: int = 0) -> Optimum:
    """The target-surface point closest to the design centre, inside the search region, and
    the family of points that hit the target; flagged when outside the design's region."""
    k = len(space)
    fam = target_family(predict, k, target, bound=bound, shape=shape, seed=seed)
    details: dict[str, Any] = {"reachable_range_deg": [fam.reachable_min, fam.reachable_max],
                               "search_region": design["search_region"]}
    if not fam.reachable or len(fam.points) == 0:
        nearest = fam.reachable_min if target < fam.reachable_min else fam.reachable_max
        return Optimum(model="rsm", reachable=False, details=details, message=(
            f"the target {target:g} deg is outside what the model predicts inside the "
            f"{design['search_region']} ({fam.reachable_min:.2f}-{fam.reachable_max:.2f} deg); the "
            f"nearest reachable angle is {nearest:.2f} deg. No optimum is reported outside the region."))
    measured_coded = space.to_coded(np.array([f.default for f in space.factors])[None, :])[0]
    i_center = closest_to(fam.points, np.zeros(k))
    i_meas = closest_to(fam.points, measured_coded)

    def describe(i):
        xc = fam.points[i]
        d = {"parameters": dict(zip(space.names, map(float, space.to_natural(xc[None, :])[0]), strict=True)),
             "coded": dict(zip(space.codes, map(float, xc), strict=True)),
             "predicted_angle_deg": float(predict(xc[None, :])[0])}
        if pi is not None:
            _, lo, hi = pi(xc[None, :])[0]
            d["prediction_interval_95"] = [float(lo), float(hi)]
        return d

    nat_all = space.to_natural(fam.points)
    best = describe(i_center)
    inside = bool(in_region(fam.points[i_center][None, :], design["region_bound_coded"],
                            design["region_shape"])[0])
    details.update(
        best=best, closest_to_measured=describe(i_meas),
        measured_reference={f.name: f.default for f in space.factors},
        family={"n_points": int(len(fam.points)),
                "ranges": {f.name: [float(nat_all[:, j].min()), float(nat_all[:, j].max())]
                           for j, f in enumerate(space.factors)},
                "correlations": pd.DataFrame(nat_all, columns=space.names).corr().round(3).to_dict()
                if len(fam.points) > 2 else {}})
    lo_c, hi_c = np.full(k, -bound), np.full(k, bound)
    details["profiles"] = profiles(lambda X: predict(space.to_coded(X)), space.to_natural(lo_c[None, :])[0],
                                   space.to_natural(hi_c[None, :])[0],
                                   [best["parameters"][n] for n in space.names], space.names)
    return Optimum(
        model="rsm", reachable=True, parameters=best["parameters"],
        predicted_angle_deg=best["predicted_angle_deg"], inside_design_region=inside,
        rule=f"the target-surface point closest to the design centre (coded distance), searched in the "
             f"{design['search_region']}", details=details,
        message="" if inside else (
            f"the optimum lies outside the {design['kind']} design's region ("
            f"{'ball of radius' if design['region_shape'] == 'ball' else 'cube +-'} "
            f"{design['region_bound_coded']:.4g}, coded): the surface is extrapolated there"))


def _ccd_figures(rsm, space: ParameterSpace, X: np.ndarray, y: np.ndarray, out: Path, target: float):
    k = len(space)
    t = np.linspace(-1, 1, 41)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for j, f in enumerate(space.factors):
        pts = np.zeros((len(t), k))
        pts[:, j] = t
        ax.plot(t, rsm.predict_coded(pts), label=f"{f.code}: {f.name}")
    ax.axhline(target, color="k", ls="--", lw=1)
    ax.set_xlabel("deviation from the reference point (coded)")
    ax.set_ylabel("predicted angle (deg)")
    ax.set_title("Perturbation")
    ax.legend(fontsize=7)
    savefig(fig, out / "perturbation.png")
    for a, b in itertools.combinations(range(k), 2):
        g1, g2 = np.meshgrid(t, t)
        pts = np.zeros((g1.size, k))
        pts[:, a], pts[:, b] = g1.ravel(), g2.ravel()
        z = rsm.predict_coded(pts).reshape(g1.shape)
        fa, fb = space.factors[a], space.factors[b]
        nat = space.to_natural(pts)
        na, nb = nat[:, a].reshape(g1.shape), nat[:, b].reshape(g1.shape)
        fig = plt.figure(figsize=(10, 4))
        ax1 = fig.add_subplot(1, 2, 1)
        cs = ax1.contourf(na, nb, z, levels=14, cmap="viridis")
        ax1.contour(na, nb, z, levels=[target], colors="r")
        fig.colorbar(cs, ax=ax1, label="angle (deg)")
        ax1.set_xlabel(fa.name)
        ax1.set_ylabel(fb.name)
        ax1.set_title(f"{fa.code}-{fb.code} contour (red: target), others at centre")
        ax2 = fig.add_subplot(1, 2, 2, projection="3d")
        ax2.plot_surface(na, nb, z, cmap="viridis")
        ax2.set_xlabel(fa.code)
        ax2.set_ylabel(fb.code)
        ax2.set_zlabel("angle")
        savefig(fig, out / f"surface_{fa.code}{fb.code}.png")
    predicted_vs_actual(y, {"quadratic RSM": rsm.predict_coded(X)}, out / "predicted_vs_actual.png",
                        "CCD: predicted vs actual")
