"""`strawcal` command line: parse, call one library function, say where results went.

Every StrawcalError becomes a one-line message on stderr and its exit code; nothing here
computes anything.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
from pathlib import Path

import click

from strawcal.errors import ConfigError, StrawcalError

EPILOG = """\b
Examples:
  strawcal simulate --fidelity tiny --out runs/try1
  strawcal simulate --set rolling_friction_straw_straw=0.25 --set G=0.02 --out runs/try2
  strawcal measure photo.jpg --mm-per-px 0.2 --overlay overlay.png --json
  strawcal run-pb --responses table6_pb.csv --coded --out runs/pb
  strawcal campaign --fidelity quick --name demo
"""


def handle_errors(fn):
    """Map domain errors to a message and an exit code in one place."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except StrawcalError as exc:
            click.echo(f"strawcal: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("strawcal: interrupted; finished runs are kept, rerun to resume.", err=True)
            sys.exit(130)
    return wrapper


def parse_sets(values: tuple[str, ...]) -> tuple[dict[str, float], dict[str, object]]:
    """Split --set NAME=VALUE into contact parameters (by name or code) and config keys."""
    from strawcal.config import parse_value
    from strawcal.space import ParameterSpace

    params, overrides = {}, {}
    known = {n for n in ParameterSpace.KNOWN} | {c for c, _, _ in ParameterSpace.KNOWN.values()}
    for item in values:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} must look like NAME=VALUE, e.g. --set G=0.03")
        key, raw = item.split("=", 1)
        key = key.strip()
        value = parse_value(raw.strip())
        if key in known:
            params[key] = value
        elif "." in key:
            overrides[key] = value
        else:
            import difflib
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"--set {key}: unknown parameter{hint}; use a contact parameter "
                              "(A-G or its name) or a dotted config key like apparatus.lift_speed_m_s")
    return params, overrides


config_option = click.option("--config", "config_path", type=click.Path(dir_okay=False),
                             default=None, help="TOML config (default: embedded wheat straw).")
set_option = click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
                          help="Override a contact parameter (A-G or name) or a dotted config key.")
fidelity_option = click.option("--fidelity", default="quick", show_default=True,
                               help="Fidelity profile: tiny, quick, standard or one from the config.")
seed_option = click.option("--seed", type=int, default=None, help="Seed (default: the config's).")
out_option = click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
                          help="Output directory.")


def load(config_path, overrides=None):
    from strawcal.config import load_config
    return load_config(config_path, overrides or {})


def _on_sigterm(signum, frame):
    from strawcal.runner import kill_all

    kill_all()
    click.echo("strawcal: terminated; finished runs are kept, rerun to resume.", err=True)
    os._exit(143)


@click.group(epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="strawcal")
def main():
    """Calibrate DEM contact parameters of straw against a measured angle of repose."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


@main.command()
@config_option
@set_option
@fidelity_option
@seed_option
@out_option
@click.option("--no-views", is_flag=True, help="Skip the rendered silhouettes (profile angle only).")
@click.option("--json", "as_json", is_flag=True, help="Print result.json to stdout.")
@handle_errors
def simulate(config_path, sets, fidelity, seed, out_dir, no_views, as_json):
    """Run one cylinder-lifting repose test on real LIGGGHTS.

    It fills its own packing. A bulk-matched particle density is found once per fidelity by
    fill-only runs and cached in $XDG_CACHE_HOME/strawcal/density.
    """
    from strawcal.simulate import simulate as run_one

    params, overrides = parse_sets(sets)
    cfg = load(config_path, overrides)
    seed = cfg.campaign.seed if seed is None else seed
    out = Path(out_dir) if out_dir else Path("runs") / "simulate" / f"{fidelity}-seed{seed}"
    res = run_one(cfg, params, seed=seed, fidelity=fidelity, out_dir=out, render_views=not no_views,
                  log=lambda m: click.echo(m, err=True))
    if as_json:
        click.echo(json.dumps(res.to_json(), indent=2, sort_keys=True))
    angle = f"{res.angle_deg:.2f} +- {res.angle_sd_deg:.2f} deg ({res.angle_method})" \
        if res.angle_deg is not None else "no angle"
    bulk = (f"fill {res.bulk_density_kg_m3:.1f} kg/m3 with {res.particle_density_kg_m3:.1f} kg/m3 "
            f"particles ({res.density_mode}), " if res.bulk_density_kg_m3 is not None else "")
    click.echo(f"{res.status}: {angle}; {bulk}{res.n_particles or 0} spheres, "
               f"{res.wall_time_s or 0:.1f} s wall; results in {out}/result.json", err=as_json)
    if res.status != "ok":
        click.echo(f"reason: {res.reason}", err=True)
        sys.exit(0 if res.status == "standing" else 3)



def _roi(text):
    if text is None:
        return None
    try:
        vals = tuple(int(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise ConfigError(f"--roi {text!r} must be four whole numbers x,y,w,h (pixels)")
    return vals


@main.command()
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--roi", default=None, metavar="x,y,w,h", help="Region of interest in pixels.")
@click.option("--mm-per-px", type=float, default=None, help="Image scale in mm per pixel.")
@click.option("--reference-mm", type=float, default=None,
              help="Real width (mm) of the ROI (or the whole image): sets the scale.")
@click.option("--threshold", "method", type=click.Choice(["isodata", "otsu"]), default="isodata",
              show_default=True, help="Threshold method (isodata: the paper's iterative method).")
@click.option("--polarity", type=click.Choice(["auto", "dark", "light"]), default="auto",
              show_default=True, help="Is the pile darker or lighter than the background?")
@click.option("--band", default="0.2,0.8", show_default=True,
              help="Height band of the flank fit, as fractions of the pile height.")
@click.option("--base-row", type=int, default=None, help="Row of the base line (default: found).")
@click.option("--overlay", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG with the mask, boundary, fitted lines and angles.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def measure(image, roi, mm_per_px, reference_mm, method, polarity, band, base_row, overlay, as_json):
    """Measure the repose angle of a pile in a side photo."""
    from strawcal.profile import draw_overlay, extract_profile, read_image, write_png

    if mm_per_px is not None and reference_mm is not None:
        raise ConfigError("give either --mm-per-px or --reference-mm, not both")
    try:
        lo, hi = (float(v) for v in band.split(","))
    except ValueError:
        raise ConfigError(f"--band {band!r} must be two fractions like 0.2,0.8") from None
    img = read_image(image)
    res = extract_profile(img, roi=_roi(roi), method=method, polarity=polarity, band=(lo, hi),
                          base_row=base_row, mm_per_px=mm_per_px, reference_mm=reference_mm)
    if overlay:
        write_png(overlay, draw_overlay(img, res))
    if as_json:
        click.echo(json.dumps(res.summary(), indent=2))
    else:
        click.echo(f"angle {res.angle_deg:.2f} deg (left {res.left_deg:.2f}, right {res.right_deg:.2f};"
                   f" R2 {res.left.r2:.3f}/{res.right.r2:.3f})"
                   + (f"; height {res.height_mm:.1f} mm, base {res.base_width_mm:.1f} mm"
                      if res.height_mm is not None else f"; height {res.height_px} px")
                   + (f"; overlay {overlay}" if overlay else ""))


def campaign_options(fn):
    """Options shared by every stage that simulates."""
    for deco in reversed([
        config_option, set_option, fidelity_option,
        click.option("--name", default=None, help="Campaign name (default: the config's)."),
        click.option("--jobs", type=int, default=None, help="Parallel runs (default: cores)."),
        click.option("--executor", type=click.Choice(["local", "dask", "slurm"]), default="local",
                     show_default=True, help="local processes, a Dask scheduler, or Slurm jobs "
                     "([slurm] config section, via dask-jobqueue)."),
        click.option("--scheduler", default=None, help="Dask scheduler address (dask executor)."),
        click.option("--backend", default="liggghts", show_default=True,
                     help="'liggghts' or python:MODULE:FUNCTION (f(parameters, seed) -> angle)."),
        click.option("--retry-failed", is_flag=True, help="Rerun runs recorded as failed."),
        click.option("--quiet", is_flag=True, help="Plain log lines only."),
        click.option("--responses", type=click.Path(dir_okay=False), default=None,
                     help="Analyse this CSV (factor columns + angle) instead of simulating."),
        click.option("--coded", is_flag=True, help="The responses' factor levels are coded."),
        out_option,
    ]):
        fn = deco(fn)
    return fn


class StageRun:
    """Resolves config, campaign folder, lock and evaluator for a stage command."""

    def __init__(self, config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                 retry_failed, quiet, responses, out_dir, stage):
        from strawcal.campaign import CampaignLock, Evaluator

        params, overrides = parse_sets(sets)
        if params:
            raise ConfigError("--set of a contact parameter makes no sense for a stage; set its "
                              "range in the config ([parameters.NAME] low/high/default)")
        self.cfg = load(config_path, overrides)
        self.campaign_dir = Path("runs") / (name or self.cfg.campaign.name)
        self.out = Path(out_dir) if out_dir else self.campaign_dir / stage
        self.responses = Path(responses) if responses else None
        self.lock = None
        self.evaluator = None
        if self.responses is None:
            from strawcal_cli.progress import printer
            self.lock = CampaignLock(self.campaign_dir)
            self.evaluator = Evaluator(self.cfg, self.campaign_dir, fidelity=fidelity, jobs=jobs,
                                       executor=executor, scheduler=scheduler, backend=backend,
                                       retry_failed=retry_failed, progress=printer(quiet),
                                       log=lambda m: click.echo(m, err=True))

    def __enter__(self):
        if self.lock:
            self.lock.__enter__()
        return self

    def __exit__(self, *exc):
        if self.lock:
            self.lock.__exit__(*exc)


@main.command("run-pb")
@campaign_options
@click.option("--alpha", type=float, default=None, help="Significance level (default: config, 0.1).")
@handle_errors
def run_pb_cmd(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
               quiet, responses, coded, out_dir, alpha):
    """Plackett-Burman screening of the seven contact parameters (12 runs) and its ANOVA."""
    from strawcal.stages.doe import run_pb

    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, responses, out_dir, "pb") as s:
        summary = run_pb(s.cfg, s.out, responses=s.responses, coded=coded, evaluator=s.evaluator,
                         alpha=alpha)
    click.echo(f"significant at p < {summary['alpha']:g}: {', '.join(summary['significant']) or 'none'}"
               f"; ranking {' > '.join(summary['ranking'])}; model F = {summary['model']['F']:.2f},"
               f" p = {summary['model']['p']:.4f}. Outputs in {s.out}/")
    _report_dropped(summary)


def _report_dropped(summary):
    if summary.get("dropped"):
        click.echo("dropped runs: " + "; ".join(summary["dropped"]), err=True)


@main.command()
@campaign_options
@click.option("--from", "pb_dir", type=click.Path(file_okay=False), default=None,
              help="PB output directory (default: the campaign's pb/).")
@click.option("--factors", default=None, help="Factors to follow, e.g. C,E,G (default: PB's significant).")
@click.option("--mode", type=click.Choice(["paper", "gradient"]), default="paper", show_default=True)
@click.option("--steps", type=int, default=None, help="Number of steps (default: config).")
@handle_errors
def steepest(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
             quiet, responses, coded, out_dir, pb_dir, factors, mode, steps):
    """Steepest ascent along the significant factors; picks the CCD region."""
    from strawcal.stages.doe import parse_factors, run_steepest

    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, responses, out_dir, "steepest") as s:
        summary = run_steepest(s.cfg, s.out, pb_dir=Path(pb_dir) if pb_dir else s.campaign_dir / "pb",
                               factors=parse_factors(factors), responses=s.responses,
                               evaluator=s.evaluator, mode=mode, n_steps=steps)
    click.echo(f"factors {', '.join(summary['factors'])} ({summary['factor_choice']}); "
               f"best step {summary['best_step']}: {summary['best_angle_deg']:.2f} deg "
               f"({summary['best_relative_error_percent']:.2f} % from the target); CCD region "
               + ", ".join(f"{c} {r['center']:.4g} +- {r['half_range']:.3g}"
                           for c, r in summary["ccd_region"].items()) + f". Outputs in {s.out}/")
    _report_dropped(summary)


@main.command()
@campaign_options
@click.option("--from", "steepest_dir", type=click.Path(file_okay=False), default=None,
              help="Steepest-ascent output directory (default: the campaign's steepest/).")
@click.option("--factors", default=None, help="Factors, e.g. C,E,G (default: steepest's).")
@click.option("--target", type=float, default=None, help="Target angle (default: config, 42.3).")
@click.option("--region", "region_bound", type=click.Choice(["factorial", "axial"]),
              default="factorial", show_default=True, help="Optimise inside +-1 or +-alpha.")
@handle_errors
def ccd(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
        quiet, responses, coded, out_dir, steepest_dir, factors, target, region_bound):
    """Rotatable central composite design, quadratic response surface, optimum."""
    from strawcal.stages.doe import parse_factors, run_ccd

    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, responses, out_dir, "ccd") as s:
        st = Path(steepest_dir) if steepest_dir else (None if s.responses else s.campaign_dir / "steepest")
        summary = run_ccd(s.cfg, s.out, steepest_dir=st, factors=parse_factors(factors),
                          responses=s.responses, coded=coded, evaluator=s.evaluator, target=target,
                          region_bound=region_bound)
    click.echo(f"R2 {summary['r2']:.4f}, adj R2 {summary['adj_r2']:.4f}, pred R2 "
               f"{summary['pred_r2']:.4f}, C.V. {summary['cv_percent']:.3f} %, adeq precision "
               f"{summary['adeq_precision']:.2f}")
    click.echo(summary["equation_coded"])
    for w in summary.get("warnings", []):
        click.echo(f"warning: {w}", err=True)
    opt = summary["optimum"]
    if opt.get("reachable"):
        click.echo("optimum (closest to centre): " + ", ".join(
            f"{k}={v:.4g}" for k, v in opt["parameters"].items())
            + f" -> {opt['predicted_angle_deg']:.2f} deg")
    else:
        click.echo(opt["message"], err=True)
    click.echo(f"Outputs in {s.out}/")
    _report_dropped(summary)




@main.command()
@campaign_options
@click.option("--method", type=click.Choice(["classic", "bo"]), default="classic", show_default=True,
              help="classic: PB -> steepest -> CCD -> surrogates -> verification (the paper); "
                   "bo: Bayesian optimisation on the config's bo_factors (far fewer simulations).")
@handle_errors
def campaign(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
             quiet, responses, coded, out_dir, method):
    """The whole chain: PB -> steepest ascent -> CCD -> surrogates -> verification -> report."""
    from strawcal.stages.chain import run_bo_stage, run_campaign, write_report

    if responses:
        raise ConfigError("campaign simulates every stage; replay CSVs with run-pb/steepest/ccd")
    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, None, out_dir, "") as s:
        if out_dir:
            s.campaign_dir = Path(out_dir)
            s.evaluator.campaign_dir = s.campaign_dir
        click.echo(f"campaign {s.campaign_dir} at fidelity {fidelity} "
                   f"({s.evaluator.executor_kind} executor, backend {backend}, method {method})", err=True)
        if method == "bo":
            bo = run_bo_stage(s.cfg, s.campaign_dir, s.evaluator, log=lambda m: click.echo(m, err=True))
            out = {"report": str(write_report(s.cfg, s.campaign_dir)), "verify": None}
            click.echo(f"bo: {'verified' if bo['success'] else 'not verified'} after "
                       f"{bo['simulations_used']} simulations", err=True)
        else:
            out = run_campaign(s.cfg, s.campaign_dir, s.evaluator, log=lambda m: click.echo(m, err=True))
    click.echo(f"report: {out['report']} (and report.html)")
    if out.get("verify") and "mean_angle_deg" in out["verify"]:
        click.echo(f"store the calibrated set: strawcal materials add --from-campaign {s.campaign_dir}")


@main.command()
@campaign_options
@click.option("--from", "ccd_dir", type=click.Path(file_okay=False), default=None,
              help="CCD output directory (default: the campaign's ccd/).")
@click.option("--seeds", "n_seeds", type=int, default=None, help="Verification seeds (default: config).")
@handle_errors
def verify(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
           quiet, responses, coded, out_dir, ccd_dir, n_seeds):
    """Simulate the calibrated optimum with fresh seeds."""
    from strawcal.stages.chain import run_verify

    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, None, out_dir, "verify") as s:
        v = run_verify(s.cfg, s.out, ccd_dir=Path(ccd_dir) if ccd_dir else s.campaign_dir / "ccd",
                       evaluator=s.evaluator, n_seeds=n_seeds)
    if "mean_angle_deg" in v:
        click.echo(f"verified {v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg over {v['n_ok']} "
                   f"seeds ({v['relative_error_percent']:.2f} % from {v['target_angle_deg']} deg). "
                   f"Outputs in {s.out}/")
    else:
        click.echo("no verification run gave an angle; see " + str(s.out / "summary.json"), err=True)
        sys.exit(3)


@main.command()
@config_option
@click.option("--name", default=None, help="Campaign name (default: the config's).")
@click.option("--out", "campaign_dir", type=click.Path(file_okay=False), default=None,
              help="Campaign folder (default: runs/<name>).")
@handle_errors
def report(config_path, name, campaign_dir):
    """Write report/report.md and report.html from a campaign's stage folders."""
    from strawcal.stages.chain import write_report

    cfg = load(config_path)
    d = Path(campaign_dir) if campaign_dir else Path("runs") / (name or cfg.campaign.name)
    click.echo(f"report: {write_report(cfg, d)}")




@main.command("pso-bp")
@config_option
@click.option("--responses", type=click.Path(dir_okay=False), default=None,
              help="CCD data (factor columns + angle [+ point_type]); default: the campaign's CCD.")
@click.option("--coded", is_flag=True, help="The responses' factor levels are coded.")
@click.option("--factors", default=None, help="Factors to use, e.g. C,E,G (default: all in the file).")
@click.option("--name", default=None, help="Campaign name (default: the config's).")
@click.option("--target", type=float, default=None, help="Target angle (default: config, 42.3).")
@click.option("--seed", type=int, default=None, help="Seed of split, PSO and training.")
@click.option("--hidden", default="7", show_default=True, help="Hidden layer sizes, e.g. 7 or 8,4.")
@click.option("--trainer", type=click.Choice(["lm", "adam"]), default="lm", show_default=True,
              help="Fine-tuning after PSO: Levenberg-Marquardt (trainlm) or Adam with dropout.")
@out_option
@handle_errors
def pso_bp_cmd(config_path, responses, coded, factors, name, target, seed, hidden, trainer, out_dir):
    """PSO-trained BP network, inverse PSO to the target, and a cross-validated comparison
    of RSM, PSO-BP and a Gaussian process."""
    from strawcal.stages.doe import parse_factors
    from strawcal.stages.psobp import run_pso_bp
    from strawcal.surrogate.bpnn import BPSettings

    try:
        sizes = tuple(int(v) for v in hidden.split(","))
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1 or max(sizes) > 256:
        raise ConfigError(f"--hidden {hidden!r} must be layer sizes 1-256 separated by commas, e.g. 7")
    cfg = load(config_path)
    campaign_dir = Path("runs") / (name or cfg.campaign.name)
    out = Path(out_dir) if out_dir else campaign_dir / "pso-bp"
    s = run_pso_bp(cfg, out, responses=Path(responses) if responses else None, coded=coded,
                   ccd_dir=campaign_dir / "ccd", factors=parse_factors(factors), target=target,
                   seed=seed, settings=BPSettings(hidden=sizes, trainer=trainer))
    m = s["metrics"]
    click.echo("PSO-BP  " + "  ".join(f"{k}: R {v['r']:.4f} MSE {v['mse']:.4f}" for k, v in m.items()))
    click.echo("cross-validation (LOO RMSE / Q2, k-fold RMSE):")
    for k, v in s["cross_validation"].items():
        click.echo(f"  {k:7s} {v['loo_rmse']:.4f} / {v['loo_q2']:.4f}, {v['kfold_rmse']:.4f}"
                   + ("   <- recommended" if k == s["recommended_model"] else ""))
    o = s["optimum"]
    click.echo(f"optimum ({o['model']}): " + ", ".join(f"{k}={v:.4g}" for k, v in o["parameters"].items())
               + f" -> {o['predicted_angle_deg']:.3f} deg; PSO-BP's own: "
               + ", ".join(f"{k}={v:.4g}" for k, v in s["optimum_pso_bp"]["parameters"].items()))
    if not o["hits_target"]:
        click.echo("warning: " + o["message"], err=True)
    click.echo(f"{s['wall_time_s']:.1f} s. Outputs in {out}/ (network: {out / s['model_file']})")


@main.command()
@click.argument("model", type=click.Path(dir_okay=False))
@click.argument("points", nargs=-1, metavar="NAME=VALUE...")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="A CSV of points (one column per model input, by name or code).")
@handle_errors
def predict(model, points, csv_path):
    """Predict angles with a trained PSO-BP network (model.pt of `strawcal pso-bp`)."""
    import numpy as np
    import pandas as pd

    from strawcal.config import parse_value
    from strawcal.space import ParameterSpace
    from strawcal.surrogate.bpnn import load_bp

    m = load_bp(model)
    code_of = {n: c for n, (c, _, _) in ParameterSpace.KNOWN.items()}
    if csv_path:
        df = pd.read_csv(csv_path)
        df = df.rename(columns={code_of[n]: n for n in m.names if code_of.get(n) in df.columns})
        missing = [n for n in m.names if n not in df.columns]
        if missing:
            raise ConfigError(f"{csv_path}: missing column(s) {', '.join(missing)}")
        X = df[m.names].to_numpy(float)
    else:
        vals = {}
        for item in points:
            if "=" not in item:
                raise ConfigError(f"{item!r} must look like NAME=VALUE")
            k, v = item.split("=", 1)
            k = next((n for n in m.names if k in (n, code_of.get(n))), None) or k
            vals[k] = parse_value(v)
        missing = [n for n in m.names if n not in vals]
        if missing:
            raise ConfigError(f"give a value for {', '.join(missing)} (the model's inputs)")
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in vals.values()):
            raise ConfigError("every input must be a number")
        X = np.array([[float(vals[n]) for n in m.names]])
    for row, y in zip(X, m.predict(X), strict=True):
        outside = (row < m.x_min) | (row > m.x_max)
        note = "  (outside the training range: extrapolation)" if outside.any() else ""
        click.echo(", ".join(f"{n}={v:.4g}" for n, v in zip(m.names, row, strict=True))
                   + f" -> {y:.3f} deg{note}")




@main.command()
@click.argument("csv_file", type=click.Path(dir_okay=False))
@click.option("--kind", type=click.Choice(["moisture", "bulk_density", "friction", "restitution"]),
              default=None, help="Kind of measurement (default: from the column names).")
@click.option("--into", "into", type=click.Path(dir_okay=False), default=None,
              help="Write the measured values into this material config (other lines kept).")
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON.")
@handle_errors
def lab(csv_file, kind, into, as_json):
    """Bench measurements -> DEM inputs: moisture, bulk density, friction (tan theta), restitution.

    \b
    Columns (units in the names):
      moisture      W1_g,W2_g,W3_g  or  moisture_percent
      bulk_density  m1_kg,m2_kg,V_m3 (or V_l)  or  density_kg_m3
      friction      angle_deg[,pair][,type]   pair: straw-straw|straw-steel, type: static|rolling
      restitution   H1_mm,H2_mm[,pair]
    """
    from dataclasses import asdict as _asdict

    from strawcal.config import load_config
    from strawcal.lab import analyse, set_toml_value, values_for_config
    from strawcal.store import atomic_write_text

    sums = analyse(csv_file, kind)
    if as_json:
        click.echo(json.dumps([_asdict(s) for s in sums], indent=2))
    for s in sums:
        unit = f" {s.unit}" if s.unit else ""
        msg = f"{s.quantity}: {s.mean:.4g}{unit} +- {s.sd:.3g} (n = {s.n})"
        if s.outliers:
            msg += ("; left out as outliers (" + s.rule + "): "
                    + ", ".join(f"line {o['line']} = {o['value']:g}" for o in s.outliers)
                    + f"; the mean of all {len(s.values)} would be {s.mean_all:.4g}{unit}")
        click.echo(msg, err=as_json)
    if into:
        target = Path(into)
        if not target.is_file():
            raise ConfigError(f"--into {into}: no such config file (copy the default with "
                              "`strawcal config > my.toml` first)")
        text = target.read_text()
        updates = values_for_config(sums)
        if not updates:
            raise ConfigError("none of these measurements is a config value (moisture content is "
                              "reported only)")
        for (section, key), value in updates.items():
            text = set_toml_value(text, section, key, value)
        tmp = target.with_name(f".{target.name}.check.toml")
        tmp.write_text(text)
        try:
            load_config(tmp)  # the edited file must still be a valid config
        finally:
            tmp.unlink()
        atomic_write_text(target, text)
        click.echo(f"wrote {', '.join(f'{s}.{k} = {v:.6g}' for (s, k), v in updates.items())} into {into}",
                   err=as_json)


@main.command("config")
@handle_errors
def config_cmd():
    """Print the embedded default configuration (the paper's wheat straw) as TOML."""
    from strawcal.config import default_config_text
    click.echo(default_config_text(), nl=False)


db_option = click.option("--db", type=click.Path(dir_okay=False), default=None,
                         help="Material database (default: $STRAWCAL_DB or ~/.local/share/strawcal/materials.sqlite).")


@main.group()
def materials():
    """The material database: calibrated parameter sets with their provenance."""


@materials.command("list")
@db_option
@handle_errors
def materials_list(db):
    """List the materials and how many parameter sets each has."""
    from strawcal.materials import MaterialDB
    m = MaterialDB(db)
    for row in m.list():
        click.echo(f"{row['name']:24s} {row['parameter_sets']:3d} set(s)  {row['description']}")


@materials.command("show")
@click.argument("name")
@db_option
@handle_errors
def materials_show(name, db):
    """Everything stored about one material (JSON)."""
    from strawcal.materials import MaterialDB
    click.echo(json.dumps(MaterialDB(db).show(name), indent=2))


@materials.command("add")
@click.option("--from-campaign", "campaign_dir", type=click.Path(file_okay=False), required=True,
              help="A finished campaign folder (with verify/summary.json).")
@click.option("--name", default=None, help="Material name (default: the config's campaign name).")
@config_option
@db_option
@handle_errors
def materials_add(campaign_dir, name, config_path, db):
    """Store a campaign's verified parameter set with its provenance."""
    from strawcal.materials import MaterialDB
    cfg = load(config_path)
    mdb = MaterialDB(db)
    set_id = mdb.add_from_campaign(campaign_dir, name, cfg)
    click.echo(f"added parameter set {set_id} to {name or cfg.campaign.name} in {mdb.path}")


@materials.command("export")
@click.argument("name")
@click.option("--format", "fmt", type=click.Choice(["liggghts", "csv", "json"]), default="liggghts",
              show_default=True)
@click.option("--set", "set_id", type=int, default=None, help="Parameter set id (default: newest).")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Write to a file instead of stdout.")
@db_option
@handle_errors
def materials_export(name, fmt, set_id, out_file, db):
    """Export a parameter set: a LIGGGHTS include of fix property/global lines, CSV or JSON."""
    from strawcal.materials import MaterialDB
    text = MaterialDB(db).export(name, fmt, set_id)
    if out_file:
        Path(out_file).write_text(text)
        click.echo(f"wrote {out_file}")
    else:
        click.echo(text, nl=False)




@main.command()
@campaign_options
@click.option("--method", type=click.Choice(["bo"]), default="bo", show_default=True,
              help="Calibration method (bo: Gaussian-process Bayesian optimisation to the target).")
@click.option("--factors", default=None, help="Factors, e.g. C,E,G (default: PB's significant, else the config's bo_factors).")
@click.option("--budget", type=int, default=None, help="Most simulations, verification included (default: config).")
@click.option("--tolerance-percent", type=float, default=None, help="Stop when a verified mean is this close (default: config, 1 %).")
@click.option("--target", type=float, default=None, help="Target angle (default: config).")
@click.option("--max-verify", type=click.IntRange(1, 1000), default=None,
              help="Most fresh seeds in one verification set (default: config, 8).")
@handle_errors
def calibrate(config_path, sets, fidelity, name, jobs, executor, scheduler, backend, retry_failed,
              quiet, responses, coded, out_dir, method, factors, budget, tolerance_percent, target,
              max_verify):
    """Calibrate to the target angle with few simulations (Bayesian optimisation)."""
    from strawcal.stages.chain import run_bo_stage
    from strawcal.stages.doe import parse_factors

    if responses:
        raise ConfigError("calibrate simulates; it does not replay a responses file")
    with StageRun(config_path, sets, fidelity, name, jobs, executor, scheduler, backend,
                  retry_failed, quiet, None, out_dir, "bo") as s:
        summary = run_bo_stage(s.cfg, s.campaign_dir, s.evaluator, out=s.out,
                               factors=parse_factors(factors), budget=budget,
                               tolerance_percent=tolerance_percent, target=target,
                               max_verify=max_verify, log=lambda m: click.echo(m, err=True))
    v = summary["verification"]
    state = "verified" if summary["success"] else "NOT verified within tolerance"
    click.echo(f"{state} after {summary['simulations_used']} simulations: "
               + (f"{v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg (n = {v['n']}, "
                  f"{v['relative_error_percent']:.2f} % "
                  "from the target) at "
                  + ", ".join(f"{k}={x:.4g}" for k, x in v["parameters"].items()) if v else "no verification run")
               + (f"; 95 % CI {v['ci95_deg'][0]:.2f}-{v['ci95_deg'][1]:.2f} deg"
                  if v and v.get("ci95_deg") else "")
               + f"; noise sd {summary['noise']['gp_white_noise_sd_deg']:.2f} deg. Outputs in {s.out}/")
    if not summary["success"]:
        sys.exit(3)



if __name__ == "__main__":  # pragma: no cover
    main()
