"""`strawcal` command line: parse, call one library function, say where results went.

Each command declares only the options it honours, from shared groups (``config_options``,
``simulation_options``, ``replay_options``, ``out_option``). Every StrawcalError, OSError
and unreadable file becomes a one-line message on stderr and a non-zero exit code; nothing
here computes anything.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import click

from strawcal.errors import (
    EXIT_INTERRUPTED,
    EXIT_RESULT_NOT_WANTED,
    ConfigError,
    InputError,
    StrawcalError,
    exit_codes,
)

EPILOG = """\b
Examples:
  strawcal simulate --fidelity tiny --out runs/try1
  strawcal simulate --set rolling_friction_straw_straw=0.25 --set G=0.02 --out runs/try2
  strawcal measure photo.jpg --mm-per-px 0.2 --overlay overlay.png --json
  strawcal run-pb --responses table6_pb.csv --coded --out runs/pb
  strawcal campaign --fidelity quick --name demo
  strawcal config --config my.toml        # the resolved config (my changes on their base)

\b
Exit codes:
""" + "".join(f"  {code}  {text}\n" for code, text in sorted(exit_codes().items()))

CHECK_OPTIONS = "STRAWCAL_CHECK_OPTIONS"  # tests: a command that leaves an option unread fails


class Options(dict):
    """A command's parsed options; records which ones the command read."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.read: set[str] = set()
        ctx = click.get_current_context(silent=True)
        self.given = {k for k in self if ctx is not None and ctx.get_parameter_source(k)
                      in (click.core.ParameterSource.COMMANDLINE, click.core.ParameterSource.ENVIRONMENT)}

    def __getitem__(self, key):
        self.read.add(key)
        return super().__getitem__(key)

    def unread(self) -> list[str]:
        return sorted(set(self) - self.read)


def command(fn):
    """The body of a command: gets one ``Options``; maps errors to a message and an exit code."""
    @functools.wraps(fn)
    def wrapper(**kwargs):
        opts = Options(kwargs)
        try:
            result = fn(opts)
        except StrawcalError as exc:
            _fail(str(exc), exc.exit_code, getattr(exc, "log_tail", ""))
        except OSError as exc:
            where = f" {exc.filename!r}" if exc.filename else ""
            _fail(f"cannot use{where}: {exc.strerror or exc}", 2)
        except KeyboardInterrupt:
            _fail("interrupted; finished runs are kept, rerun to resume.", EXIT_INTERRUPTED)
        if os.environ.get(CHECK_OPTIONS) and opts.unread():
            _fail(f"internal: options {', '.join(opts.unread())} were accepted but not read", 70)
        return result
    return wrapper


def _fail(message: str, code: int, log_tail: str = "") -> None:
    click.echo(f"strawcal: error: {message}", err=True)
    if log_tail:
        click.echo("last lines of its log:\n" + log_tail, err=True)
    sys.exit(code)


def _group(*decorators):
    def apply(fn):
        for deco in reversed(decorators):
            fn = deco(fn)
        return fn
    return apply


config_options = _group(
    click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
                 help="TOML config: only what it changes, on its `base` (default: embedded wheat straw)."),
    click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
                 help="Override a dotted config key (apparatus.lift_speed_m_s=0.5), repeatable."),
)
fidelity_option = click.option("--fidelity", default="quick", show_default=True,
                               help="Fidelity profile: tiny, quick, standard or one from the config.")
simulation_options = _group(
    fidelity_option,
    click.option("--name", default=None, help="Campaign name (default: the config's); runs/<name>."),
    click.option("--jobs", type=click.IntRange(1, 4096), default=None, help="Parallel runs (default: cores)."),
    click.option("--executor", type=click.Choice(["local", "dask", "slurm"]), default="local",
                 show_default=True, help="local processes, a Dask scheduler, or Slurm jobs "
                 "([slurm] config section, via dask-jobqueue)."),
    click.option("--scheduler", default=None, help="Dask scheduler address (with --executor dask)."),
    click.option("--backend", default="liggghts", show_default=True,
                 help="'liggghts' or python:MODULE:FUNCTION (f(parameters, seed) -> angle)."),
    click.option("--retry-failed", is_flag=True, help="Rerun runs recorded as failed (their folders are kept)."),
    click.option("--quiet", is_flag=True, help="Plain log lines only."),
)
replay_options = _group(
    click.option("--responses", type=click.Path(dir_okay=False), default=None,
                 help="Analyse this CSV (factor columns + angle) instead of simulating."),
    click.option("--coded", is_flag=True, help="The responses' factor levels are coded (-1..+1, +-alpha)."),
)
out_option = click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
                          help="Output folder (default: the campaign's folder for this stage).")
factors_option = click.option("--factors", default=None, help="Factors, by code, e.g. C,E,G.")
target_option = click.option("--target", type=float, default=None,
                             help="Target angle in deg (default: the config's).")
replicates_option = click.option(
    "--replicates", default=None, metavar="N|auto",
    help="Run each design point N seeds, in N blocks of shared seeds; auto: sized by a pilot of "
         "centre runs for power 0.8 on campaign.smallest_effect_deg (default: campaign.replicates).")


def _replication_line(rep: dict) -> str:
    from strawcal.stages.replicates import replication_text

    line = replication_text(rep)
    return line + (f"; {rep['note']}" if line and rep.get("note") else "")


def log(message: str) -> None:
    click.echo(message, err=True)


def load(opts: Options, *, contact_sets: bool = False):
    """The config of --config and --set; returns (config, contact parameters set)."""
    from strawcal.config import load_config, split_sets

    params, overrides = split_sets(opts["sets"])
    if params and not contact_sets:
        raise ConfigError("--set of a contact parameter makes no sense here; set its range in the "
                          "config ([parameters.NAME] low/high/default), or use `strawcal simulate`")
    return load_config(opts["config_path"], overrides), params


SIMULATION_FLAGS = {"fidelity": "--fidelity", "jobs": "--jobs", "executor": "--executor",
                    "scheduler": "--scheduler", "backend": "--backend", "retry_failed": "--retry-failed",
                    "quiet": "--quiet"}


def open_campaign(opts: Options, stage: str, *, replay: bool = False):
    """(config, campaign, stage folder) for a stage command; a replay neither locks nor
    simulates."""
    from strawcal_cli.progress import printer

    from strawcal.workspace import Campaign, SimulationOptions, campaign_dir

    cfg, _ = load(opts)
    out = opts["out_dir"]
    # the campaign command's --out is the campaign folder; a stage's --out its own folder
    folder = campaign_dir(cfg, opts["name"], out if stage == "" else None)
    sim = SimulationOptions(opts["fidelity"], opts["jobs"], opts["executor"], opts["scheduler"],
                            opts["backend"], opts["retry_failed"])
    quiet = opts["quiet"]
    if replay:
        unused = sorted(SIMULATION_FLAGS[k] for k in SIMULATION_FLAGS if k in opts.given)
        if unused:
            raise ConfigError(f"{', '.join(unused)} only apply when simulating; a replay of "
                              "--responses runs nothing. Drop them, or drop --responses.")
        sim = None
    elif opts["scheduler"] and opts["executor"] != "dask":
        raise ConfigError(f"--scheduler {opts['scheduler']} needs --executor dask (it was "
                          f"--executor {opts['executor']})")
    ctx = Campaign.open(cfg, folder, sim, progress=printer(quiet), log=log)
    return cfg, ctx, (Path(out) if out and stage else folder / stage if stage else folder)


def _on_sigterm(signum, frame):
    from strawcal.runner import kill_all

    kill_all()
    click.echo("strawcal: terminated; finished runs are kept, rerun to resume.", err=True)
    os._exit(143)


class _Once:
    """Refuses a single-valued option given twice before click parses (click keeps the last)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        refuse_repeated(self, ctx, args)
        return super().parse_args(ctx, args)


class OnceCommand(_Once, click.Command):
    """A command that refuses a single-valued option given twice."""


class OnceGroup(_Once, click.Group):
    """A group whose commands and subgroups refuse a single-valued option given twice."""

    command_class = OnceCommand
    group_class = type  # subgroups are OnceGroups too


def refuse_repeated(cmd: click.Command, ctx: click.Context, args: list[str]) -> None:
    """A usage error when an option that takes one value (or a flag, either spelling) appears
    more than once: `--factors C,E,G --factors C,E` ran C,E and dropped C,E,G unsaid; or when
    an option or argument is given an empty value: `--out ''` fell back to the default folder,
    `--responses ''` simulated instead of replaying, `--factors ''` searched the default ones."""
    if ctx.resilient_parsing:
        return
    try:  # click's documented OptionParser.parse_args: (values, leftover args, order seen)
        values, _, order = cmd.make_parser(ctx).parse_args(args=list(args))
    except click.UsageError:
        return  # the real parse says what is wrong
    seen = Counter(p.name for p in order if isinstance(p, click.Option) and not p.multiple and not p.count)
    twice = [p for p in cmd.get_params(ctx) if seen[p.name] > 1]
    if twice:
        names = ", ".join("/".join(p.opts + p.secondary_opts) for p in twice)
        raise click.UsageError(f"{names} given more than once; click would keep the last and drop "
                               "the others unsaid. Give it once.", ctx)
    for p in cmd.get_params(ctx):
        given = values.get(p.name)
        given = given if isinstance(given, list | tuple) else [given]
        if any(isinstance(v, str) and not v.strip() for v in given):
            fix = ("give one, or leave the option out for its default" if isinstance(p, click.Option)
                   else "name a real one")
            raise click.UsageError(f"{'/'.join(p.opts) if isinstance(p, click.Option) else p.human_readable_name}"
                                   f" is given an empty value; {fix}.", ctx)


@click.group(cls=OnceGroup, epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="strawcal")
def main():
    """Calibrate DEM contact parameters of straw against a measured angle of repose."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


# ------------------------------------------------------------------------- simulate

@main.command()
@config_options
@fidelity_option
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=None, help="Seed (default: the config's).")
@out_option
@click.option("--no-views", is_flag=True, help="Skip the rendered silhouettes (profile angle only).")
@click.option("--json", "as_json", is_flag=True, help="Print result.json to stdout.")
@command
def simulate(opts):
    """Run one cylinder-lifting repose test on real LIGGGHTS.

    --set takes contact parameters too (A-G or their names). It fills its own packing. A
    bulk-matched particle density is found once per fidelity by fill-only runs and cached in
    $XDG_CACHE_HOME/strawcal/density.
    """
    from strawcal.simulate import simulate as run_one

    cfg, params = load(opts, contact_sets=True)
    fidelity = opts["fidelity"]
    seed = cfg.campaign.seed if opts["seed"] is None else opts["seed"]
    out = Path(opts["out_dir"]) if opts["out_dir"] else Path("runs") / "simulate" / f"{fidelity}-seed{seed}"
    res = run_one(cfg, params, seed=seed, fidelity=fidelity, out_dir=out,
                  render_views=not opts["no_views"], log=log)
    as_json = opts["as_json"]
    if as_json:
        click.echo(json.dumps(res.to_json(), indent=2, sort_keys=True))
    angle = f"{res.angle_deg:.2f} +- {res.angle_sd_deg:.2f} deg ({res.angle_method})" \
        if res.angle_deg is not None else "no angle"
    bulk = (f"fill {res.bulk_density_kg_m3:.1f} kg/m3 with {res.particle_density_kg_m3:.1f} kg/m3 "
            f"particles ({res.density_mode}), " if res.bulk_density_kg_m3 is not None else "")
    click.echo(f"{res.status}: {angle}; {bulk}{res.n_particles or 0} spheres, "
               f"{res.wall_time_s or 0:.1f} s wall; results in {out}/result.json", err=as_json)
    if res.reason:  # an ok run's reason is a note (a timeout while it rested on, say)
        click.echo(f"{'note' if res.status == 'ok' else 'reason'}: {res.reason}", err=True)
    if res.status != "ok":
        sys.exit(0 if res.status == "standing" else EXIT_RESULT_NOT_WANTED)


# -------------------------------------------------------------------------- measure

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


def _band(text):
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--band {text!r} must be two fractions like 0.2,0.8") from None
    return lo, hi


@main.command()
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="IMAGE...")
@click.option("--roi", default=None, metavar="x,y,w,h", help="Region of interest in pixels.")
@click.option("--mm-per-px", type=float, default=None, help="Image scale in mm per pixel.")
@click.option("--reference-mm", type=float, default=None,
              help="Real width (mm) of the ROI (or the whole image): sets the scale.")
@click.option("--threshold", "method", type=click.Choice(["isodata", "otsu"]), default="isodata",
              show_default=True, help="Threshold method (isodata: the paper's iterative method).")
@click.option("--polarity", type=click.Choice(["auto", "dark", "light"]), default="auto",
              show_default=True, help="Is the pile darker or lighter than the background?")
@click.option("--band", default=None, metavar="LOW,HIGH",
              help="Height band of the flank fit, as fractions of the pile height (default: the "
                   "config's campaign.flank_band_low/high, 0.2,0.8, the band the simulations fit).")
@click.option("--base-row", type=int, default=None, help="Row of the base line (default: found).")
@click.option("--overlay", type=click.Path(), default=None,
              help="Write a PNG with the mask, boundary, fitted lines and angles (several images: "
                   "an existing folder, one PNG per image).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@config_options
@command
def measure(opts):
    """Measure the repose angle of a pile in side photos: one photo per repetition of the
    physical test gives each angle and the target with its own uncertainty (mean, sd, n,
    95 % CI) for campaign.target_angle_deg, target_sd_deg and target_n."""
    from strawcal.profile import draw_overlay, extract_profile, read_image, write_png
    from strawcal.verdict import target_from_angles

    if opts["mm_per_px"] is not None and opts["reference_mm"] is not None:
        raise ConfigError("give either --mm-per-px or --reference-mm, not both")
    images = list(opts["images"])
    overlay = opts["overlay"]
    if overlay and len(images) > 1 and not Path(overlay).is_dir():
        raise InputError(f"--overlay {overlay}: with {len(images)} images give an existing folder "
                         "(one overlay PNG per image is written there)")
    _refuse_repeated_photos(images, overlay)
    cfg, _ = load(opts)
    if opts["band"] is not None and (opts["config_path"] or opts["sets"]):
        raise ConfigError("--band beside --config or --set: give the band once, with --band or as "
                          "campaign.flank_band_low/high in the config (the simulations read it there)")
    roi, band = _roi(opts["roi"]), (_band(opts["band"]) if opts["band"] is not None else cfg.flank_band)
    measured = []
    for image in images:  # every photo is measured before any overlay is written
        img = read_image(image)
        try:
            res = extract_profile(img, roi=roi, method=opts["method"], polarity=opts["polarity"],
                                  band=band, base_row=opts["base_row"], mm_per_px=opts["mm_per_px"],
                                  reference_mm=opts["reference_mm"])
        except StrawcalError as e:
            if len(images) == 1:
                raise
            raise type(e)(f"{image}: {e}") from None
        measured.append((image, img, res))
    results = []
    for image, img, res in measured:
        out_png = None
        if overlay:
            out_png = Path(overlay) / f"{Path(image).stem}_overlay.png" if len(images) > 1 else Path(overlay)
            write_png(out_png, draw_overlay(img, res))
        results.append((image, res, out_png))
    target = target_from_angles([r.angle_deg for _, r, _ in results]) if len(results) > 1 else None
    if opts["as_json"]:
        if target is None:
            click.echo(json.dumps(results[0][1].summary(), indent=2))
        else:
            click.echo(json.dumps({"images": [{"image": str(i), **r.summary()} for i, r, _ in results],
                                   "target": target}, indent=2))
        return
    for image, res, out_png in results:
        click.echo((f"{image}: " if len(results) > 1 else "")
                   + f"angle {res.angle_deg:.2f} deg (left {res.left_deg:.2f}, right {res.right_deg:.2f};"
                   f" R2 {res.left.r2:.3f}/{res.right.r2:.3f})"
                   + (f"; height {res.height_mm:.1f} mm, base {res.base_width_mm:.1f} mm"
                      if res.height_mm is not None else f"; height {res.height_px} px")
                   + (f"; overlay {out_png}" if out_png else ""))
    click.echo(f"flank fit over {100 * band[0]:g}-{100 * band[1]:g} % of the pile height")
    if target is not None:
        click.echo(f"target: {target['mean_deg']:.2f} +- {target['sd_deg']:.2f} deg (n = {target['n']}, "
                   f"95 % CI {target['ci95_deg'][0]:.2f}-{target['ci95_deg'][1]:.2f} deg); in the config: "
                   f"target_angle_deg = {target['mean_deg']:.2f}, target_sd_deg = {target['sd_deg']:.2f}, "
                   f"target_n = {target['n']}")


def _from_folder(value, command_name):
    """An explicit ``--from`` folder, which must hold a stage's summary: without one the stage
    would silently fall back to --factors and the config's ranges."""
    if value is None:
        return None
    folder = Path(value)
    if not (folder / "summary.json").is_file():
        raise InputError(f"--from {value}: no summary.json there; point --from at the output folder "
                         f"of `{command_name}`, or leave it out")
    return folder


def _refuse_repeated_photos(images, overlay):
    """One photo per repetition: the same file twice (by path or by content) would count one
    repetition twice and shrink the target's sd; two images with one name would write one
    overlay over the other."""
    import hashlib

    seen, stems = {}, {}
    for image in images:
        p = Path(image)
        if not p.is_file():
            continue  # read_image names it
        digest = hashlib.sha256(p.read_bytes()).hexdigest()
        if digest in seen:
            raise InputError(f"{image} is the same photo as {seen[digest]}: give one photo per "
                             "repetition of the physical test, each once")
        seen[digest] = image
        if overlay and len(images) > 1:
            if p.stem in stems:
                raise InputError(f"--overlay: {image} and {stems[p.stem]} would both write "
                                 f"{p.stem}_overlay.png; rename one of them")
            stems[p.stem] = image


# --------------------------------------------------------------------------- stages

def _report_dropped(summary):
    if summary.dropped:
        log("dropped runs: " + "; ".join(summary.dropped))


@main.command("run-pb")
@config_options
@simulation_options
@replay_options
@out_option
@click.option("--alpha", type=float, default=None, help="Significance level in (0, 1) (default: config, 0.1).")
@replicates_option
@click.option("--center-points", type=click.IntRange(0, 50), default=None,
              help="Centre runs per block (noise and curvature; default: campaign.pb_center_points).")
@command
def run_pb_cmd(opts):
    """Plackett-Burman screening of the seven contact parameters (12 runs) and its ANOVA."""
    from strawcal.stages.pb import run_pb

    responses = opts["responses"]
    cfg, ctx, out = open_campaign(opts, "pb", replay=bool(responses))
    with ctx as c:
        s = run_pb(cfg, out, responses=Path(responses) if responses else None, coded=opts["coded"],
                   evaluator=c.evaluator, alpha=opts["alpha"], replicates=opts["replicates"],
                   center_points=opts["center_points"])
    click.echo(f"significant at p < {s.alpha:g}: {', '.join(s.significant) or 'none'}; ranking "
               f"{' > '.join(s.ranking)}; model F = {s.model['F']:.2f}, p = {s.model['p']:.4f}; "
               f"levels: {s.coding}. Outputs in {out}/")
    if s.curvature:
        click.echo(f"curvature (centre points): F = {s.curvature['F']:.2f}, p = {s.curvature['p']:.4f}")
    if line := _replication_line(s.replication):
        click.echo(line)
    _report_dropped(s)


@main.command()
@config_options
@simulation_options
@replay_options
@out_option
@click.option("--from", "pb_dir", type=click.Path(file_okay=False), default=None,
              help="PB output folder (default: the campaign's pb/).")
@factors_option
@click.option("--mode", type=click.Choice(["paper", "gradient"]), default="paper", show_default=True,
              help="paper: equal steps across the ranges (Table 8); gradient: Box-Wilson from the centre.")
@click.option("--steps", type=click.IntRange(2, 100), default=None, help="Number of steps (default: config).")
@replicates_option
@command
def steepest(opts):
    """Steepest ascent along the significant factors; picks the CCD region."""
    from strawcal.stages.steepest import run_steepest
    from strawcal.stages.tables import parse_factors

    responses = opts["responses"]
    given = _from_folder(opts["pb_dir"], "strawcal run-pb")
    cfg, ctx, out = open_campaign(opts, "steepest", replay=bool(responses))
    with ctx as c:
        pb_dir = given or c.folder / "pb"
        s = run_steepest(cfg, out, pb_dir=pb_dir, factors=parse_factors(opts["factors"]),
                         responses=Path(responses) if responses else None, coded=opts["coded"],
                         evaluator=c.evaluator, mode=opts["mode"], n_steps=opts["steps"],
                         replicates=opts["replicates"])
    click.echo(f"factors {', '.join(s.factors)} ({s.factor_choice}); best step {s.best_step}: "
               f"{s.best_angle_deg:.2f} deg ({s.best_relative_error_percent:.2f} % from the target); "
               "CCD region " + ", ".join(f"{k} {r['center']:.4g} +- {r['half_range']:.3g}"
                                         for k, r in s.ccd_region.items()) + f". Outputs in {out}/")
    _report_dropped(s)


@main.command()
@config_options
@simulation_options
@replay_options
@out_option
@click.option("--from", "steepest_dir", type=click.Path(file_okay=False), default=None,
              help="Steepest-ascent output folder (default: the campaign's steepest/ when simulating).")
@factors_option
@target_option
@click.option("--region", type=click.Choice(["design", "factorial"]), default="design", show_default=True,
              help="Optimise inside the design's region (a rotatable CCD's ball of radius alpha, a "
                   "face-centred CCD's cube) or the factorial cube +-1.")
@replicates_option
@command
def ccd(opts):
    """Central composite design, quadratic response surface, stationary point, optimum."""
    from strawcal.stages.ccd import run_ccd
    from strawcal.stages.tables import parse_factors

    responses = opts["responses"]
    given = _from_folder(opts["steepest_dir"], "strawcal steepest")
    cfg, ctx, out = open_campaign(opts, "ccd", replay=bool(responses))
    with ctx as c:
        st = given or (None if responses else c.folder / "steepest")
        s = run_ccd(cfg, out, steepest_dir=st, factors=parse_factors(opts["factors"]),
                    responses=Path(responses) if responses else None, coded=opts["coded"],
                    evaluator=c.evaluator, target=opts["target"], region=opts["region"],
                    replicates=opts["replicates"])
    click.echo(f"R2 {s.r2:.4f}, adj R2 {s.adj_r2:.4f}, pred R2 {s.pred_r2_text()}, C.V. {s.cv_percent:.3f} %, "
               f"adeq precision {s.adeq_precision:.2f}; {s.design['kind']} design, alpha "
               f"{s.design['alpha']:.5g}")
    click.echo(s.equation_coded)
    sp = s.stationary_point
    click.echo(f"stationary point: {sp['kind']}" + (
        f" at {sp['predicted_angle_deg']:.2f} deg ("
        + ("inside" if sp.get("inside_design_region") else "outside") + " the design's region)"
        if sp.get("coded") else ""))
    for w in s.warnings:
        log(f"warning: {w}")
    o = s.optimum
    if o.reachable:
        click.echo(f"optimum ({s.design['search_region']}): "
                   + ", ".join(f"{k}={v:.4g}" for k, v in o.parameters.items())
                   + f" -> {o.predicted_angle_deg:.2f} deg")
    else:
        log(o.message)
    if line := _replication_line(s.replication):
        click.echo(line)
    click.echo(f"Outputs in {out}/")
    _report_dropped(s)


@main.command("pso-bp")
@config_options
@click.option("--name", default=None, help="Campaign name (default: the config's).")
@replay_options
@out_option
@factors_option
@target_option
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=None,
              help="Seed of split, PSO and training (default: the config's).")
@click.option("--hidden", default="7", show_default=True, help="Hidden layer sizes, e.g. 7 or 8,4.")
@click.option("--trainer", type=click.Choice(["lm", "adam"]), default="lm", show_default=True,
              help="Fine-tuning after PSO: Levenberg-Marquardt (trainlm) or Adam with dropout.")
@command
def pso_bp_cmd(opts):
    """PSO-trained BP network, inverse PSO to the target, and a cross-validated comparison
    of RSM, PSO-BP and a Gaussian process (data: --responses or the campaign's CCD)."""
    from strawcal.stages.psobp import run_pso_bp
    from strawcal.stages.tables import parse_factors
    from strawcal.surrogate.bpnn import BPSettings
    from strawcal.workspace import campaign_dir

    hidden = opts["hidden"]
    try:
        sizes = tuple(int(v) for v in hidden.split(","))
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1 or max(sizes) > 256:
        raise ConfigError(f"--hidden {hidden!r} must be layer sizes 1-256 separated by commas, e.g. 7")
    cfg, _ = load(opts)
    folder = campaign_dir(cfg, opts["name"])
    out = Path(opts["out_dir"]) if opts["out_dir"] else folder / "pso-bp"
    responses = opts["responses"]
    s = run_pso_bp(cfg, out, responses=Path(responses) if responses else None, coded=opts["coded"],
                   ccd_dir=folder / "ccd", factors=parse_factors(opts["factors"]), target=opts["target"],
                   seed=opts["seed"], settings=BPSettings(hidden=sizes, trainer=opts["trainer"]))
    if s.network_note:
        log("note: " + s.network_note)
    else:
        click.echo("PSO-BP  " + "  ".join(f"{k}: R {v['r']:.4f} MSE {v['mse']:.4f}" for k, v in s.metrics.items()))
    click.echo("cross-validation (LOO RMSE / Q2, k-fold RMSE, mean loss +- SE):")
    for k, v in s.cross_validation.items():
        click.echo(f"  {k:7s} {v['loo_rmse']:.4f} / {v['loo_q2']:.4f}, {v['kfold_rmse']:.4f}, "
                   f"{v['loss']:.4f} +- {v['loss_se']:.4f}" + ("   <- recommended" if k == s.recommended_model else ""))
    click.echo(f"rule: {s.recommendation_rule}")
    o = s.optimum
    click.echo(f"optimum ({o.model}): " + ", ".join(f"{k}={v:.4g}" for k, v in o.parameters.items())
               + f" -> {o.predicted_angle_deg:.3f} deg" + (
                   "; PSO-BP's own: " + ", ".join(f"{k}={v:.4g}" for k, v in s.optimum_pso_bp.parameters.items())
                   if s.optimum_pso_bp else ""))
    if o.message:
        log("warning: " + o.message)
    click.echo(f"{s.wall_time_s:.1f} s. Outputs in {out}/"
               + (f" (network: {out / s.model_file})" if s.model_file else ""))


@main.command()
@click.argument("model", type=click.Path(dir_okay=False))
@click.argument("points", nargs=-1, metavar="NAME=VALUE...")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="A CSV of points (one column per model input, by name or code).")
@command
def predict(opts):
    """Predict angles with a trained PSO-BP network (model.pt of `strawcal pso-bp`)."""
    from strawcal.surrogate.bpnn import load_bp, predict_points

    model = load_bp(opts["model"])
    for point, angle, outside in predict_points(model, assignments=list(opts["points"]),
                                                csv_path=opts["csv_path"]):
        click.echo(", ".join(f"{n}={v:.4g}" for n, v in point.items()) + f" -> {angle:.3f} deg"
                   + ("  (outside the training range: extrapolation)" if outside else ""))


@main.command()
@config_options
@simulation_options
@out_option
@click.option("--from", "ccd_dir", type=click.Path(file_okay=False), default=None,
              help="A CCD, pso-bp, bo or mfbo output folder (default: the campaign's ccd/).")
@click.option("--at", "at", multiple=True, metavar="NAME=VALUE",
              help="Verify this set instead of a stage's optimum: contact parameters (A-G or "
                   "their names), the rest at the config's defaults; repeatable.")
@click.option("--seeds", "n_seeds", type=click.IntRange(1, 10000), default=None,
              help="Verification seeds (default: config).")
@click.option("--tolerance-percent", type=float, default=None,
              help="Equivalence margin in % of the target (default: config, 1 %).")
@command
def verify(opts):
    """Simulate the calibrated optimum with fresh seeds and judge it by an equivalence test.

    Exits 0 when verified (the 90 % CI of mean - target inside +-tolerance), 3 otherwise
    (consistent or rejected; the summary is written either way)."""
    from strawcal.config import split_sets
    from strawcal.stages.verify import run_verify
    from strawcal.verdict import Verdict

    at = None
    if opts["at"]:
        if opts["ccd_dir"]:
            raise ConfigError("--at and --from both name the set to verify; give one of them")
        at, dotted = split_sets(opts["at"], "--at")
        if dotted:
            raise ConfigError(f"--at {next(iter(dotted))}: --at takes contact parameters (A-G or "
                              "their names); give config keys with --set")
    cfg, ctx, out = open_campaign(opts, "verify")
    with ctx as c:
        v = run_verify(cfg, out, ccd_dir=Path(opts["ccd_dir"]) if opts["ccd_dir"] else c.folder / "ccd",
                       evaluator=c.evaluator, n_seeds=opts["n_seeds"],
                       tolerance_percent=opts["tolerance_percent"], at=at)
    click.echo(Verdict.from_json(v.equivalence).sentence()
               + (f"; at this scatter about {v.seeds_needed} seeds would verify a set that is on "
                  "target (power 0.8)"
                  if v.verdict != "verified" and v.seeds_needed else "") + f". Outputs in {out}/")
    _echo_intervals(v.verdict, v.parameter_intervals, cfg)
    if v.verdict != "verified":
        sys.exit(EXIT_RESULT_NOT_WANTED)


@main.command()
@config_options
@simulation_options
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Campaign folder (default: runs/<name>).")
@click.option("--method", type=click.Choice(["classic", "bo"]), default="classic", show_default=True,
              help="classic: PB -> steepest -> CCD -> surrogates -> verification (the paper); "
                   "bo: Bayesian optimisation (far fewer simulations).")
@replicates_option
@command
def campaign(opts):
    """The whole chain: PB -> steepest ascent -> CCD -> surrogates -> verification -> report.

    Exits 0 when the calibration is verified, 3 otherwise (the report is written either way)."""
    from strawcal.report import write_report
    from strawcal.stages.bo import run_bo_stage
    from strawcal.stages.chain import run_campaign

    cfg, ctx, _ = open_campaign(opts, "")
    method = opts["method"]
    with ctx as c:
        ev = c.evaluator
        log(f"campaign {c.folder} at fidelity {ev.fidelity} ({ev.executor_kind} executor, backend "
            f"{ev.backend}, method {method})")
        if method == "bo":
            if opts["replicates"] is not None:
                raise ConfigError("--replicates applies to the classic chain's designs; BO replicates "
                                  "where its noise estimate needs them")
            bo = run_bo_stage(cfg, c.folder, ev, log=log)
            report, verified = write_report(cfg, c.folder), None
            log(f"bo: {'verified' if bo.success else 'not verified'} after {bo.simulations_used} simulations")
        else:
            res = run_campaign(cfg, c.folder, ev, log=log, replicates=opts["replicates"])
            report, verified = res.report, res.verify
    click.echo(f"report: {report} (and report.html)")
    if method == "bo":
        verdict = bo.verification["verdict"] if bo.verification else None
    else:
        verdict = verified.verdict if verified is not None and verified.mean_angle_deg is not None else None
    if verdict:
        from strawcal.verdict import set_label
        click.echo(f"verdict: {verdict}; " + (
            f"store the calibrated set with its verdict: strawcal materials add --from-campaign {c.folder}"
            if set_label(verdict) == "calibrated" else "a rejected set is a candidate, not a calibration"))
    else:
        click.echo("verdict: none, no verification ran (the report says why)")
    if verdict != "verified":  # as verify and calibrate: 0 only for a verified calibration
        sys.exit(EXIT_RESULT_NOT_WANTED)


@main.command()
@config_options
@simulation_options
@out_option
@click.option("--method", type=click.Choice(["bo", "mfbo"]), default="bo", show_default=True,
              help="bo: Gaussian-process Bayesian optimisation at --fidelity; mfbo: multi-fidelity "
                   "(co-kriging over --fidelities, verification at the highest).")
@click.option("--fidelities", default=None, metavar="LOW,HIGH",
              help="mfbo: the fidelities, cheap first, e.g. quick,standard.")
@click.option("--costs", default=None, metavar="F=C,...",
              help="mfbo: relative cost per run of each fidelity, e.g. quick=1,standard=38 "
                   "(default: from the fidelity table's measured run times).")
@click.option("--ci-half-width", type=float, default=None,
              help="mfbo: the 95 % CI half-width (deg) the verification must reach (default 2).")
@click.option("--factors", default=None,
              help="Factors, e.g. C,E,G (default: PB's significant, else the config's bo_factors).")
@click.option("--budget", type=click.IntRange(1, 10000000), default=None,
              help="bo: most simulations, verification included (default: config); mfbo: most cost "
                   "units (a run costs its fidelity's cost; default 20 high-fidelity runs).")
@click.option("--tolerance-percent", type=float, default=None,
              help="Stop when a verified mean is this close (default: config, 1 %).")
@target_option
@click.option("--max-verify", type=click.IntRange(1, 1000), default=None,
              help="Most fresh seeds in one verification set (default: config, 8).")
@command
def calibrate(opts):
    """Calibrate to the target angle with few simulations (Bayesian optimisation)."""
    from strawcal.stages.bo import run_bo_stage
    from strawcal.stages.tables import parse_factors

    if opts["method"] == "mfbo":
        return _calibrate_mfbo(opts)
    for flag, key in (("--fidelities", "fidelities"), ("--costs", "costs"), ("--ci-half-width", "ci_half_width")):
        if opts[key] is not None:
            raise ConfigError(f"{flag} applies to --method mfbo")
    cfg, ctx, out = open_campaign(opts, "bo")
    with ctx as c:
        s = run_bo_stage(cfg, c.folder, c.evaluator, out=out, factors=parse_factors(opts["factors"]),
                         budget=opts["budget"], tolerance_percent=opts["tolerance_percent"],
                         target=opts["target"], max_verify=opts["max_verify"], log=log)
    v = s.verification
    if v and v.get("equivalence"):
        from strawcal.verdict import Verdict, attempts_text
        click.echo(Verdict.from_json(v["equivalence"]).sentence())
        if text := attempts_text(s.attempts, v):
            click.echo(f"  {text}")
    state = "verified" if s.success else "NOT verified within tolerance"
    click.echo(f"{state} after {s.simulations_used} simulations: "
               + (f"{v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg (n = {v.get('n_ok', v['n'])}"
                  + (f" heaps of {v['n']} runs" if v.get("n_ok", v["n"]) != v["n"] else "") + ", "
                  f"{v['relative_error_percent']:.2f} % from the target) at "
                  + ", ".join(f"{k}={x:.4g}" for k, x in v["parameters"].items()) if v else "no verification run")
               + (f"; 95 % CI {v['ci95_deg'][0]:.2f}-{v['ci95_deg'][1]:.2f} deg" if v and v.get("ci95_deg") else "")
               + f"; noise sd {s.noise['gp_white_noise_sd_deg']:.2f} deg. Outputs in {out}/")
    if not s.success:
        sys.exit(EXIT_RESULT_NOT_WANTED)


def _echo_intervals(verdict: str, intervals: dict, cfg) -> None:
    """The calibrated values with their intervals; a rejected verification's are a candidate only."""
    from strawcal.verdict import intervals_text, set_label
    if intervals:
        click.echo(f"{set_label(verdict)}: " + intervals_text(intervals, {f.name: f.unit for f in cfg.space.factors}))


def _calibrate_mfbo(opts):
    from strawcal.stages.artifacts import PBSummary, out_of_range_sentence
    from strawcal.stages.mfbo import default_costs, mfbo_evaluators, run_mfbo
    from strawcal.stages.pb import screened_space
    from strawcal.stages.tables import parse_factors
    from strawcal.verdict import Verdict, attempts_text

    if not opts["fidelities"]:
        raise ConfigError("--method mfbo needs --fidelities LOW,HIGH, e.g. quick,standard")
    fids = [f.strip() for f in opts["fidelities"].split(",") if f.strip()]
    if len(fids) != 2 or fids[0] == fids[1]:
        raise ConfigError(f"--fidelities {opts['fidelities']!r} must name two different fidelities, cheap "
                          "first, e.g. quick,standard")
    if "fidelity" in opts.given:
        raise ConfigError("--method mfbo runs at --fidelities; drop --fidelity")
    cfg, ctx, out = open_campaign(opts, "mfbo")
    for f in fids:
        cfg.fidelity(f)
    if opts["costs"]:
        costs = {}
        for item in opts["costs"].split(","):
            name, _, value = item.partition("=")
            try:
                costs[name.strip()] = float(value)
            except ValueError:
                raise ConfigError(f"--costs {opts['costs']!r} must look like quick=1,standard=38") from None
    else:
        costs = default_costs(fids)
    if set(costs) != set(fids):
        raise ConfigError(f"--costs must give each of {', '.join(fids)} a cost")
    budget = opts["budget"] or 20 * costs[fids[1]]
    with ctx as c:
        evs = mfbo_evaluators(c.evaluator, fids)
        space = cfg.space
        factors = parse_factors(opts["factors"])
        if PBSummary.exists(c.folder / "pb"):
            pb = PBSummary.read(c.folder / "pb")
            space = screened_space(cfg, pb)
            factors = factors or pb.significant or None
        factors = factors or cfg.campaign.bo_factors.split(",")
        tol = cfg.campaign.tolerance_percent if opts["tolerance_percent"] is None else opts["tolerance_percent"]
        ci = 2.0 if opts["ci_half_width"] is None else opts["ci_half_width"]
        s = run_mfbo(cfg, out, evs, factors=factors, costs=costs, space=space, target=opts["target"],
                     tolerance_percent=tol, budget=budget, ci_half_width_deg=ci,
                     max_verify=opts["max_verify"] or 40, log=log)
    v = s.verification
    if v:
        click.echo(Verdict.from_json(v["equivalence"]).sentence() + f" (95 % CI half-width {v['ci95_half_width_deg']:.2f} deg)")
        if text := attempts_text(s.attempts, v):
            click.echo(f"  {text}")
        _echo_intervals(v["verdict"], s.parameter_intervals, cfg)
    if s.out_of_range:
        click.echo("Stopped: " + out_of_range_sentence(s.out_of_range, s.target_angle_deg, s.fidelities[-1]))
    click.echo(f"{'goal reached' if s.success else 'goal NOT reached'}: cost {s.cost_used:g} of {s.budget:g} ("
               + ", ".join(f"{f}: {d['simulations']} runs" for f, d in s.per_fidelity.items())
               + f"; rho {s.rho:.2f}). Outputs in {out}/")
    if not s.success:
        sys.exit(EXIT_RESULT_NOT_WANTED)


@main.command()
@config_options
@click.option("--name", default=None, help="Campaign name (default: the config's).")
@click.option("--out", "campaign_dir", type=click.Path(file_okay=False), default=None,
              help="Campaign folder (default: runs/<name>).")
@command
def report(opts):
    """Write report/report.md and report.html from a campaign's stage folders."""
    from strawcal.report import write_report
    from strawcal.workspace import campaign_dir

    cfg, _ = load(opts)
    d = campaign_dir(cfg, opts["name"], opts["campaign_dir"])
    if not d.is_dir():
        raise InputError(f"no campaign at {d}; give --name or --out of an existing campaign folder")
    click.echo(f"report: {write_report(cfg, d)}")


@main.command()
@config_options
@click.option("--name", default=None, help="Campaign name (default: the config's).")
@click.option("--out", "campaign_dir", type=click.Path(file_okay=False), default=None,
              help="Campaign folder (default: runs/<name>).")
@click.option("--watch", type=click.FloatRange(1, 3600), default=None, metavar="SECONDS",
              help="Print it again every SECONDS until the campaign stops (Ctrl-C ends it).")
@click.option("--json", "as_json", is_flag=True, help="Print the status as JSON.")
@command
def status(opts):
    """What a campaign has done, stage by stage: runs finished, failed and running, the
    latest angles, the ETA of the batch it runs. Works from another terminal while the
    campaign runs; it never takes the campaign's lock."""
    from strawcal.status import campaign_status, status_text
    from strawcal.store import json_safe
    from strawcal.workspace import campaign_dir

    cfg, _ = load(opts)
    folder = campaign_dir(cfg, opts["name"], opts["campaign_dir"])
    watch, as_json = opts["watch"], opts["as_json"]
    if watch and as_json:
        raise ConfigError("--watch and --json do not mix: --json prints one status for a program")
    while True:
        st = campaign_status(folder)
        if as_json:
            click.echo(json.dumps(json_safe(st.to_json()), indent=2))
            return
        if watch and sys.stdout.isatty():
            click.clear()
        click.echo(status_text(st))
        if not watch or not st.running:
            return
        time.sleep(watch)


# ------------------------------------------------------------------- lab and config

@main.command()
@click.argument("csv_file", type=click.Path(dir_okay=False))
@click.option("--kind", type=click.Choice(["moisture", "bulk_density", "friction", "restitution"]),
              default=None, help="Kind of measurement (default: from the column names).")
@click.option("--into", "into", type=click.Path(dir_okay=False), default=None,
              help="Write the measured values into this material config (other lines kept).")
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON.")
@command
def lab(opts):
    """Bench measurements -> DEM inputs: moisture, bulk density, friction (tan theta), restitution.

    \b
    Columns (units in the names):
      moisture      W1_g,W2_g,W3_g  or  moisture_percent
      bulk_density  m1_kg,m2_kg,V_m3 (or V_l)  or  density_kg_m3
      friction      angle_deg[,pair][,type]   pair: straw-straw|straw-steel, type: static|rolling
      restitution   H1_mm,H2_mm[,pair]
      any kind      trial, sample, note: row labels; any other column is refused
    """
    from dataclasses import asdict

    from strawcal.lab import analyse, write_into_config

    sums = analyse(opts["csv_file"], opts["kind"])
    as_json = opts["as_json"]
    if as_json:
        click.echo(json.dumps([asdict(s) for s in sums], indent=2))
    for s in sums:
        unit = f" {s.unit}" if s.unit else ""
        msg = (f"{s.quantity}: {s.mean:.4g}{unit} +- {s.sd:.3g} (n = {s.n})" if s.sd is not None
               else f"{s.quantity}: {s.mean:.4g}{unit} (n = 1: no sd from a single trial)")
        if s.outliers:
            msg += ("; left out as outliers (" + s.rule + "): "
                    + ", ".join(f"line {o['line']} = {o['value']:g}" for o in s.outliers)
                    + f"; the mean of all {len(s.values)} would be {s.mean_all:.4g}{unit}")
        click.echo(msg, err=as_json)
    into = opts["into"]
    if into:
        updates = write_into_config(into, sums)
        click.echo(f"wrote {', '.join(f'{s}.{k} = {v:.6g}' for (s, k), v in updates.items())} into {into}",
                   err=as_json)


@main.command("config")
@config_options
@command
def config_cmd(opts):
    """Print a configuration as TOML: the embedded default (the paper's wheat straw), or with
    --config/--set the resolved one (the file's changes on its base, then the overrides)."""
    from strawcal.config import default_config_text, document_to_toml

    if opts["config_path"] is None and not opts["sets"]:
        click.echo(default_config_text(), nl=False)
        return
    cfg, _ = load(opts)
    click.echo(f"# resolved from {cfg.source}\n" + document_to_toml(cfg.document), nl=False)


# ------------------------------------------------------------------------ materials

db_option = click.option("--db", type=click.Path(dir_okay=False), default=None,
                         help="Material database (default: $STRAWCAL_DB or ~/.local/share/strawcal/materials.sqlite).")


@main.group()
def materials():
    """The material database: calibrated parameter sets with their provenance."""


@materials.command("list")
@db_option
@command
def materials_list(opts):
    """List the materials and how many parameter sets each has."""
    from strawcal.materials import MaterialDB

    for row in MaterialDB(opts["db"], create=False).list():
        click.echo(f"{row['name']:24s} {row['parameter_sets']:3d} set(s)  {row['description']}")


@materials.command("show")
@click.argument("name")
@db_option
@command
def materials_show(opts):
    """Everything stored about one material (JSON)."""
    from strawcal.materials import MaterialDB

    click.echo(json.dumps(MaterialDB(opts["db"], create=False).show(opts["name"]), indent=2))


@materials.command("add")
@click.option("--from-campaign", "campaign_dir", type=click.Path(file_okay=False), required=True,
              help="A finished campaign folder (with verify/, bo/ or mfbo/summary.json).")
@click.option("--stage", type=click.Choice(["verify", "bo", "mfbo"]), default=None,
              help="Whose verification to store (default: the only one the campaign has).")
@click.option("--name", default=None, help="Material name (default: the config's campaign name).")
@config_options
@db_option
@command
def materials_add(opts):
    """Store a campaign's verified parameter set with its provenance."""
    from strawcal.materials import MaterialDB, campaign_calibration

    cfg, _ = load(opts)
    calibration = campaign_calibration(opts["campaign_dir"], opts["name"], cfg, stage=opts["stage"])
    mdb = MaterialDB(opts["db"])
    set_id = mdb.add_calibration(calibration)
    click.echo(f"added parameter set {set_id} to {calibration.material} in {mdb.path}")


@materials.command("export")
@click.argument("name")
@click.option("--format", "fmt", type=click.Choice(["liggghts", "csv", "json"]), default="liggghts",
              show_default=True)
@click.option("--set", "set_id", type=int, default=None, help="Parameter set id (default: newest).")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Write to a file instead of stdout.")
@db_option
@command
def materials_export(opts):
    """Export a parameter set: a LIGGGHTS include of fix property/global lines, CSV or JSON."""
    from strawcal.materials import MaterialDB
    from strawcal.store import atomic_write_text

    text = MaterialDB(opts["db"], create=False).export(opts["name"], opts["fmt"], opts["set_id"])
    out_file = opts["out_file"]
    if out_file:
        if not Path(out_file).parent.is_dir():
            raise InputError(f"--out {out_file}: the folder {Path(out_file).parent} does not exist")
        atomic_write_text(Path(out_file), text)
        click.echo(f"wrote {out_file}")
    else:
        click.echo(text, nl=False)


if __name__ == "__main__":  # pragma: no cover
    main()
