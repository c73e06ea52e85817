"""Plackett-Burman screening, steepest ascent and the central composite design stages.

Each stage designs in coded units, gets responses (simulated through an Evaluator, or
replayed from a CSV), analyses them and writes design.csv, results.csv, anova.csv (where
there is one), summary.json and figures into its output directory.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..analysis.models import fit_rsm, pb_anova
from ..analysis.optimize import closest_to, target_family
from ..campaign import Evaluator
from ..config import Config
from ..design.doe import central_composite, plackett_burman, rotatable_alpha, steepest_ascent_path
from ..errors import AnalysisError, InputError
from ..responses import read_responses
from ..space import ParameterSpace
from .common import (
    atomic_stage,
    line_plot,
    pareto_chart,
    predicted_vs_actual,
    read_summary,
    results_table,
    savefig,
    usable,
    write_csv,
    write_summary,
)

MIN_SURFACE_FACTORS = 2  # a CCD needs at least two factors (strawcal.design.doe.ccd_design)


def _simulate_design(config: Config, space: ParameterSpace, natural: np.ndarray,
                     evaluator: Evaluator, label: str) -> list[dict]:
    """Common random numbers across the design (one seed), but replicated points (the CCD
    centre) get successive seeds, so that replicates are independent runs (pure error)."""
    points = [dict(zip(space.codes, map(float, row), strict=True)) for row in natural]
    seen: dict[tuple, int] = {}
    seeds = []
    for row in natural:
        key = tuple(np.round(row, 12))
        seeds.append(config.campaign.seed + seen.get(key, 0))
        seen[key] = seen.get(key, 0) + 1
    return evaluator.evaluate(points, seeds, label)


def _design_frame(space: ParameterSpace, coded: np.ndarray, extra: dict[str, Any] | None = None):
    nat = space.to_natural(coded)
    df = pd.DataFrame({"run": np.arange(1, len(coded) + 1)})
    for j, f in enumerate(space.factors):
        df[f.code] = nat[:, j]
    for j, f in enumerate(space.factors):
        df[f"{f.code}_coded"] = coded[:, j]
    for k, v in (extra or {}).items():
        df[k] = v
    return df


def _replay_table(resp, space: ParameterSpace, extra_cols: dict | None = None) -> pd.DataFrame:
    df = pd.DataFrame({"run": np.arange(1, len(resp.angle) + 1)})
    for f in space.factors:
        df[f.code] = resp.natural[f.code].to_numpy()
    for f in space.factors:
        df[f"{f.code}_coded"] = resp.coded[f.code].to_numpy()
    for k, v in (extra_cols or {}).items():
        df[k] = v
    df["angle"] = resp.angle
    df["status"] = "replayed"
    return df


# ----------------------------------------------------------------------------- PB

def _narrow_for_standing(space: ParameterSpace, table: pd.DataFrame, standing: pd.Series):
    """Halve the range of the factor whose level best separates standing from collapsed runs.

    For each factor: (standing runs at +1) - (standing runs at -1); the factor with the
    largest |difference| loses the half of its range on the standing side.
    """
    best, score = None, 0
    for f in space.factors:
        lv = table[f"{f.code}_coded"].to_numpy()
        d = int(((lv > 0) & standing).sum() - ((lv < 0) & standing).sum())
        if abs(d) > abs(score):
            best, score = f, d
    if best is None:
        raise AnalysisError(f"{int(standing.sum())} of {len(table)} screening runs stood (the column did "
                            "not collapse) at high and low levels alike: the material is too cohesive "
                            "for this fidelity; lower the surface-energy range or use a larger fidelity")
    lo, hi = (best.low, best.center) if score > 0 else (best.center, best.high)
    note = {"factor": best.code, "name": best.name, "from": [best.low, best.high], "to": [lo, hi],
            "standing_runs": int(standing.sum()), "association": score,
            "reason": f"{int(standing.sum())} runs stood; {score:+d} more of them at the "
                      f"{'high' if score > 0 else 'low'} level of {best.code}"}
    return space.with_range(best.code, lo, hi), note


@atomic_stage
def run_pb(config: Config, out_dir: Path, *, responses: Path | None = None, coded: bool = False,
           evaluator: Evaluator | None = None, alpha: float | None = None,
           standing_rounds: int = 2) -> dict[str, Any]:
    """Plackett-Burman screening of all factors of the config (paper section 3.1).

    When simulating, a design in which too many columns stood is redone (at most
    ``standing_rounds`` times) with the range of the factor most associated with standing
    halved on that side; the narrowed ranges are in summary.json and later stages use them.
    """
    out_dir = Path(out_dir)
    narrowed: list[dict[str, Any]] = []
    space = config.space
    alpha = config.campaign.significance_level if alpha is None else alpha
    design_coded = plackett_burman(len(space))
    dropped_notes: list[str] = []
    if responses is not None:
        resp = read_responses(responses, space, coded=coded)
        space = space.subset(list(resp.natural.columns))
        table = _replay_table(resp, space)
        dropped_notes = [f"{d}: empty angle" for d in resp.dropped]
        design = table.drop(columns=["angle", "status"])
    else:
        if evaluator is None:
            raise AnalysisError("run-pb needs either --responses or a simulator")
        out_dir.mkdir(parents=True, exist_ok=True)
        for round_ in range(standing_rounds + 1):
            design = _design_frame(space, design_coded)
            write_csv(out_dir / "design.csv", design)
            label = "PB" if round_ == 0 else f"PB (narrowed {round_})"
            results = _simulate_design(config, space, space.to_natural(design_coded), evaluator, label)
            table = results_table(design, results)
            n_ok = int(table["angle"].notna().sum())
            standing = table["status"] == "standing"
            if n_ok >= len(space) + 2 or not standing.any() or round_ == standing_rounds:
                break
            space, note = _narrow_for_standing(space, table, standing)
            narrowed.append(note)
            write_csv(out_dir / f"results_round{round_ + 1}.csv", table)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "design.csv", design)
    write_csv(out_dir / "results.csv", table)
    good, dropped = usable(table, len(space) + 2, "Plackett-Burman")
    coded_cols = good[[f"{c}_coded" for c in space.codes]].copy()
    coded_cols.columns = space.codes
    res = pb_anova(coded_cols, good["angle"].to_numpy(), alpha)
    write_csv(out_dir / "anova.csv", res.anova)
    pvals = res.anova.set_index("source")["p"]
    pareto_chart(res.effects, pvals, alpha, out_dir / "pareto.png",
                 {f.code: f.name for f in space.factors})
    summary = {
        "stage": "pb", "n_runs": int(len(table)), "n_used": int(len(good)),
        "dropped": dropped + dropped_notes, "alpha": alpha,
        "effects": res.effects.to_dict(), "coefficients_coded": res.coefficients.to_dict(),
        "p_values": {c: float(pvals[c]) for c in space.codes},
        "ranking": res.ranking, "significant": res.significant,
        "r2": res.r2, "adj_r2": res.adj_r2,
        "model": res.anova.iloc[0][["sum_sq", "df", "mean_sq", "F", "p"]].to_dict(),
        "factors": {f.code: {"name": f.name, "low": f.low, "high": f.high} for f in space.factors},
        "narrowed": narrowed,
        "n_standing": int((table["status"] == "standing").sum()),
        "source": str(responses) if responses else "simulated",
    }
    write_summary(out_dir, summary)
    return summary


def apply_ranges(config: Config, pb_summary: dict[str, Any]) -> ParameterSpace:
    """The config's space with the (possibly narrowed) ranges the PB stage screened."""
    space = config.space
    for code, f in pb_summary.get("factors", {}).items():
        g = space.factor(code)
        if (f["low"], f["high"]) != (g.low, g.high):
            space = space.with_range(code, f["low"], f["high"])
    return space


# ----------------------------------------------------------------------- steepest

@atomic_stage
def run_steepest(config: Config, out_dir: Path, *, pb_dir: Path | None = None,
                 factors: list[str] | None = None, responses: Path | None = None,
                 evaluator: Evaluator | None = None, mode: str = "paper",
                 n_steps: int | None = None) -> dict[str, Any]:
    """Steepest ascent from the PB result (paper section 3.2, Table 8)."""
    out_dir = Path(out_dir)
    target = config.campaign.target_angle_deg
    n_steps = n_steps or config.campaign.steepest_steps
    effects: dict[str, float] = {}
    fallback = ""
    full_space = config.space
    if pb_dir is not None and (Path(pb_dir) / "summary.json").is_file():
        pb = read_summary(pb_dir, "run-pb")
        effects = {k: float(v) for k, v in pb["effects"].items()}
        if not factors and not pb["significant"]:
            factors = pb["ranking"][:3]
            fallback = (f"no factor was significant at p < {pb['alpha']}; following the three "
                        f"largest effects {', '.join(factors)}")
        elif not factors and len(pb["significant"]) < MIN_SURFACE_FACTORS:
            # a response surface (the CCD that follows) needs two factors: add the next effect
            extra = [c for c in pb["ranking"] if c not in pb["significant"]]
            factors = list(pb["significant"]) + extra[:MIN_SURFACE_FACTORS - len(pb["significant"])]
            fallback = (f"only {', '.join(pb['significant'])} was significant at p < {pb['alpha']}; a "
                        f"response surface needs {MIN_SURFACE_FACTORS} factors, so the next largest "
                        f"effect joins it: {', '.join(factors)}")
        factors = factors or pb["significant"]
        full_space = apply_ranges(config, pb)
    if not factors:
        raise AnalysisError("no significant factors to follow: the PB stage found none at its "
                            "level; name them with --factors (e.g. C,E,G) or raise the level")
    space = full_space.subset(factors)
    if responses is not None:
        resp = read_responses(responses, space)
        table = _replay_table(resp, space)
        path_nat = resp.natural.to_numpy(float)
        dropped_rows = resp.dropped
    else:
        if evaluator is None:
            raise AnalysisError("steepest needs either --responses or a simulator")
        eff = np.array([effects.get(c, 1.0) for c in space.codes])
        coded_path = steepest_ascent_path(eff, n_steps, mode)
        design = _design_frame(space, coded_path)
        design.insert(0, "step", np.arange(1, len(design) + 1))
        path_nat = space.to_natural(coded_path)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_csv(out_dir / "design.csv", design)
        results = _simulate_design(config, space, path_nat, evaluator, "steepest ascent")
        table = results_table(design, results)
        dropped_rows = []
    out_dir.mkdir(parents=True, exist_ok=True)
    table["relative_error_percent"] = (table["angle"] - target).abs() / target * 100
    write_csv(out_dir / "results.csv", table)
    good = table["angle"].notna()
    if not good.any():
        raise AnalysisError("every steepest-ascent run failed; see results.csv for the reasons")
    best = int(table.loc[good, "relative_error_percent"].idxmin())
    center = path_nat[best]
    if len(path_nat) > 1:
        spacing = np.abs(np.diff(path_nat, axis=0))
        step = spacing[min(best, len(spacing) - 1)]
    else:  # pragma: no cover - guarded by n_steps >= 2
        step = np.array([f.half_range for f in space.factors])
    half = 0.5 * step  # the paper: +-1 half-way to the neighbouring steps
    for j, f in enumerate(space.factors):
        if half[j] <= 0:
            raise AnalysisError(f"factor {f.code} does not change along the path; drop it")
    fig_path = out_dir / "steepest.png"
    line_plot(table.index + 1, {"simulated angle": table["angle"]}, "step", "angle (deg)",
              "Steepest ascent", fig_path, hline=target)
    summary = {
        "stage": "steepest", "target_angle_deg": target, "factors": space.codes, "mode": mode,
        "factor_choice": fallback or "the PB stage's significant factors (or --factors)",
        "best_step": best + 1, "best_angle_deg": float(table.loc[best, "angle"]),
        "best_relative_error_percent": float(table.loc[best, "relative_error_percent"]),
        "at_path_end": best in (0, len(table) - 1),
        "ccd_region": {c: {"center": float(center[j]), "half_range": float(half[j])}
                       for j, c in enumerate(space.codes)},
        "steps": table[[*space.codes, "angle", "relative_error_percent", "status"]].to_dict("records"),
        "dropped": dropped_rows + [f"step {i + 1}: {table.loc[i, 'status']}" for i in
                                   np.flatnonzero(~good.to_numpy())],
    }
    write_summary(out_dir, summary)
    return summary


# ---------------------------------------------------------------------------- CCD

def _region_space(config: Config, region: dict[str, dict[str, float]]) -> ParameterSpace:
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
        lo, hi = ParameterSpace.KNOWN[f.name][2]
        c, h = r["center"], r["half_range"]
        if 2 * alpha * h > hi - lo:
            h = (hi - lo) / (2 * alpha)
        new_c = min(max(c, lo + alpha * h), hi - alpha * h)
        if new_c != c or h != r["half_range"]:
            notes.append(f"{code}: centre {c:.6g} -> {new_c:.6g} so that the axial points stay in "
                         f"[{lo:g}, {hi:g}]")
        out[code] = {"center": new_c, "half_range": h}
    return out, notes


def _infer_region(natural: pd.DataFrame) -> dict[str, dict[str, float]]:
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


@atomic_stage
def run_ccd(config: Config, out_dir: Path, *, steepest_dir: Path | None = None,
            factors: list[str] | None = None, responses: Path | None = None, coded: bool = False,
            evaluator: Evaluator | None = None, target: float | None = None,
            region_bound: str = "factorial") -> dict[str, Any]:
    """Rotatable CCD, quadratic response surface, optimisation to the target (sections 3.3-3.5)."""
    out_dir = Path(out_dir)
    target = config.campaign.target_angle_deg if target is None else target
    region: dict[str, dict[str, float]] | None = None
    region_notes: list[str] = []
    if steepest_dir is not None and (Path(steepest_dir) / "summary.json").is_file():
        region = read_summary(steepest_dir, "steepest")["ccd_region"]
    if responses is not None:
        base = config.space.subset(factors) if factors else config.space
        resp = read_responses(responses, base if not region else config.space.subset(list(region)),
                              coded=coded, factors=factors or (list(region) if region else None))
        if coded:
            space = config.space.subset(list(resp.coded.columns)) if not region else _region_space(config, region)
            coded_x = resp.coded
        else:
            region = region or _infer_region(resp.natural)
            space = _region_space(config, region)
            coded_x = pd.DataFrame(space.to_coded(resp.natural.to_numpy(float)), columns=space.codes)
        resp_natural = pd.DataFrame(space.to_natural(coded_x.to_numpy(float)), columns=space.codes)
        table = pd.DataFrame({"run": np.arange(1, len(resp.angle) + 1)})
        for c in space.codes:
            table[c] = resp_natural[c]
        for c in space.codes:
            table[f"{c}_coded"] = coded_x[c].to_numpy()
        if "point_type" in resp.extra:
            table["point_type"] = resp.extra["point_type"].to_numpy()
        table["angle"] = resp.angle
        table["status"] = "replayed"
        design = table.drop(columns=["angle", "status"])
        dropped_extra = [f"{d}: empty angle" for d in resp.dropped]
    else:
        if evaluator is None:
            raise AnalysisError("ccd needs either --responses or a simulator")
        if region is None:
            if not factors:
                raise AnalysisError("no CCD region: run `strawcal steepest` first, or name --factors "
                                    "to use their config ranges")
            sub = config.space.subset(factors)
            region = {f.code: {"center": f.center, "half_range": f.half_range} for f in sub.factors}
        region, region_notes = feasible_region(config, region, rotatable_alpha(len(region)))
        space = _region_space(config, region)
        coded_m, kinds = central_composite(len(space), config.campaign.ccd_center_points)
        design = _design_frame(space, coded_m, {"point_type": kinds})
        out_dir.mkdir(parents=True, exist_ok=True)
        write_csv(out_dir / "design.csv", design)
        results = _simulate_design(config, space, space.to_natural(coded_m), evaluator, "CCD")
        table = results_table(design, results)
        dropped_extra = []
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "design.csv", design)
    write_csv(out_dir / "results.csv", table)
    k = len(space)
    n_terms = 1 + 2 * k + k * (k - 1) // 2
    good, dropped = usable(table, n_terms + 1, "CCD")
    X = good[[f"{c}_coded" for c in space.codes]].copy()
    X.columns = space.codes
    centers = np.array([f.center for f in space.factors])
    halves = np.array([f.half_range for f in space.factors])
    rsm = fit_rsm(X, good["angle"].to_numpy(), centers, halves)
    write_csv(out_dir / "anova.csv", rsm.anova)

    bound = 1.0 if region_bound == "factorial" else rotatable_alpha(k)
    optimum = optimise_to_target(rsm.predict_coded, space, target, bound, config,
                                 pi=rsm.prediction_interval, seed=config.campaign.seed)
    _ccd_figures(rsm, space, X.to_numpy(float), good["angle"].to_numpy(), out_dir, target)
    warnings_ = []
    model_p = float(rsm.anova.iloc[0]["p"])
    if not model_p < 0.05:
        warnings_.append(f"the quadratic model is not significant (p = {model_p:.3g}): noise dominates "
                         "the response at this fidelity; the optimum is not trustworthy")
    if rsm.adeq_precision < 4:
        warnings_.append(f"adequate precision {rsm.adeq_precision:.2f} is below 4 (Design-Expert's "
                         "threshold): the signal does not stand out of the noise")
    if rsm.pred_r2 < 0:
        warnings_.append(f"predicted R2 is negative ({rsm.pred_r2:.3f}): the model predicts new runs worse "
                         "than their mean; add replicates, use a higher fidelity, or `campaign --method bo`")
    summary = {
        "stage": "ccd", "target_angle_deg": target, "factors": space.codes, "warnings": warnings_,
        "factor_names": {f.code: f.name for f in space.factors},
        "region": {f.code: {"center": f.center, "half_range": f.half_range, "low": f.low,
                            "high": f.high, "alpha": rotatable_alpha(k)} for f in space.factors},
        "region_adjustments": region_notes,
        "n_runs": int(len(table)), "n_used": int(len(good)), "dropped": dropped + dropped_extra,
        "r2": rsm.r2, "adj_r2": rsm.adj_r2, "pred_r2": rsm.pred_r2, "press": rsm.press,
        "cv_percent": rsm.cv_percent, "adeq_precision": rsm.adeq_precision,
        "std_dev": rsm.std_dev, "mean": rsm.mean, "lack_of_fit": rsm.lack_of_fit,
        "coefficients_coded": rsm.coefficients_coded.to_dict(),
        "coefficients_natural": rsm.coefficients_natural.to_dict(),
        "equation_coded": rsm.equation("coded"), "equation_natural": rsm.equation("natural"),
        "optimum": optimum,
        "source": str(responses) if responses else "simulated",
    }
    write_summary(out_dir, summary)
    return summary


def optimise_to_target(predict, space: ParameterSpace, target: float, bound: float,
                       config: Config, *, pi=None, seed: int = 0) -> dict[str, Any]:
    """Best point, and the family of points that hit the target, inside the coded region."""
    k = len(space)
    fam = target_family(predict, k, target, bound=bound, seed=seed)
    out: dict[str, Any] = {"target_angle_deg": target, "region_bound_coded": bound,
                           "reachable_range_deg": [fam.reachable_min, fam.reachable_max]}
    if not fam.reachable or len(fam.points) == 0:
        nearest = fam.reachable_min if target < fam.reachable_min else fam.reachable_max
        out.update(reachable=False, message=(
            f"the target {target:g} deg is outside what the model predicts inside the fitted region "
            f"({fam.reachable_min:.2f}-{fam.reachable_max:.2f} deg); the nearest reachable angle is "
            f"{nearest:.2f} deg. No optimum is reported outside the region."))
        return out
    measured = np.array([f.default for f in space.factors])
    measured_coded = space.to_coded(measured[None, :])[0]
    i_center = closest_to(fam.points, np.zeros(k))
    i_meas = closest_to(fam.points, measured_coded)

    def describe(i):
        xc = fam.points[i]
        nat = space.to_natural(xc[None, :])[0]
        d = {"parameters": {f.name: float(v) for f, v in zip(space.factors, nat, strict=True)},
             "coded": {f.code: float(v) for f, v in zip(space.factors, xc, strict=True)},
             "predicted_angle_deg": float(predict(xc[None, :])[0])}
        if pi is not None:
            m, lo, hi = pi(xc[None, :])[0]
            d["prediction_interval_95"] = [float(lo), float(hi)]
        return d

    nat_all = space.to_natural(fam.points)
    out.update(
        reachable=True,
        best=describe(i_center), closest_to_center=describe(i_center),
        closest_to_measured=describe(i_meas),
        measured_reference={f.name: f.default for f in space.factors},
        family={"n_points": int(len(fam.points)),
                "ranges": {f.name: [float(nat_all[:, j].min()), float(nat_all[:, j].max())]
                           for j, f in enumerate(space.factors)},
                "correlations": pd.DataFrame(nat_all, columns=space.names).corr().round(3).to_dict()
                if len(fam.points) > 2 else {}},
        parameters=describe(i_center)["parameters"],
        predicted_angle_deg=describe(i_center)["predicted_angle_deg"],
        rule="the target-surface point closest to the design centre (coded distance)",
    )
    return out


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
        na = fa.center + g1 * fa.half_range
        nb = fb.center + g2 * fb.half_range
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


def parse_factors(text: str | None) -> list[str] | None:
    if not text:
        return None
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise InputError(f"--factors {text!r} names no factor; use codes like C,E,G")
    return items


