"""The whole calibration chain and its report.

PB -> steepest ascent -> CCD (quadratic RSM, optimum) -> verification simulations at the
optimum with fresh seeds -> report (Markdown and HTML). Every stage writes its files into
``runs/<campaign>/<stage>/`` and reads the previous stage's files, so a stopped campaign
resumes from the run store without redoing finished runs.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..campaign import Evaluator
from ..cohesion import CONVERSION_TEXT
from ..config import Config
from ..errors import AnalysisError, StrawcalError
from .common import atomic_stage, read_summary, write_summary
from .doe import run_ccd, run_pb, run_steepest
from .psobp import run_pso_bp


@atomic_stage
def run_verify(config: Config, out_dir: Path, *, ccd_dir: Path, evaluator: Evaluator,
               n_seeds: int | None = None) -> dict[str, Any]:
    """Simulate an optimum with fresh seeds; mean, sd and relative error to the target.

    ``ccd_dir`` is a stage folder whose summary.json has an ``optimum`` with ``parameters``:
    the CCD's, or the pso-bp stage's (the recommended surrogate's optimum).
    """
    stage = read_summary(ccd_dir, "ccd")
    opt = stage["optimum"]
    if not opt.get("reachable", "parameters" in opt):
        raise AnalysisError(f"nothing to verify: {opt.get('message', 'no optimum')}")
    params = opt["parameters"]
    n = n_seeds or config.campaign.verification_seeds
    seeds = [config.campaign.seed + 1000 + i for i in range(n)]  # fresh: not the design's seed
    results = evaluator.evaluate([params] * n, seeds, "verification")
    angles = np.array([r["angle_deg"] for r in results if r["status"] == "ok"
                       and r.get("angle_deg") is not None], float)
    target = config.campaign.target_angle_deg
    summary: dict[str, Any] = {
        "stage": "verify", "from": str(ccd_dir), "model": opt.get("model", "rsm"),
        "parameters": params, "seeds": seeds, "target_angle_deg": target,
        "predicted_angle_deg": opt.get("predicted_angle_deg"),
        "runs": [{"seed": r["seed"], "status": r["status"], "angle_deg": r.get("angle_deg"),
                  "reason": r.get("reason", ""), "run_dir": r.get("run_dir", "")} for r in results],
        "n_ok": int(angles.size),
    }
    if angles.size:
        mean = float(angles.mean())
        summary.update(mean_angle_deg=mean, sd_angle_deg=float(angles.std(ddof=1)) if angles.size > 1 else 0.0,
                       relative_error_percent=abs(mean - target) / target * 100)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_summary(Path(out_dir), summary)
    return summary


def run_bo_stage(config: Config, campaign_dir: Path, evaluator: Evaluator, *, out: Path | None = None,
                 factors: list[str] | None = None, budget: int | None = None,
                 tolerance_percent: float | None = None, target: float | None = None,
                 max_verify: int | None = None, log=lambda msg: None) -> dict[str, Any]:
    """BO on the named factors, else on the PB stage's significant ones (with its ranges),
    else on the config's ``bo_factors``."""
    from .bo import run_bo
    from .doe import apply_ranges

    d = Path(campaign_dir)
    space = config.space
    if (d / "pb" / "summary.json").is_file():
        pb = read_summary(d / "pb", "run-pb")
        space = apply_ranges(config, pb)
        factors = factors or pb["significant"] or None
    factors = factors or config.campaign.bo_factors.split(",")
    return run_bo(config, out or d / "bo", evaluator, factors=factors, space=space, target=target,
                  budget=budget or config.campaign.bo_budget,
                  tolerance_percent=tolerance_percent or config.campaign.bo_tolerance_percent,
                  max_verify=max_verify, log=log)


def run_campaign(config: Config, campaign_dir: Path, evaluator: Evaluator,
                 log=lambda msg: None) -> dict[str, Any]:
    """PB -> steepest -> CCD -> verify -> report, each stage into its own folder."""
    d = Path(campaign_dir)
    log("stage 1/6: Plackett-Burman screening")
    pb = run_pb(config, d / "pb", evaluator=evaluator)
    for n in pb.get("narrowed", []):
        log(f"  {n['reason']}: {n['factor']} narrowed from {n['from']} to {n['to']} and screened again")
    log(f"  significant: {', '.join(pb['significant']) or 'none'}")
    log("stage 2/6: steepest ascent")
    st = run_steepest(config, d / "steepest", pb_dir=d / "pb", evaluator=evaluator)
    log(f"  factors: {', '.join(st['factors'])} ({st['factor_choice']})")
    log(f"  best step {st['best_step']}: {st['best_angle_deg']:.2f} deg")
    log("stage 3/6: central composite design")
    try:
        ccd = run_ccd(config, d / "ccd", steepest_dir=d / "steepest", evaluator=evaluator)
        log(f"  R2 {ccd['r2']:.3f}, pred R2 {ccd['pred_r2']:.3f}")
    except AnalysisError as exc:
        log(f"  CCD analysis failed: {exc}")
        ccd = None
    surrogate = None
    if ccd:
        log("stage 4/6: surrogates (RSM, PSO-BP, GP) by cross-validation")
        try:
            surrogate = run_pso_bp(config, d / "pso-bp", ccd_dir=d / "ccd")
            cv = surrogate["cross_validation"]
            log("  LOO RMSE " + ", ".join(f"{k} {v['loo_rmse']:.3f}" for k, v in cv.items())
                + f"; recommended {surrogate['recommended_model']}")
        except StrawcalError as exc:
            log(f"  surrogate stage skipped: {exc}")
    verify = None
    source = d / "pso-bp" if surrogate else d / "ccd"
    if surrogate or (ccd and ccd["optimum"].get("reachable")):
        log(f"stage 5/6: verification at the optimum of {source.name}")
        verify = run_verify(config, d / "verify", ccd_dir=source, evaluator=evaluator)
        if "mean_angle_deg" in verify:
            log(f"  verified {verify['mean_angle_deg']:.2f} +- {verify['sd_angle_deg']:.2f} deg "
                f"({verify['relative_error_percent']:.2f} % from the target)")
    elif ccd:
        log(f"  {ccd['optimum']['message']}")
    log("stage 6/6: report")
    report = write_report(config, d)
    log(f"  {report}")
    return {"pb": pb, "steepest": st, "ccd": ccd, "surrogates": surrogate, "verify": verify,
            "report": str(report)}


# --------------------------------------------------------------------------- report

def _table(rows: list[dict], cols: list[str]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return "" if not math.isfinite(v) else f"{v:.4g}"
        return "" if v is None else str(v)
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    return head + "".join("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |\n" for r in rows)


def _csv_rows(path: Path) -> list[dict]:
    import pandas as pd
    return pd.read_csv(path).to_dict("records") if path.is_file() else []


def _fidelity_line(config: Config, campaign_dir: Path) -> str:
    """Which fidelities the campaign's stored runs used, with their scaled apparatus."""
    counts: dict[str, int] = {}
    for f in (campaign_dir / "runs").glob("*/result.json"):
        try:
            name = json.loads(f.read_text()).get("fidelity")
        except (OSError, ValueError):
            continue
        counts[name] = counts.get(name, 0) + 1
    parts = []
    for name, n in sorted(counts.items()):
        try:
            fid = config.fidelity(name)
        except StrawcalError:
            parts.append(f"{n} at `{name}`")
            continue
        parts.append(f"{n} at `{name}` (cylinder {config.apparatus.cylinder_inner_diameter_mm * fid.cylinder_scale:g}"
                     f" x {config.apparatus.cylinder_height_mm * fid.cylinder_scale:g} mm, straw lengths"
                     f" x {fid.length_scale:g})")
    return ("Stored simulations: " + ", ".join(parts) + ".\n") if parts else ""


def _density_line(config: Config, campaign_dir: Path) -> str:
    """The density mode, the particle density the runs used and what their fills weighed."""
    import statistics
    runs: dict[tuple[str, float], list[float]] = {}
    packings: set[str] = set()
    n_runs = n_from_packing = 0
    for f in (campaign_dir / "runs").glob("*/result.json"):
        try:
            r = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        n_runs += 1
        if r.get("packing_id"):
            packings.add(r["packing_id"])
            n_from_packing += 1
        if r.get("bulk_density_kg_m3") is not None and r.get("particle_density_kg_m3") is not None:
            key = (r.get("density_mode", "particle"), round(r["particle_density_kg_m3"], 3))
            runs.setdefault(key, []).append(r["bulk_density_kg_m3"])
    straw = config.straw
    head = (f"Density mode `{straw.density_mode}`: " + (
        f"the particle density is matched per fidelity so that the simulated fill weighs the measured "
        f"bulk density {straw.bulk_density_kg_m3:g} kg/m3 (within {config.campaign.density_tolerance_percent:g} %)."
        if straw.density_mode == "bulk-matched" else
        f"the particles have the configured density {straw.density_kg_m3:g} kg/m3."))
    parts = []
    for (mode, rho), bulks in sorted(runs.items()):
        sd = f" +- {statistics.stdev(bulks):.2f}" if len(bulks) > 1 else ""
        parts.append(f"{len(bulks)} runs with {rho:.2f} kg/m3 particles ({mode}) filled at "
                     f"{statistics.mean(bulks):.2f}{sd} kg/m3")
    share = (f" {n_from_packing} of {n_runs} runs started from {len(packings)} shared packings (one per"
             " seed, filled at the defaults)." if packings else "")
    return head + (" Stored runs: " + "; ".join(parts) + "." if parts else "") + share + "\n"


def write_report(config: Config, campaign_dir: Path) -> Path:
    """report/report.md and report/report.html from the stage folders present."""
    d = Path(campaign_dir)
    out = d / "report"
    out.mkdir(parents=True, exist_ok=True)
    md = [f"# strawcal calibration report: {d.resolve().name}\n",
          f"Target angle of repose: **{config.campaign.target_angle_deg} deg**. Config: `{config.source}`.\n",
          f"Cohesion: {CONVERSION_TEXT}\n",
          "## Inputs\n",
          _table([{"code": f.code, "name": f.name, "low": f.low, "high": f.high, "default": f.default}
                  for f in config.space.factors], ["code", "name", "low", "high", "default"]),
          f"\nStraw: E {config.straw.youngs_modulus_pa:.3g} Pa; "
          f"cylinder {config.apparatus.cylinder_inner_diameter_mm} x {config.apparatus.cylinder_height_mm} mm "
          f"lifted at {config.apparatus.lift_speed_m_s} m/s.\n", _fidelity_line(config, d),
          _density_line(config, d)]
    figures = []
    failed_runs = []
    for stage, title in (("pb", "Plackett-Burman screening"), ("steepest", "Steepest ascent"),
                         ("ccd", "Central composite design"),
                         ("pso-bp", "Surrogates: RSM, PSO-BP, Gaussian process"),
                         ("verify", "Verification"), ("bo", "Bayesian optimisation")):
        sdir = d / stage
        if not (sdir / "summary.json").is_file() and (d / f"{stage}.failed").is_dir():
            sdir = d / f"{stage}.failed"  # the last attempt's runs, whose analysis failed
        res = _csv_rows(sdir / ("history.csv" if stage == "bo" else "results.csv"))
        for r in res:
            if r.get("status") not in ("ok", "replayed", None):
                failed_runs.append({"stage": stage, "run": r.get("run", r.get("simulation")),
                                    "status": r.get("status"), "reason": str(r.get("reason", ""))[:200]})
        if not (sdir / "summary.json").is_file():
            md.append(f"\n## {title}\n\n" + ("its analysis did not complete; the runs are in "
                      f"`{sdir.name}/{'history' if stage == 'bo' else 'results'}.csv` and failed runs "
                      "are listed below.\n" if res else "not run.\n"))
            continue
        s = json.loads((sdir / "summary.json").read_text())
        md.append(f"\n## {title}\n")
        if stage == "pb":
            for n in s.get("narrowed", []):
                md.append(f"Standing columns: {n['reason']}; the range of {n['factor']} ({n['name']}) "
                          f"was narrowed from {n['from']} to {n['to']} and the screening redone "
                          f"(earlier rounds in `pb/results_round*.csv`).\n\n")
            md.append(f"Significant at p < {s['alpha']}: **{', '.join(s['significant']) or 'none'}**; "
                      f"ranking {' > '.join(s['ranking'])}.\n\n")
            md.append(_table(_csv_rows(sdir / "anova.csv"), ["source", "sum_sq", "df", "mean_sq", "F", "p"]))
        elif stage == "steepest":
            md.append(f"Factors: {', '.join(s['factors'])} ({s.get('factor_choice', '')}). "
                      f"Best step {s['best_step']} ({s['best_angle_deg']:.2f} deg, "
                      f"{s['best_relative_error_percent']:.2f} %).\n\n")
            md.append(_table(s["steps"], [*s["factors"], "angle", "relative_error_percent", "status"]))
        elif stage == "ccd":
            md.append(f"R2 {s['r2']:.4f}, adjusted R2 {s['adj_r2']:.4f}, predicted R2 {s['pred_r2']:.4f}, "
                      f"C.V. {s['cv_percent']:.3f} %, adequate precision {s['adeq_precision']:.2f}.\n\n"
                      f"`{s['equation_coded']}` (coded)\n\n`{s['equation_natural']}` (natural)\n\n")
            for w in s.get("warnings", []):
                md.append(f"**Warning**: {w}.\n\n")
            md.append(_table(_csv_rows(sdir / "anova.csv"), ["source", "sum_sq", "df", "mean_sq", "F", "p"]))
            opt = s["optimum"]
            if opt.get("reachable"):
                md.append("\nCCD optimum (" + opt["rule"] + "):\n\n" + _table(
                    [{"parameter": k, "value": v} for k, v in opt["parameters"].items()],
                    ["parameter", "value"]))
                md.append(f"\nPredicted {opt['predicted_angle_deg']:.2f} deg; the target surface "
                          f"holds {opt['family']['n_points']} sampled points with ranges "
                          + ", ".join(f"{k} {v[0]:.4g}-{v[1]:.4g}" for k, v in opt["family"]["ranges"].items())
                          + ".\n")
            else:
                md.append(f"\n{opt.get('message')}\n")
        elif stage == "bo":
            v = s.get("verification")
            md.append(f"{s['simulations_used']} simulations (budget {s['budget']}), "
                      f"{'verified' if s['success'] else 'NOT verified'} within {s['tolerance_deg']:.3f} deg. "
                      f"Noise: GP {s['noise']['gp_white_noise_sd_deg']:.3f} deg, replicates "
                      + (f"{rep:.3f} deg over {s['noise']['replicate_df']} df"
                         if (rep := s['noise']['replicate_pooled_sd_deg']) is not None else "none")
                      + ".\n\n")
            if v:
                md.append(_table([{"parameter": k, "value": x} for k, x in v["parameters"].items()],
                                 ["parameter", "value"]))
                ci = v.get("ci95_deg")
                md.append(f"\nVerified {v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg over {v['n']} "
                          f"seeds (GP predicted {v['predicted_angle_deg']:.2f})"
                          + (f"; 95 % interval of the mean {ci[0]:.2f}-{ci[1]:.2f} deg, which "
                             + ("contains" if v["target_in_ci95"] else "does not contain")
                             + f" the target {s['target_angle_deg']:g}" if ci else "") + ".\n")
            d = s.get("verification_design")
            if d and d["seeds_needed"] > d["max_verify"]:
                md.append(f"\n**Warning**: at a noise sd of {d['noise_sd_deg']:.2f} deg a verified mean within "
                          f"+-{d['tolerance_deg']:.2f} deg needs about {d['seeds_needed']} seeds; a set of "
                          f"{d['max_verify']} (campaign.bo_max_verify, --max-verify) resolves about +-{d['resolvable_deg']:.2f} deg.\n")
            ident = s["identifiability"]
            if ident.get("ranges"):
                span = ident.get("span_percent", {})
                md.append("\nParameter sets predicted to hit the target (" + ident["rule"] + "): "
                          + ", ".join(f"{k} {a:.4g}-{b:.4g}" + (f" ({span[k]:.1f} % of its range)" if k in span else "")
                                      for k, (a, b) in ident["ranges"].items()) + ".\n")
                free = [k for k, pct in span.items() if pct > 80]
                if free:
                    md.append(f"\nNot identifiable at this noise (the target set spans most of their range): "
                              f"{', '.join(free)}; their values come from the rule above.\n")
        elif stage == "pso-bp":
            md.append("Cross-validated on the CCD runs (the smaller LOO RMSE is recommended):\n\n")
            md.append(_table([{"model": k, **v} for k, v in s["cross_validation"].items()],
                             ["model", "loo_rmse", "loo_q2", "kfold_rmse", "kfold_q2"]))
            md.append("\nPSO-BP fit: " + ", ".join(f"{k} R {v['r']:.4f} MSE {v['mse']:.4f}"
                                                  for k, v in s["metrics"].items()) + ".\n\n")
            o = s["optimum"]
            md.append(f"Recommended model **{s['recommended_model']}**; its optimum (inverse PSO, "
                      f"{o['restarts']} restarts):\n\n" + _table(
                          [{"parameter": k, "value": v, "restart min": o["spread"][k]["min"],
                            "restart max": o["spread"][k]["max"]} for k, v in o["parameters"].items()],
                          ["parameter", "value", "restart min", "restart max"]))
            md.append(f"\nPredicted {o['predicted_angle_deg']:.2f} deg.\n")
            if not o.get("hits_target", True):
                md.append(f"\n**Warning**: {o['message']}.\n")
        elif stage == "verify":
            rows = [{"code": f.code, "parameter": f.name,
                     "value": s["parameters"].get(f.name, f.default),
                     "source": "calibrated" if f.name in s["parameters"] else
                     "measured (config default)" if f.code in config.measured else "config default"}
                    for f in config.space.factors]
            md.append(f"Calibrated parameter set (optimum of `{Path(s['from']).name}`, model "
                      f"{s['model']}; the factors not calibrated stay at their defaults):\n\n"
                      + _table(rows, ["code", "parameter", "value", "source"]) + "\n")
            if "mean_angle_deg" in s:
                md.append(f"At the calibrated parameters, {s['n_ok']} fresh seeds give **"
                          f"{s['mean_angle_deg']:.2f} +- {s['sd_angle_deg']:.2f} deg**, "
                          f"{s['relative_error_percent']:.2f} % from the target "
                          f"{s['target_angle_deg']} deg (model predicted {s['predicted_angle_deg']:.2f}).\n\n")
            md.append(_table(s["runs"], ["seed", "status", "angle_deg", "reason"]))
        for png in sorted(sdir.glob("*.png")):
            rel = Path("..") / stage / png.name
            md.append(f"\n![{png.stem}]({rel.as_posix()})\n")
            figures.append(rel)
    md.append("\n## Failed runs\n\n" + (_table(failed_runs, ["stage", "run", "status", "reason"])
                                          if failed_runs else "none.\n"))
    text = "".join(md)
    (out / "report.md").write_text(text)
    (out / "report.html").write_text(_html(text, config.campaign.name))
    return out / "report.md"


def _html(markdown: str, title: str) -> str:
    """A small Markdown subset (headings, tables, images, paragraphs) as standalone HTML."""
    body, in_table = [], False
    for line in markdown.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                body.append("<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>")
            else:
                body.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](")
            body.append(f'<p><img src="{html.escape(src.rstrip(")"))}" alt="{html.escape(alt)}" width="640"></p>')
        elif line.strip():
            body.append(f"<p>{html.escape(line).replace('**', '')}</p>")
    if in_table:
        body.append("</table>")
    style = "body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:collapse}" \
            "td,th{border:1px solid #999;padding:2px 6px;font-size:90%}"
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
