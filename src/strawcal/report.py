"""The campaign report: report/report.md and report/report.html, both rendered by Jinja2
from one context built out of the stages' typed summaries (``strawcal.stages.artifacts``).

A section is a list of blocks (``p``: a paragraph, ``key``: a result to stand out,
``warning``, ``code``, ``table`` and ``figure``); the two templates
(``templates/report.md.j2``, ``templates/report.html.j2``) only lay the blocks out, so the
Markdown and the HTML say the same things.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
import pandas as pd

from .cohesion import CONVERSION_TEXT
from .config import Config
from .errors import InputError, StrawcalError
from .stages.artifacts import (
    BOSummary,
    CCDSummary,
    MFBOSummary,
    PBSummary,
    RunStatus,
    StageSummary,
    SteepestSummary,
    SurrogateSummary,
    VerifySummary,
    out_of_range_sentence,
)
from .stages.replicates import replication_text
from .store import atomic_write_text, read_result
from .verdict import Verdict, attempts_text, intervals_text, set_label

STAGES: tuple[tuple[str, str, type[StageSummary]], ...] = (
    ("pb", "Plackett-Burman screening", PBSummary),
    ("steepest", "Steepest ascent", SteepestSummary),
    ("ccd", "Central composite design", CCDSummary),
    ("pso-bp", "Surrogates: RSM, PSO-BP, Gaussian process", SurrogateSummary),
    ("verify", "Verification", VerifySummary),
    ("bo", "Bayesian optimisation", BOSummary),
    ("mfbo", "Multi-fidelity calibration", MFBOSummary),
)


@dataclass
class Section:
    title: str
    blocks: list[dict[str, Any]] = field(default_factory=list)

    def p(self, text: str) -> None:
        self.blocks.append({"kind": "p", "text": text})

    def key(self, text: str) -> None:
        self.blocks.append({"kind": "key", "text": text})

    def warning(self, text: str) -> None:
        self.blocks.append({"kind": "warning", "text": text})

    def code(self, text: str) -> None:
        self.blocks.append({"kind": "code", "text": text})

    def table(self, rows: list[dict[str, Any]], columns: list[str]) -> None:
        self.blocks.append({"kind": "table", "columns": columns,
                            "rows": [[fmt(r.get(c)) for c in columns] for r in rows]})

    def figure(self, path: str, caption: str) -> None:
        self.blocks.append({"kind": "figure", "path": path, "caption": caption})

    def links(self, text: str, links: list[tuple[str, str]]) -> None:
        """A line of relative links (``(label, path)``) after ``text``."""
        self.blocks.append({"kind": "links", "text": text,
                            "links": [{"label": a, "path": b} for a, b in links]})


def fmt(v: Any) -> str:
    """A table cell: 4 significant digits for floats, blank for missing values.

    >>> fmt(0.123456), fmt(float("nan")), fmt(None), fmt("ok")
    ('0.1235', '', '', 'ok')
    """
    if isinstance(v, RunStatus):
        return v.value
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.4g}"
    return "" if v is None else str(v)


def _csv_rows(path: Path) -> list[dict]:
    try:
        return pd.read_csv(path).to_dict("records") if path.is_file() else []
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return []


def _stored_runs(campaign_dir: Path) -> list[dict[str, Any]]:
    """The campaign's readable run results (a torn one is skipped, as a resume redoes it)."""
    return [r for d in sorted((campaign_dir / "runs").glob("*")) if (r := read_result(d)) is not None]


def _fidelity_line(config: Config, runs: list[dict[str, Any]]) -> str:
    """Which fidelities the campaign's stored runs used, with their scaled apparatus."""
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.get("fidelity")] = counts.get(r.get("fidelity"), 0) + 1
    parts = []
    for name, n in sorted(counts.items(), key=lambda kv: str(kv[0])):
        try:
            fid = config.fidelity(name)
        except StrawcalError:
            parts.append(f"{n} at {name}")
            continue
        a = config.apparatus
        parts.append(f"{n} at {name} (cylinder {a.cylinder_inner_diameter_mm * fid.cylinder_scale:g} x "
                     f"{a.cylinder_height_mm * fid.cylinder_scale:g} mm, straw lengths x {fid.length_scale:g})")
    return ("Stored simulations: " + ", ".join(parts) + ".") if parts else ""


def _density_line(config: Config, runs: list[dict[str, Any]]) -> str:
    """The density mode, the particle density the runs used and what their fills weighed."""
    groups: dict[tuple[str, float], list[float]] = {}
    packings = {r["packing_id"] for r in runs if r.get("packing_id")}
    n_from_packing = sum(1 for r in runs if r.get("packing_id"))
    for r in runs:
        if r.get("bulk_density_kg_m3") is not None and r.get("particle_density_kg_m3") is not None:
            key = (r.get("density_mode", "particle"), round(r["particle_density_kg_m3"], 3))
            groups.setdefault(key, []).append(r["bulk_density_kg_m3"])
    straw = config.straw
    text = (f"Density mode {straw.density_mode}: " + (
        f"the particle density is matched per fidelity so that the simulated fill weighs the measured "
        f"bulk density {straw.bulk_density_kg_m3:g} kg/m3 (within {config.campaign.density_tolerance_percent:g} %)."
        if straw.density_mode == "bulk-matched" else
        f"the particles have the configured density {straw.density_kg_m3:g} kg/m3."))
    parts = []
    for (mode, rho), bulks in sorted(groups.items()):
        sd = f" +- {statistics.stdev(bulks):.2f}" if len(bulks) > 1 else ""
        parts.append(f"{len(bulks)} runs with {rho:.2f} kg/m3 particles ({mode}) filled at "
                     f"{statistics.mean(bulks):.2f}{sd} kg/m3")
    if parts:
        text += " Stored runs: " + "; ".join(parts) + "."
    if packings:
        text += (f" {n_from_packing} of {len(runs)} runs started from {len(packings)} shared packings "
                 "(one per seed, filled at the defaults).")
    return text


def _replication(sec: Section, rep: dict[str, Any]) -> None:
    text = replication_text(rep)
    if not text:
        return
    sec.p(text[0].upper() + text[1:] + ", in blocks of shared seeds."
          + (" Blocks are a term of the model." if rep.get("blocks_in_anova") or rep.get("blocks_in_fit") else ""))
    if rep.get("note"):
        sec.warning(rep["note"])


def _not_fitted(sec: Section, dropped: list[str]) -> None:
    """The runs a fit left out (failed, standing, partly standing lumps) and why."""
    if dropped:
        sec.p(f"Not in the fit ({len(dropped)}): " + "; ".join(dropped) + ".")


def _units(config: Config) -> dict[str, str]:
    return {f.name: f.unit for f in config.space.factors}


def _params_table(sec: Section, params: dict[str, float]) -> None:
    sec.table([{"parameter": k, "value": v} for k, v in params.items()], ["parameter", "value"])


def _pb(sec: Section, s: PBSummary, sdir: Path) -> None:
    for n in s.narrowed:
        lo, hi = ("[" + ", ".join(f"{v:.6g}" for v in n[k]) + "]" for k in ("from", "to"))
        sec.p(f"Standing columns: {n['reason']}; the range of {n['factor']} ({n['name']}) was narrowed "
              f"from {lo} to {hi} and the screening redone (earlier rounds in "
              "pb/results_round*.csv).")
    sec.key(f"Significant at p < {s.alpha:g}: {', '.join(s.significant) or 'none'}; ranking "
            f"{' > '.join(s.ranking)}.")
    sec.p(f"Levels: {s.coding}.")
    _replication(sec, s.replication)
    _not_fitted(sec, s.dropped)
    if s.curvature:
        sec.p(f"Curvature (centre points against the factorial mean): F = {s.curvature['F']:.3g}, "
              f"p = {s.curvature['p']:.3g}.")
    sec.table(_csv_rows(sdir / "anova.csv"), ["source", "sum_sq", "df", "mean_sq", "F", "p"])


def _steepest(sec: Section, s: SteepestSummary, sdir: Path) -> None:
    sec.p(f"Factors: {', '.join(s.factors)} ({s.factor_choice}). Best step {s.best_step} "
          f"({s.best_angle_deg:.2f} deg, {s.best_relative_error_percent:.2f} % from the target).")
    if s.replicates > 1:
        sec.p(f"Each step ran {s.replicates} seeds; its angle is their mean (sd and n beside it).")
    sec.table(s.steps, [*s.factors, "angle", *(["angle_sd", "n"] if s.replicates > 1 else []),
                        "relative_error_percent", "status"])
    _not_fitted(sec, s.dropped)


def _ccd(sec: Section, s: CCDSummary, sdir: Path) -> None:
    sec.p(f"R2 {s.r2:.4f}, adjusted R2 {s.adj_r2:.4f}, predicted R2 {s.pred_r2_text()}, C.V. "
          f"{s.cv_percent:.3f} %, adequate precision {s.adeq_precision:.2f}. Design: "
          f"{s.design['kind']}, alpha {s.design['alpha']:.5g} (from the data); the optimum was "
          f"searched in the {s.design['search_region']}.")
    sec.code(f"{s.equation_coded}   (coded)")
    sec.code(f"{s.equation_natural}   (natural)")
    st = s.stationary_point
    if st.get("coded") is not None:
        sec.p(f"Stationary point: a {st['kind']} predicted at {st['predicted_angle_deg']:.2f} deg, "
              + ("inside" if st.get("inside_design_region") else "outside")
              + " the design's region, at " + ", ".join(f"{k} = {v:.4g}" for k, v in st["natural"].items())
              + ".")
    else:
        sec.p(f"Stationary point: {st['kind']}.")
    for w in s.warnings:
        sec.warning(w)
    _replication(sec, s.replication)
    _not_fitted(sec, s.dropped)
    pe = s.lack_of_fit
    if pe.get("pure_error_df"):
        sec.p(f"Pure error: sd {math.sqrt(pe['pure_error_ss'] / pe['pure_error_df']):.2f} deg over "
              f"{pe['pure_error_df']} df (replicated points).")
    sec.table(_csv_rows(sdir / "anova.csv"), ["source", "sum_sq", "df", "mean_sq", "F", "p"])
    o = s.optimum
    if o.reachable:
        sec.p(f"CCD optimum ({o.rule}):")
        _params_table(sec, o.parameters)
        fam = o.details["family"]
        sec.p(f"Predicted {o.predicted_angle_deg:.2f} deg; the target surface holds {fam['n_points']} "
              "sampled points with ranges "
              + ", ".join(f"{k} {v[0]:.4g}-{v[1]:.4g}" for k, v in fam["ranges"].items()) + ".")
    else:
        sec.p(o.message)


def _surrogates(sec: Section, s: SurrogateSummary, sdir: Path) -> None:
    sec.p(f"Cross-validated on the CCD runs; recommendation: {s.recommendation_rule}.")
    sec.table([{"model": k, **v} for k, v in s.cross_validation.items()],
              ["model", "loo_rmse", "loo_q2", "kfold_rmse", "kfold_q2", "loss", "loss_se"])
    if s.network_note:
        sec.warning(s.network_note + ".")
    else:
        sec.p("PSO-BP fit: " + ", ".join(f"{k} R {v['r']:.4f} MSE {v['mse']:.4f}"
                                         for k, v in s.metrics.items()) + ".")
    o = s.optimum
    sec.key(f"Recommended model {s.recommended_model}; its optimum (inverse PSO, "
            f"{o.details['restarts']} restarts), predicted {o.predicted_angle_deg:.2f} deg:")
    sec.table([{"parameter": k, "value": v, "restart min": o.details["spread"][k]["min"],
                "restart max": o.details["spread"][k]["max"]} for k, v in o.parameters.items()],
              ["parameter", "value", "restart min", "restart max"])
    if o.message:
        sec.warning(o.message)


def _verify(sec: Section, s: VerifySummary, config: Config) -> None:
    rows = [{"code": f.code, "parameter": f.name, "value": s.parameters.get(f.name, f.default),
             "source": "calibrated" if f.name in s.parameters else
             "measured (config default)" if f.code in config.measured else "config default"}
            for f in config.space.factors]
    sec.p(f"Calibrated parameter set (optimum of {Path(s.source).name}, model {s.model}; the "
          "factors not calibrated stay at their defaults):")
    sec.table(rows, ["code", "parameter", "value", "source"])
    if s.equivalence:
        sec.key(Verdict.from_json(s.equivalence).sentence() + ".")
        sec.p(f"Rule: {s.equivalence['rule']}." + (
            f" At this scatter about {s.seeds_needed} seeds would verify a calibration that is on target "
            "(power 0.8)." if s.verdict != "verified" and s.seeds_needed else ""))
    if s.parameter_intervals:
        sec.p("Calibrated values with the range predicted within the verification's 95 % CI "
              "half-width of the target (along the surrogate's profile through the optimum): "
              + intervals_text(s.parameter_intervals, _units(config)) + ".")
    if s.mean_angle_deg is not None:
        sec.p(f"At the calibrated parameters, {s.n_ok} fresh seeds give {s.mean_angle_deg:.2f} +- "
              f"{s.sd_angle_deg:.2f} deg, {s.relative_error_percent:.2f} % from the target "
              f"{s.target_angle_deg:g} deg (model predicted {fmt(s.predicted_angle_deg)}).")
    sec.table([{"seed": r.seed, "status": r.status, "angle_deg": r.angle_deg, "reason": r.reason}
               for r in s.runs], ["seed", "status", "angle_deg", "reason"])


def _bo(sec: Section, s: BOSummary) -> None:
    rep = s.noise["replicate_pooled_sd_deg"]
    if s.verification and s.verification.get("equivalence"):
        sec.key(Verdict.from_json(s.verification["equivalence"]).sentence() + ".")
        if text := attempts_text(s.attempts, s.verification):
            sec.p(text.capitalize() + ".")
    sec.p(f"{s.simulations_used} simulations (budget {s.budget}), "
            f"{'verified' if s.success else 'NOT verified'} within {s.tolerance_deg:.3f} deg. Noise: GP "
            f"{s.noise['gp_white_noise_sd_deg']:.3f} deg, replicates "
            + (f"{rep:.3f} deg over {s.noise['replicate_df']} df" if rep is not None else "none") + ".")
    v = s.verification
    if v:
        _params_table(sec, v["parameters"])
        ci = v.get("ci95_deg")
        n_ok = v.get("n_ok", v["n"])  # summaries before the partly-standing rule lack n_ok
        heaps = f"{n_ok} heaps" + (f" of {v['n']} runs" if n_ok != v["n"] else "")
        sec.p(f"The verification set gave {v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg over {heaps} "
              f"(GP predicted {v['predicted_angle_deg']:.2f})"
              + (f"; 95 % interval of the mean {ci[0]:.2f}-{ci[1]:.2f} deg, which "
                 + ("contains" if v["target_in_ci95"] else "does not contain")
                 + f" the target {s.target_angle_deg:g}" if ci else "") + ".")
    if s.parameter_intervals:
        sec.p("Calibrated values with the range the GP predicts within the verification's 95 % CI "
              "half-width of the target: " + intervals_text(s.parameter_intervals) + ".")
    d = s.verification_design
    if d and d["seeds_needed"] > d["max_verify"]:
        sec.warning(f"at a noise sd of {d['noise_sd_deg']:.2f} deg a verified mean within "
                    f"+-{d['tolerance_deg']:.2f} deg needs about {d['seeds_needed']} seeds; a set of "
                    f"{d['max_verify']} (campaign.bo_max_verify, --max-verify) resolves about "
                    f"+-{d['resolvable_deg']:.2f} deg")
    ident = s.identifiability
    if ident.get("ranges"):
        span = ident.get("span_percent", {})
        sec.p("Parameter sets predicted to hit the target (" + ident["rule"] + "): "
              + ", ".join(f"{k} {a:.4g}-{b:.4g}" + (f" ({span[k]:.1f} % of its range)" if k in span else "")
                          for k, (a, b) in ident["ranges"].items()) + ".")
        free = [k for k, pct in span.items() if pct > 80]
        if free:
            sec.p(f"Not identifiable at this noise (the target set spans most of their range): "
                  f"{', '.join(free)}; their values come from the rule above.")


def _mfbo(sec: Section, s: MFBOSummary, config: Config) -> None:
    v = s.verification
    if v:
        sec.key(Verdict.from_json(v["equivalence"]).sentence() + f" (95 % CI half-width {v['ci95_half_width_deg']:.2f} "
                f"deg; the goal was {s.ci_half_width_goal_deg:g}).")
        if text := attempts_text(s.attempts, v):
            sec.p(text.capitalize() + ".")
    sec.p(f"Fidelities {' -> '.join(s.fidelities)} (verification at {s.fidelities[-1]} only), costs "
          + ", ".join(f"{f} {c:g}" for f, c in s.costs.items()) + f" per run; cost used {s.cost_used:g} of "
          f"{s.budget:g}: " + ", ".join(f"{f} {d['simulations']} runs" for f, d in s.per_fidelity.items())
          + f". Co-kriging rho {s.rho:.2f}.")
    if s.out_of_range:
        sec.key("Stopped: " + out_of_range_sentence(s.out_of_range, s.target_angle_deg, s.fidelities[-1]) + ".")
    if s.parameter_intervals:
        sec.p("Calibrated values with the range predicted within the verification's 95 % CI half-width "
              "of the target: " + intervals_text(s.parameter_intervals, _units(config)) + ".")


_RANK = {"verified": 0, "consistent": 1, "rejected": 2}


@dataclass
class _Calibration:
    """One verified (or not) calibration of the campaign, for the report's first section."""

    label: str
    stage: str
    equivalence: dict[str, Any]
    parameters: dict[str, float]
    intervals: dict[str, dict[str, Any]]
    run_dirs: list[str]

    @property
    def rank(self) -> int:
        return _RANK.get(self.equivalence.get("verdict", ""), 3)


def _verification_runs(sdir: Path, iteration: Any) -> list[str]:
    """The run folders of a BO or MFBO verification (history rows of kind ``verify``)."""
    return [str(r["run_dir"]) for r in _csv_rows(sdir / "history.csv")
            if r.get("kind") == "verify" and r.get("iteration") == iteration and isinstance(r.get("run_dir"), str)]


def _calibrations(d: Path, found: dict[str, StageSummary]) -> list[_Calibration]:
    out = []
    v = found.get("verify")
    if isinstance(v, VerifySummary) and v.equivalence:
        out.append(_Calibration(f"classic chain ({Path(v.source).name}, {v.model})", "verify", v.equivalence,
                                v.parameters, v.parameter_intervals, [r.run_dir for r in v.runs]))
    for stage, label in (("bo", "Bayesian optimisation"), ("mfbo", "multi-fidelity calibration")):
        s = found.get(stage)
        ver = getattr(s, "verification", None)
        if isinstance(s, BOSummary | MFBOSummary) and ver and ver.get("equivalence"):
            out.append(_Calibration(label + (f" at {ver['fidelity']}" if ver.get("fidelity") else ""), stage,
                                    ver["equivalence"], ver["parameters"], s.parameter_intervals,
                                    _verification_runs(d / stage, ver.get("iteration"))))
    return sorted(out, key=lambda c: c.rank)


def _run_link(d: Path, run_dir: str, name: str) -> str | None:
    """``../runs/<id>/<name>`` (relative to the report) when that file exists in the campaign."""
    run_id = Path(run_dir).name
    return f"../runs/{run_id}/{name}" if run_id and (d / "runs" / run_id / name).is_file() else None


def _result(d: Path, config: Config, found: dict[str, StageSummary]) -> Section:
    """The verdict and the calibrated parameter set first; then where to look at the piles."""
    sec = Section("Result")
    cals = _calibrations(d, found)
    if not cals:
        sec.p("No verification yet: nothing in this campaign has been judged against the target. "
              "`strawcal verify` (after `ccd` or `pso-bp`) or `strawcal calibrate` gives a verdict.")
        return sec
    for c in cals:
        sec.key(f"{c.label[0].upper() + c.label[1:]}: {Verdict.from_json(c.equivalence).sentence()}.")
    best = cals[0]
    rejected = set_label(best.equivalence.get("verdict", "")) != "calibrated"
    units = _units(config)
    rows = []
    for f in config.space.factors:
        iv = best.intervals.get(f.name, {})
        off = bool(iv.get("off_target"))
        if f.name in best.parameters:
            source = (("candidate" if rejected else "calibrated")
                      + (" (no range: the final model misses the target here)" if off else
                         " (range to the edge of the search)" if iv.get("clipped") else ""))
        else:
            source = "measured (config default)" if f.code in config.measured else "config default"
        rows.append({"code": f.code, "parameter": f.name, "unit": units.get(f.name, ""),
                     "value": best.parameters.get(f.name, f.default),
                     "range low": None if off else iv.get("low"), "range high": None if off else iv.get("high"),
                     "source": source})
    what = ("Candidate parameter set, not calibrated (its verification rejected it),"
            if rejected else "Calibrated parameter set")
    sec.p(f"{what} of the {best.label}. Its range is the set of values predicted "
          "within the verification's 95 % CI half-width of the target, the other factors held:")
    sec.table(rows, ["code", "parameter", "value", "range low", "range high", "unit", "source"])
    sheet = d / best.stage / "contact_sheet.png"
    if sheet.is_file():
        sec.figure(f"../{best.stage}/contact_sheet.png", "the verification's final piles and their angles")
    movies = [m for r in best.run_dirs if (m := _run_link(d, r, "collapse.webp"))]
    if movies:
        sec.figure(movies[0], "collapse movie of the first verification run (side view; the cylinder in blue)")
    pvds = [(Path(r).name[:8], link) for r in best.run_dirs if (link := _run_link(d, r, "post/repose.pvd"))]
    if pvds:
        sec.links("Open in ParaView (File > Open, the spheres and the cylinder as one time series):", pvds)
    return sec


def report_context(config: Config, campaign_dir: Path) -> dict[str, Any]:
    """Everything the report templates show, from the stage folders present."""
    d = Path(campaign_dir)
    runs = _stored_runs(d)
    inputs = Section("Inputs")
    inputs.table([{"code": f.code, "name": f.name, "low": f.low, "high": f.high, "default": f.default}
                  for f in config.space.factors], ["code", "name", "low", "high", "default"])
    inputs.p(f"Straw: E {config.straw.youngs_modulus_pa:.3g} Pa; cylinder "
             f"{config.apparatus.cylinder_inner_diameter_mm:g} x {config.apparatus.cylinder_height_mm:g} mm "
             f"lifted at {config.apparatus.lift_speed_m_s:g} m/s.")
    for line in (_fidelity_line(config, runs), _density_line(config, runs)):
        if line:
            inputs.p(line)
    sections = [inputs]
    found: dict[str, StageSummary] = {}
    failed_runs: list[dict[str, Any]] = []
    for stage, title, cls in STAGES:
        sdir = d / stage
        if not cls.exists(sdir) and (d / f"{stage}.failed").is_dir():
            sdir = d / f"{stage}.failed"  # the last attempt's runs, whose analysis failed
        table_name = "history.csv" if stage in ("bo", "mfbo") else "results.csv"
        rows = _csv_rows(sdir / table_name)
        for r in rows:
            if r.get("status") not in ("ok", "replayed", None):
                failed_runs.append({"stage": stage, "run": r.get("run", r.get("simulation")),
                                    "status": r.get("status"), "reason": str(r.get("reason", ""))[:200]})
        sec = Section(title)
        sections.append(sec)
        if not cls.exists(sdir):
            sec.p(f"its analysis did not complete; the runs are in {sdir.name}/{table_name} and failed "
                  "runs are listed below." if rows else "not run.")
            continue
        try:
            s = cls.read(sdir)
        except StrawcalError as exc:
            sec.warning(str(exc))
            continue
        found[stage] = s
        if isinstance(s, PBSummary):
            _pb(sec, s, sdir)
        elif isinstance(s, SteepestSummary):
            _steepest(sec, s, sdir)
        elif isinstance(s, CCDSummary):
            _ccd(sec, s, sdir)
        elif isinstance(s, SurrogateSummary):
            _surrogates(sec, s, sdir)
        elif isinstance(s, VerifySummary):
            _verify(sec, s, config)
        elif isinstance(s, BOSummary):
            _bo(sec, s)
        elif isinstance(s, MFBOSummary):
            _mfbo(sec, s, config)
        for png in sorted(sdir.glob("*.png")):
            sec.figure((Path("..") / stage / png.name).as_posix(), png.stem.replace("_", " "))
    failed = Section("Failed runs")
    if failed_runs:
        failed.table(failed_runs, ["stage", "run", "status", "reason"])
    else:
        failed.p("none.")
    sections.append(failed)
    sections.insert(0, _result(d, config, found))
    t = config.target()
    ci = t.ci95_deg()
    target_text = (f"{t.angle_deg:g} deg (mean of {t.n} physical tests, sd {t.sd_deg:g} deg, 95 % CI "
                   f"{ci[0]:.2f}-{ci[1]:.2f} deg: no calibration is more exact than that)" if ci else
                   f"{t.angle_deg:g} deg (taken as exact: campaign.target_sd_deg and target_n are not set)")
    return {"title": f"strawcal calibration report: {d.resolve().name}",
            "target_angle_deg": target_text, "config_source": config.source,
            "cohesion": CONVERSION_TEXT, "sections": sections}


def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FunctionLoader(
            lambda name: resources.files("strawcal_templates").joinpath(name).read_text()),
        autoescape=jinja2.select_autoescape(enabled_extensions=("html.j2",), default=False),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
        keep_trailing_newline=True)


def write_report(config: Config, campaign_dir: Path) -> Path:
    """report/report.md and report/report.html from the stage folders present (an error when
    the folder holds neither one nor a run store: it is not a campaign)."""
    d = Path(campaign_dir)
    if not any((d / name).is_dir() or (d / f"{name}.failed").is_dir() for name, _, _ in STAGES) \
            and not (d / "runs").is_dir():
        raise InputError(f"{campaign_dir} holds no stage folder of a campaign ("
                         + ", ".join(f"{name}/" for name, _, _ in STAGES) + ") and no runs/; give "
                         "--name or --out of a campaign folder, not of one stage's")
    out = Path(campaign_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    ctx = report_context(config, campaign_dir)
    env = _environment()
    atomic_write_text(out / "report.html", env.get_template("report.html.j2").render(**ctx))
    atomic_write_text(out / "report.md", env.get_template("report.md.j2").render(**ctx))
    return out / "report.md"
