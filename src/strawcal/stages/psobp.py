"""The PSO-BP stage (paper section 4) with an honest comparison of surrogates.

Data: a responses CSV (e.g. the paper's Table 10) or a campaign's CCD results. Trains the
PSO-BP network on a stratified 17/3/3 split, reports R and MSE per set, cross-validates the
quadratic RSM, the PSO-BP network and a Gaussian process (LOO and k-fold), recommends the
model by the one-standard-error rule over LOO and k-fold errors
(``strawcal.surrogate.compare.recommend``), and inverts the models with a second PSO to the
target inside the data's ranges.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..analysis.optimize import in_region, profiles
from ..config import Config
from ..design.doe import point_types
from ..errors import AnalysisError, InputError
from ..responses import read_responses
from ..surrogate.bpnn import BPSettings, settings_json, train_pso_bp
from ..surrogate.compare import (
    RECOMMENDATION_RULE,
    bp_fitter,
    cross_validate,
    fit_quadratic,
    recommend,
    stratified_split,
)
from ..surrogate.gp import gp_predictor
from ..surrogate.pso import PSOSettings, pso_minimize
from ..verdict import resolve_target
from .artifacts import Optimum, SurrogateSummary
from .common import atomic_stage, predicted_vs_actual, savefig, write_csv


def load_ccd_data(config: Config, *, responses: Path | None, coded: bool, ccd_dir: Path | None,
                  factors: list[str] | None):
    """Natural inputs, angles, point types and factor codes from a CSV or a CCD folder."""
    if responses is None:
        if ccd_dir is None or not (Path(ccd_dir) / "results.csv").is_file():
            raise InputError("no data: give --responses FILE.csv or run `strawcal ccd` first "
                             f"(looked for {Path(ccd_dir or '.') / 'results.csv'})")
        responses = Path(ccd_dir) / "results.csv"
        table = pd.read_csv(responses)
        factors = factors or [c[:-6] for c in table.columns if c.endswith("_coded")]
        coded = False
    resp = read_responses(responses, config.space, coded=coded, factors=factors)
    codes = list(resp.natural.columns)
    if "point_type" in resp.extra:
        kinds = [str(k) for k in resp.extra["point_type"]]
    else:
        from .ccd import infer_region, region_space
        space = region_space(config, infer_region(resp.natural))
        kinds = point_types(space.to_coded(resp.natural.to_numpy(float)))
    return resp.natural.to_numpy(float), resp.angle, kinds, codes, resp.dropped, responses


def _metrics(pred: np.ndarray, y: np.ndarray, idx: np.ndarray) -> dict[str, float]:
    if len(idx) == 0:
        return {"r": float("nan"), "mse": float("nan"), "n": 0}
    p, t = pred[idx], y[idx]
    r = float(np.corrcoef(p, t)[0, 1]) if len(idx) > 1 and np.ptp(t) > 0 and np.ptp(p) > 0 else float("nan")
    return {"r": r, "mse": float(np.mean((p - t) ** 2)), "n": int(len(idx))}


def invert(predict, lower: np.ndarray, upper: np.ndarray, target: float, *, restarts: int = 10,
           seed: int = 0, settings: PSOSettings = PSOSettings(), to_coded=None,
           tol: float = 0.1) -> dict[str, Any]:
    """Second PSO over the inputs minimising (prediction - target)^2, with restarts.

    Of the restarts within ``tol`` of the target (they scatter along the target surface),
    the one closest to the design centre (coded by ``to_coded``) is chosen: the same rule
    as the CCD stage's optimum. With none within ``tol``, the closest prediction."""
    sols, hist = [], None
    for r in range(restarts):
        res = pso_minimize(lambda X: (predict(X) - target) ** 2, lower, upper, settings, rng=seed + r)
        sols.append(res.x)
        if hist is None:
            hist = res.history
    sols = np.array(sols)
    preds = predict(sols)
    hits = np.abs(preds - target) <= tol
    if hits.any() and to_coded is not None:
        dist = np.linalg.norm(to_coded(sols), axis=1)
        best = int(np.argmin(np.where(hits, dist, np.inf)))
    else:
        best = int(np.argmin((preds - target) ** 2))
    return {"x": sols[best], "predicted": float(preds[best]), "solutions": sols,
            "solution_predictions": preds, "history": hist}


@atomic_stage(simulates=False)
def run_pso_bp(config: Config, out_dir: Path, *, responses: Path | None = None, coded: bool = False,
               ccd_dir: Path | None = None, factors: list[str] | None = None,
               target: float | None = None, seed: int | None = None,
               settings: BPSettings = BPSettings(), kfold: int = 5) -> SurrogateSummary:
    started = time.perf_counter()
    out_dir = Path(out_dir)
    target = resolve_target(config.campaign.target_angle_deg, target)
    seed = config.campaign.seed if seed is None else seed
    x, y, kinds, codes, dropped, source = load_ccd_data(config, responses=responses, coded=coded,
                                                        ccd_dir=ccd_dir, factors=factors)
    n_val = n_test = 3
    need = n_val + n_test + 10
    if len(y) < need and responses is not None:  # a file given for the network: too short
        raise AnalysisError(f"{len(y)} runs are too few for a {len(y) - 6}/{n_val}/{n_test} split: "
                            f"PSO-BP needs at least {need} (the paper uses 23)")
    if np.ptp(y) == 0:
        raise AnalysisError(f"the response is constant ({y[0]:g} deg): nothing can be learnt")
    if not y.min() <= target <= y.max():
        nearest = y.min() if target < y.min() else y.max()
        raise AnalysisError(f"the target {target:g} deg is outside the angles the data cover "
                            f"({y.min():.2f}-{y.max():.2f} deg); the nearest reachable angle is "
                            f"{nearest:.2f} deg. Extend the design towards the target first.")
    names = [config.space.factor(c).name for c in codes]
    lower, upper = x.min(axis=0), x.max(axis=0)
    fitters = {"rsm": lambda a, b: fit_quadratic(a, b)}
    full = {"rsm": fit_quadratic(x, y)}
    model = split = metrics = None
    network_note = ""
    if len(y) >= need:
        split = stratified_split(kinds, n_val, n_test, seed)
        model = train_pso_bp(x, y, names, split, settings, seed, (lower, upper))
        pred = model.predict(x)
        metrics = {k: _metrics(pred, y, split[k]) for k in ("train", "validation", "test")}
        metrics["all"] = _metrics(pred, y, np.arange(len(y)))
        fitters["pso_bp"] = bp_fitter(names, settings, seed, (lower, upper))
        full["pso_bp"] = model.predict
    else:  # a campaign's CCD that lost runs (failed, standing, lumps): compare what can be fitted
        network_note = (f"PSO-BP not trained: the CCD gave {len(y)} heaps, too few for its train/"
                        f"validation/test split (at least {need}; the paper uses 23); the quadratic "
                        "and the GP are compared")
    fitters["gp"] = lambda a, b: gp_predictor(a, b, seed)
    full["gp"] = gp_predictor(x, y, seed)
    cv = {name: cross_validate(f, x, y, kfold, seed) for name, f in fitters.items()}
    recommended, losses = recommend(cv, y)

    # the design the data come from (its alpha, from the data): where the fits are supported
    from .ccd import design_of, infer_region, region_space
    data_space = region_space(config, infer_region(pd.DataFrame(x, columns=codes)))
    design = design_of(data_space.to_coded(x))
    inv_bp = (invert(model.predict, lower, upper, target, seed=seed, to_coded=data_space.to_coded)
              if model else None)
    inv_rec = inv_bp if recommended == "pso_bp" else invert(full[recommended], lower, upper, target,
                                                             seed=seed, to_coded=data_space.to_coded)

    def optimum(inv, model_name) -> Optimum:
        sols = inv["solutions"]
        hits = abs(inv["predicted"] - target) <= 0.1
        inside = bool(in_region(data_space.to_coded(inv["x"][None, :]), design["region_bound_coded"],
                                design["region_shape"])[0])
        notes = [] if hits else [
            f"{model_name} cannot reach {target:g} deg inside the data's ranges; its closest "
            f"prediction is {inv['predicted']:.2f} deg (a flat or noise-dominated fit: see the "
            "cross-validation)"]
        if not inside:
            notes.append(f"the {model_name} optimum lies outside the {design['kind']} design's region "
                         f"({'ball of radius' if design['region_shape'] == 'ball' else 'cube +-'} "
                         f"{design['region_bound_coded']:.4g}, coded), inside the box of the data's "
                         "ranges: the model is extrapolated there")
        return Optimum(
            model=model_name, reachable=True,  # its closest point is verified even off target
            message="; ".join(notes),
            parameters={n: float(v) for n, v in zip(names, inv["x"], strict=True)},
            predicted_angle_deg=inv["predicted"], inside_design_region=inside,
            rule="inverse PSO (10 restarts) of (prediction - target)^2 inside the data's ranges; of the "
                 "restarts within 0.1 deg of the target, the one closest to the design centre",
            details={"hits_target": bool(hits),
                     "profiles": profiles(full[model_name], lower, upper, inv["x"], names),
                     "predicted_by_models": {m: float(full[m](inv["x"][None, :])[0]) for m in full},
                     "restarts": len(sols),
                     "spread": {n: {"min": float(sols[:, j].min()), "max": float(sols[:, j].max()),
                                    "sd": float(sols[:, j].std(ddof=1))} for j, n in enumerate(names)},
                     "restart_predictions_deg": [float(v) for v in inv["solution_predictions"]]})

    data = pd.DataFrame(x, columns=codes)
    data["angle"] = y
    data["point_type"] = kinds
    if model:
        model.save(out_dir / "model.pt")
        data["set"] = ["train"] * len(y)
        for k in ("validation", "test"):
            data.loc[split[k], "set"] = k
        data["pso_bp"] = model.predict(x)
    for m in cv:
        data[f"loo_{m}"] = cv[m].loo_predictions
    write_csv(out_dir / "results.csv", data)
    _figures(model, data, cv, inv_bp, out_dir)
    summary = SurrogateSummary(
        source=str(source), target_angle_deg=target, seed=seed, factors=codes, factor_names=names,
        n_runs=int(len(y)),
        normalisation={n: [float(lo), float(hi)] for n, lo, hi in zip(names, lower, upper, strict=True)},
        split={k: [int(i) + 1 for i in v] for k, v in (split or {}).items()},
        settings=settings_json(settings), best_epoch=model.best_epoch if model else None,
        metrics=metrics or {},
        cross_validation={m: {"loo_rmse": s.loo_rmse, "loo_q2": s.loo_q2, "kfold_rmse": s.kfold_rmse,
                              "kfold_q2": s.kfold_q2, "k": kfold, "loss": losses[m]["loss"],
                              "loss_se": losses[m]["se"]} for m, s in cv.items()},
        recommended_model=recommended, recommendation_rule=RECOMMENDATION_RULE,
        optimum=optimum(inv_rec, recommended),
        optimum_pso_bp=optimum(inv_bp, "pso_bp") if model else None,
        model_file="model.pt" if model else None, wall_time_s=time.perf_counter() - started,
        dropped=dropped, network_note=network_note)
    summary.write(out_dir)
    return summary


def _figures(model, data: pd.DataFrame, cv, inv, out: Path) -> None:
    if model is not None:
        _network_figures(model, data, inv, out)
    predicted_vs_actual(data["angle"].to_numpy(), {f"{m} (LOO RMSE {s.loo_rmse:.3f})": s.loo_predictions
                                                   for m, s in cv.items()},
                        out / "predicted_vs_actual.png", "Leave-one-out predictions")


def _network_figures(model, data: pd.DataFrame, inv, out: Path) -> None:
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for k, v in model.epoch_mse.items():
        ax.semilogy(np.arange(len(v)), np.maximum(v, 1e-12), label=k)
    ax.axvline(model.best_epoch, color="k", ls=":", label=f"best validation (epoch {model.best_epoch})")
    ax.set_xlabel("epoch (0 = after PSO)")
    ax.set_ylabel("MSE (deg^2)")
    ax.set_title("PSO-BP training performance")
    ax.legend(fontsize=8)
    savefig(fig, out / "mse_epochs.png")

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
    for ax, k in zip(axes, ("train", "validation", "test", "all"), strict=True):
        d = data if k == "all" else data[data["set"] == k]
        ax.scatter(d["angle"], d["pso_bp"], s=18)
        lo, hi = data["angle"].min(), data["angle"].max()
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        r = np.corrcoef(d["angle"], d["pso_bp"])[0, 1] if len(d) > 1 else float("nan")
        ax.set_title(f"{k}: R = {r:.4f}")
        ax.set_xlabel("target (deg)")
    axes[0].set_ylabel("output (deg)")
    savefig(fig, out / "regression.png")

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].semilogy(model.pso_history)
    ax[0].set_title("PSO over weights: best fitness")
    ax[0].set_xlabel("iteration")
    ax[1].semilogy(np.maximum(inv["history"], 1e-16))
    ax[1].set_title("PSO over inputs: (prediction - target)^2")
    ax[1].set_xlabel("iteration")
    savefig(fig, out / "pso_fitness.png")
