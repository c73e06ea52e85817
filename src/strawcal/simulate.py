"""One repose test: deck -> LIGGGHTS -> measurement -> result.json.

``simulate`` validates everything before it writes a file, runs LIGGGHTS through the
runner, measures the pile (geometric profile angle; image angle when views are rendered)
and writes ``result.json`` atomically as the last step. A crashed, hung or unstable run is
a result with its status and reason, never an exception.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import shutil
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .bulk import bulk_density
from .cohesion import CONVERSION_TEXT
from .config import Config, Fidelity
from .deck import DECK_NAME, RESTART_NAME, RunSpec, deck_context, run_id_for, run_inputs, write_deck
from .dump import read_dump
from .errors import ConfigError, InputError, SimulationError, StrawcalError
from .geometric import is_standing, no_angle_status, pile_shape, profile_angle
from .runner import (
    LOG_NAME,
    STDOUT_NAME,
    Progress,
    find_liggghts,
    liggghts_version,
    run_liggghts,
    tail,
)
from .store import RESULT_NAME, atomic_write_json, atomic_write_text, json_safe

STATUSES = ("ok", "failed", "timeout", "unstable", "standing")


@dataclass
class RunResult:
    """The record of one simulation (the content of result.json)."""

    status: str
    reason: str
    run_id: str
    parameters: dict[str, float]
    seed: int
    fidelity: str
    angle_deg: float | None = None
    angle_sd_deg: float | None = None
    angle_method: str = "profile"
    profile: dict[str, Any] = field(default_factory=dict)
    image: dict[str, Any] = field(default_factory=dict)
    n_particles: int | None = None
    simulated_time_s: float | None = None
    timestep_s: float | None = None  # the deck's timestep (it follows the particle density)
    fill_timestep_s: float | None = None  # the fill's (timestep_s unless the fidelity sets its own)
    wall_time_s: float | None = None
    log_path: str = ""
    run_dir: str = ""
    liggghts_version: str = ""
    strawcal_version: str = __version__
    cohesion: dict[str, Any] = field(default_factory=dict)
    phases: dict[str, Any] = field(default_factory=dict)
    # the fill, weighed like the paper's container (strawcal.bulk), and where it came from
    bulk_density_kg_m3: float | None = None
    particle_density_kg_m3: float | None = None
    density_mode: str = "particle"
    packing_id: str | None = None
    bulk: dict[str, Any] = field(default_factory=dict)
    # what the run leaves to look at (strawcal.media): ParaView collection, movie, their cost
    media: dict[str, Any] = field(default_factory=dict)
    # the pile again at the fidelity's rest_checkpoints_s, after the rest criterion stopped
    rest_checkpoints: list[dict[str, Any]] = field(default_factory=list)
    # what the config put into the run besides its parameters (strawcal.deck.run_inputs)
    inputs: dict[str, Any] = field(default_factory=dict)
    # only for a run that blew up and was run again (`execute_run`): the step fractions of the
    # attempt that gave this result and the blown-up attempt (reason, timesteps, costs, where)
    rescue: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return json_safe(asdict(self))

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunResult:
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in data.items() if k in known})


RUN_README = """# strawcal run {run_id}

| file | what |
|---|---|
| `in.repose` | the rendered LIGGGHTS deck; rerun by hand here with `liggghts -in in.repose` |
| `straw_*.multisphere`, `tube.stl` | the particle templates and the lifted cylinder it reads |
| `log.liggghts`, `stdout.txt` | the LIGGGHTS log and its console output |
| `filled.dump`, `final.dump` | positions after filling and of the final pile (`id type x y z radius`) |
| `rest_*.dump` | only with the fidelity option `rest_checkpoints_s`: the pile again at those times after the lift |
| `packing.restart` | only when the run starts from a shared packing: that packing's restart file |
| `views/*.png` | side-view silhouettes of the final pile, with the fitted flanks |
| `post/repose.pvd` | open in ParaView: the spheres (part 0) and the cylinder (part 1) as one time series; the `.vtp`/`.vtm` files it lists are LIGGGHTS' `dump custom/vtk` and `dump mesh/vtm` (fidelity option `vtk`) |
| `collapse.webp`, `collapse.mp4` | the collapse movie, side view with the cylinder (fidelity option `movie`; its frames, dumped into `frames/`, are removed once it is made) |
| `blown_up_fill/` | only when the fill blew up at the fidelity's `fill_timestep_rayleigh_fraction` and the run was run again at its own step throughout: the blown-up attempt's deck, log and record (`attempt.json`) |
| `blown_up/` | only when the run blew up and was run again at the fidelity's `rescue_timestep_rayleigh_fraction`: the blown-up attempt's deck, log and record (`attempt.json`) |
| `result.json` | status, reason, parameters, seed, fidelity, angles, costs, and the config values it ran with (`inputs`) |

Parameters (natural units): {params}
Seed {seed}, fidelity {fidelity}. {conversion}
"""


def prepare_run(config: Config, parameters: dict[str, float], seed: int, fidelity: str,
                executable: str | None = None, *, phase: str = "full",
                packing_id: str | None = None) -> tuple[RunSpec, str, str]:
    """Validate a run and compute its id without writing anything."""
    spec = RunSpec({k: float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v
                    for k, v in _named(config, parameters).items()}, seed, fidelity, phase, packing_id)
    config.fidelity(fidelity)
    if config.straw.density_mode == "bulk-matched" and config.density_matched_for != fidelity:
        raise ConfigError(f"the bulk-matched particle density is not resolved for fidelity {fidelity!r};"
                          " strawcal.density.resolve_density(config, fidelity, ...) finds it first")
    config.space.validate_point(spec.parameters)
    version = liggghts_version(executable)
    run_id = run_id_for(config, spec, version)
    deck_context(config, spec, run_id)  # raises ConfigError before any file exists
    return spec, run_id, version


def _named(config: Config, parameters: dict[str, Any]) -> dict[str, Any]:
    return {config.space.factor(k).name: v for k, v in parameters.items()}


def simulate(config: Config, parameters: dict[str, float], *, seed: int, fidelity: str,
             out_dir: str | Path, executable: str | None = None, render_views: bool = True,
             overwrite: bool = False, density_cache: str | Path | None = None,
             log=None) -> RunResult:
    """Run one repose test into ``out_dir`` and return its result (also in result.json).

    The run fills its own packing. A bulk-matched particle density is found first by
    fill-only runs (``strawcal.density``), cached in ``density_cache`` (default:
    $XDG_CACHE_HOME/strawcal/density); ``log`` receives its progress lines and those of the
    run: each phase of the deck it reaches, and at least once a minute the step it is at.
    """
    from .density import default_cache_dir, resolve_density

    config.fidelity(fidelity)
    config.space.validate_point(_named(config, parameters))
    find_liggghts(executable)
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise InputError(f"output directory {str(out)!r} is not empty; choose a new --out or "
                             "remove it first (strawcal never overwrites a run).")
    if config.density_matched_for != fidelity:
        config, _ = resolve_density(config, fidelity, density_cache or default_cache_dir(),
                                    executable, log=log)
    spec, run_id, version = prepare_run(config, parameters, seed, fidelity, executable)
    if out.exists() and any(out.iterdir()):
        shutil.rmtree(out)  # overwrite=True (checked above)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SimulationError(f"cannot create run directory {str(out)!r}: {exc.strerror}") from None
    return execute_run(config, spec, run_id, version, out, executable, render_views, log=log)


# what the deck does after each phase line it prints (templates/repose.in.j2)
_NEXT = {None: "filling the cylinder", "settled": "striking the fill off at the rim",
         "filled": "lifting the cylinder", "lifted": "the column collapses and comes to rest",
         "rest": "writing the pile", "done": "measuring the pile"}


def _said(key: str, value: str) -> str:
    if key == "reached":
        return "at rest" if value == "yes" else "not at rest by the rest time limit"
    try:
        return f"rms velocity {float(value):.3g} m/s"
    except ValueError:
        return f"rms velocity {value}"


def progress_lines(log, timestep_s: float, run_dir: Path, checkpoints: bool = False,
                   fill_timestep_s: float | None = None):
    """A `Progress` callback for ``run_liggghts`` that writes one line per phase and
    heartbeat to ``log``: wall seconds, the step and the simulated time, what comes next
    (``checkpoints``: the deck rests on after its pile to ``rest_checkpoints_s``). Up to the
    settled fill the steps are ``fill_timestep_s`` long where that is given (the deck carries
    the step counter on at the run's step after it)."""
    state: dict[str, str | None] = {"phase": None}
    following = {**_NEXT, "rest": "resting on to the checkpoints"} if checkpoints else _NEXT

    def show(p: Progress) -> None:
        filling = state["phase"] is None or p.phase == "settled"
        dt = fill_timestep_s if filling and fill_timestep_s else timestep_s
        at = (f"step {p.step}, {p.step * dt:.3f} s simulated, {p.atoms} spheres"
              if p.step is not None else "starting")
        if p.phase is None:
            log(f"  [{p.wall_s:5.0f} s] {at}: {following.get(state['phase'], 'resting on')}")
            return
        state["phase"] = p.phase
        said = ", ".join(_said(k, v) for k, v in p.fields.items() if k in ("vrms", "reached"))
        log(f"  [{p.wall_s:5.0f} s] {p.phase}" + (f" ({said})" if said else "")
            + f" at {at}; next: {following.get(p.phase, 'resting on')}")

    log(f"  LIGGGHTS runs in {run_dir} (its log: {run_dir / LOG_NAME})")
    return show


RESCUE_DIR = "blown_up"
FILL_RESCUE_DIR = "blown_up_fill"
ATTEMPT_NAME = "attempt.json"


def execute_run(config: Config, spec: RunSpec, run_id: str, version: str, out: Path,
                executable: str | None, render_views: bool = True,
                packing_dir: Path | None = None, log=None) -> RunResult:
    """Write the deck into an existing empty ``out``, run it and write result.json (the store
    calls this too); ``log``, when given, hears of the run's progress (`progress_lines`).

    A "lift" run starts from the restart file of its packing in ``packing_dir``, which is
    linked (or copied) into ``out`` so that the run folder reruns by hand on its own. A run
    that blows up is run again (`_rescue`), each time at most once:

    - in its fill, where the fidelity fills at a longer step of its own
      (``fill_timestep_rayleigh_fraction``): at the run's own step throughout, which the
      fill's step was only a saving on (a shared packing's lift run fills nothing);
    - then, where it blows up (again), at the fidelity's ``rescue_timestep_rayleigh_fraction``
      where that is set.

    So a seed whose fill cannot take the longer step keeps its place in the sample, rather
    than leaving out the packings that blow up.
    """
    def attempt(cfg: Config) -> RunResult:
        return _attempt(cfg, spec, run_id, version, out, executable, render_views, packing_dir, log)

    fid = config.fidelity(spec.fidelity)
    result = attempt(config)
    if (result.status == "unstable" and fid.fill_timestep_rayleigh_fraction > fid.timestep_rayleigh_fraction
            and spec.phase != "lift" and "settled" not in result.phases):  # blown up in its own fill
        result = _rescue(config, result, spec, out, log, attempt, FILL_RESCUE_DIR,
                         dataclasses.replace(fid, fill_timestep_rayleigh_fraction=0.0),
                         f"in its fill at {fid.fill_timestep_rayleigh_fraction:g}", "the run's")
    if result.status == "unstable" and fid.rescue_timestep_rayleigh_fraction:
        # the whole rerun at the rescue's step, the fill's too: the density match's fill blew up too
        result = _rescue(config, result, spec, out, log, attempt, RESCUE_DIR,
                         dataclasses.replace(fid, timestep_rayleigh_fraction=fid.rescue_timestep_rayleigh_fraction,
                                             rescue_timestep_rayleigh_fraction=0.0,
                                             fill_timestep_rayleigh_fraction=0.0),
                         f"at {fid.timestep_rayleigh_fraction:g}", "the rescue's")
    atomic_write_json(out / RESULT_NAME, result.to_json())
    return result


def _rescue(config: Config, blown: RunResult, spec: RunSpec, out: Path, log, attempt, kept_name: str,
            again: Fidelity, where: str, whose: str) -> RunResult:
    """Run a blown-up run once more in ``out`` (``attempt``: the run under a given config)
    under the fidelity ``again``. The blown-up attempt moves into ``out/kept_name/`` with its
    record (attempt.json, not result.json, so that no reader counts it as a run); ``where``
    and ``whose`` say in the reason where it blew up and whose step the rerun took. The
    result is the second attempt's, under the same run id and inputs (the run as asked for),
    its wall time both attempts' and its ``rescue`` the first attempt's (with that attempt's
    own ``rescue``, where it was a rerun already); killed in between, the folder has no
    result.json and counts as unfinished."""
    fid = config.fidelity(spec.fidelity)
    kept = out / kept_name
    kept.mkdir()
    for path in list(out.iterdir()):
        if path.name not in (RESCUE_DIR, FILL_RESCUE_DIR):
            path.rename(kept / path.name)
    first = {"timestep_rayleigh_fraction": fid.timestep_rayleigh_fraction, "timestep_s": blown.timestep_s,
             "fill_timestep_s": blown.fill_timestep_s,
             "reason": blown.reason.replace(str(out / LOG_NAME), str(kept / LOG_NAME)),
             "wall_time_s": blown.wall_time_s, "simulated_time_s": blown.simulated_time_s,
             "log_path": str(kept / LOG_NAME), "record": str(kept / ATTEMPT_NAME)}
    if blown.rescue:
        first["rescue"] = blown.rescue
    atomic_write_json(kept / ATTEMPT_NAME, {**blown.to_json(), "reason": first["reason"],
                                            "log_path": first["log_path"], "run_dir": str(kept)})
    if log is not None:
        log(f"  the run blew up {where} of the Rayleigh time (kept in {kept});"
            f" once more at {again.timestep_rayleigh_fraction:g} throughout")
    result = attempt(dataclasses.replace(config, fidelities={**config.fidelities, spec.fidelity: again}))
    result.inputs = blown.inputs
    result.wall_time_s = (result.wall_time_s or 0.0) + (blown.wall_time_s or 0.0)
    result.rescue = {"timestep_rayleigh_fraction": again.timestep_rayleigh_fraction,
                     "fill_timestep_rayleigh_fraction": again.fill_timestep_rayleigh_fraction, "blown_up": first}
    if result.status == "unstable":
        result.reason = (f"blew up {where} and again at {whose} "
                         f"{again.timestep_rayleigh_fraction:g} of the Rayleigh time: {result.reason}")
    return result


def _attempt(config: Config, spec: RunSpec, run_id: str, version: str, out: Path,
             executable: str | None, render_views: bool, packing_dir: Path | None, log) -> RunResult:
    """One LIGGGHTS run of the deck in ``out`` and its measurement (`execute_run`)."""
    fid = config.fidelity(spec.fidelity)
    ctx = write_deck(out, config, spec, run_id)
    restart = Path(packing_dir) / RESTART_NAME if packing_dir is not None else None
    if spec.phase == "lift" and restart is not None and restart.is_file():
        _link_or_copy(restart, out / RESTART_NAME)
    atomic_write_text(out / "README.md", RUN_README.format(
        run_id=run_id, params=", ".join(f"{k}={v:g}" for k, v in sorted(spec.parameters.items())),
        seed=spec.seed, fidelity=spec.fidelity, conversion=CONVERSION_TEXT))
    result = RunResult(
        status="failed", reason="", run_id=run_id,
        parameters={k: float(v) for k, v in sorted({**config.space.defaults(),
                                                     **spec.parameters}.items())},
        seed=spec.seed, fidelity=spec.fidelity, run_dir=str(out), liggghts_version=version,
        cohesion={"conversion": config.contact.cohesion_conversion, "text": CONVERSION_TEXT,
                  "energy_density_straw_straw_j_m3": ctx["cohesion_energy_density_straw_straw"],
                  "energy_density_straw_steel_j_m3": ctx["cohesion_energy_density_straw_steel"],
                  "similarity_scale": ctx["cohesion_similarity_scale"]},
        particle_density_kg_m3=config.straw.density_kg_m3, density_mode=config.straw.density_mode,
        packing_id=spec.packing_id, inputs=run_inputs(config, spec.fidelity),
    )
    if spec.phase == "lift" and not (out / RESTART_NAME).is_file():
        result.reason = (f"its shared packing {spec.packing_id} has no restart file "
                         f"({RESTART_NAME} in {str(packing_dir)!r}); rerun with --retry-failed")
        return result
    if render_views:  # load OpenCV while LIGGGHTS runs, not after it
        threading.Thread(target=importlib.import_module, args=("strawcal.render",), daemon=True).start()
    try:
        outcome = run_liggghts(out, DECK_NAME, fid.timeout_s, executable,
                               None if log is None else progress_lines(log, ctx["timestep"], out,
                                                                       bool(ctx["rest_checkpoints"]),
                                                                       ctx["fill_timestep"]))
    except BaseException:
        # interrupted: leave the folder recognisably unfinished (no result.json)
        raise
    result.status, result.reason = outcome.status, outcome.reason
    result.wall_time_s = outcome.wall_time_s
    result.log_path = outcome.log_path
    result.phases = outcome.phases
    result.timestep_s = ctx["timestep"]
    result.fill_timestep_s = ctx["fill_timestep"]
    last = next((outcome.phases[k] for k in ("done", *(f"checkpoint{cp['index']}" for cp in
                                                       reversed(ctx["rest_checkpoints"])), "rest")
                 if k in outcome.phases), None)  # the last phase it reached
    if last is not None and str(last.get("step", "")).isdigit():
        result.simulated_time_s = int(last["step"]) * ctx["timestep"]
    rested = _timed_out_resting_on(outcome, ctx)
    if rested:
        # the run's own pile (the rest criterion's, final.dump) is whole: keep it and the
        # checkpoints reached, and say which were cut off
        result.status, result.reason = "ok", f"{outcome.reason} while resting on to the checkpoints"
    if result.status == "ok":
        try:
            _weigh_fill(result, out, ctx, config.straw.density_kg_m3)
            if spec.phase != "pack":
                _measure(result, out, ctx, fid, render_views, config.campaign.angle_method, config.flank_band)
                _measure_checkpoints(result, out, ctx, fid, render_views, config.flank_band)
        except StrawcalError as exc:
            result.status, result.reason = "failed", f"measurement failed: {exc}"
    if ("done" in outcome.phases or rested) and spec.phase != "pack":
        from .media import run_media
        result.media = run_media(out, ctx, outcome.phases)
    if result.status != "ok" and not result.reason:
        result.reason = "unknown"
    if result.status in ("failed", "unstable", "timeout"):
        result.reason += f" (log: {result.log_path}; last lines: " + \
            " | ".join(tail(Path(result.log_path) if result.log_path else out / STDOUT_NAME, 3).splitlines()) + ")"
    return result


def _link_or_copy(src: Path, dest: Path) -> None:
    try:
        os.link(src, dest)  # the restart is read-only input: one copy on disk for all points
    except OSError:
        shutil.copyfile(src, dest)


def _weigh_fill(result: RunResult, out: Path, ctx: dict[str, Any], particle_density: float) -> None:
    """The bulk density of the struck (or settled) fill, as section 2.2.3 weighs the straw."""
    filled = read_dump(out / "filled.dump")
    if len(filled) == 0:
        return
    b = bulk_density(filled["x"], filled["y"], filled["z"], filled["radius"],
                     particle_density_kg_m3=particle_density,
                     cylinder_radius_m=ctx["cylinder_radius"], strike_height_m=ctx["strike_z"])
    result.bulk_density_kg_m3 = b.bulk_density_kg_m3
    result.bulk = b.to_json()
    result.n_particles = len(filled)


def _measure(result: RunResult, out: Path, ctx: dict[str, Any], fid, render_views: bool,
             method: str, band: tuple[float, float]) -> None:
    final = read_dump(out / "final.dump")
    filled = read_dump(out / "filled.dump")
    result.n_particles = len(final)
    if len(final) == 0:
        result.status, result.reason = "failed", "no particles were inserted (check fill_volume_fraction)"
        return
    args = (final["x"], final["y"], final["z"], final["radius"])
    prof = profile_angle(*args, n_sectors=fid.n_sectors)
    result.profile = asdict(prof)
    shape_final = pile_shape(*args)
    shape_filled = pile_shape(filled["x"], filled["y"], filled["z"], filled["radius"])
    result.profile["fill_height_m"] = shape_filled.height_m
    result.profile["n_particles_filled"] = len(filled)
    if render_views:
        from .render import measure_views  # OpenCV only when views are wanted
        result.image = measure_views(final, out / "views", n_views=fid.n_views, band=band)
    wall_deg = result.image.get("angle_deg") if result.image else None
    if is_standing(shape_final, shape_filled, ctx["cylinder_radius"], wall_deg):
        result.status = "standing"
        result.reason = (f"the column did not collapse: it kept {shape_final.height_m * 1e3:.1f} of "
                         f"{shape_filled.height_m * 1e3:.1f} mm height, footprint "
                         f"{shape_final.footprint_radius_m * 1e3:.1f} mm from the axis (cylinder radius "
                         f"{ctx['cylinder_radius'] * 1e3:.1f} mm)"
                         + (f", walls at {wall_deg:.0f} deg" if wall_deg is not None else "") + "; no angle")
        return
    if method == "image" and result.image.get("angle_deg") is not None:
        result.angle_deg, result.angle_sd_deg = result.image["angle_deg"], result.image["sd_deg"]
        result.angle_method = "image"
    elif method == "image" and result.image:  # views rendered, none gave an angle
        result.status, result.reason = no_angle_status(result.image)
    elif math.isfinite(prof.angle_deg):
        result.angle_deg, result.angle_sd_deg = prof.angle_deg, prof.sd_deg
        result.angle_method = "profile"
    else:
        result.status, result.reason = "failed", "no flank could be fitted in any sector or view"


def _timed_out_resting_on(outcome, ctx: dict[str, Any]) -> bool:
    """True when LIGGGHTS was killed for its timeout after the rest criterion had stopped the
    run, i.e. while it rested on to the rest checkpoints (``final.dump`` is written by then,
    or is being written: ``read_dump`` refuses a truncated one)."""
    return (outcome.status == "timeout" and bool(ctx["rest_checkpoints"]) and "rest" in outcome.phases
            and ctx.get("phase") != "pack")


def _measure_checkpoints(result: RunResult, out: Path, ctx: dict[str, Any], fid, render_views: bool,
                         band: tuple[float, float]) -> None:
    """Measure the pile at each rest checkpoint (``rest_K.dump``) as ``_measure`` measures the
    final pile: the image angle of the same views (no pictures kept) and the profile angle."""
    lifted = result.phases.get("lifted", {}).get("step")
    dt = ctx["timestep"]
    for cp in ctx["rest_checkpoints"]:
        k = cp["index"]
        line = result.phases.get(f"checkpoint{k}", {})
        entry: dict[str, Any] = {"index": k, "after_lift_s": cp["after_lift_s"]}
        if str(line.get("step", "")).isdigit():
            step = int(line["step"])
            entry.update(step=step, time_s=step * dt, vrms=float(line.get("vrms", "nan")))
            if str(lifted).isdigit():
                entry["rest_s"] = (step - int(lifted)) * dt
        elif "done" not in result.phases:  # cut off before it: its dump may be half written
            entry["error"] = f"not reached: {result.reason or 'the run stopped'}"
            result.rest_checkpoints.append(entry)
            continue
        dump = out / f"rest_{k}.dump"
        snap = read_dump(dump) if dump.is_file() else None
        if snap is None or len(snap) == 0:
            entry["error"] = f"{dump.name} is missing or empty"
            result.rest_checkpoints.append(entry)
            continue
        prof = profile_angle(snap["x"], snap["y"], snap["z"], snap["radius"], n_sectors=fid.n_sectors)
        entry["profile_angle_deg"] = prof.angle_deg if math.isfinite(prof.angle_deg) else None
        if render_views:
            from .render import measure_views
            image = measure_views(snap, None, n_views=fid.n_views, band=band)
            entry.update(image_angle_deg=image.get("angle_deg"), image_sd_deg=image.get("sd_deg"),
                         image=image)
        result.rest_checkpoints.append(entry)
