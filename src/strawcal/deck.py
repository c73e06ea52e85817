"""Render LIGGGHTS repose-test decks from Jinja templates with strictly validated values.

Only numbers and enumerated keywords reach a deck: ``_check_context`` walks the whole
template context and rejects anything else before a file is written, so no text from a
configuration can become a LIGGGHTS command (LIGGGHTS has a ``shell`` command).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import shutil
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2

from . import __version__
from .cohesion import effective_modulus, effective_radius, sjkr_energy_density
from .config import DEFAULT_FLANK_BAND, Config, Fidelity
from .errors import ConfigError
from .particles import StrawTemplate, straw_templates, tube_stl

TEMPLATE_NAME = "repose.in.j2"
DECK_NAME = "in.repose"
RESTART_NAME = "packing.restart"
PHASES = ("full", "pack", "lift")
OUTPUT_FOLDERS = ("post", "frames")  # ParaView files and movie frames (strawcal.media)
# the per-sphere quantities of the ParaView files (id_multisphere: the straw a sphere belongs to)
VTK_FIELDS = {"straw": ("id", "id_multisphere", "type", "x", "y", "z", "vx", "vy", "vz", "radius", "mass"),
              "spheres": ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius", "mass")}
_SAFE_WORD = re.compile(r"^[A-Za-z0-9_.\-]{1,80}$")


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one simulation: natural parameter values, seed, fidelity,
    and which part of the test it runs.

    ``phase`` is "full" (fill, lift, rest), "pack" (fill and strike off only, ending in a
    restart file: a shared packing) or "lift" (start from the packing ``packing_id``).
    """

    parameters: dict[str, float]
    seed: int
    fidelity: str
    phase: str = "full"
    packing_id: str | None = None

    def __post_init__(self):
        if self.phase not in PHASES:
            raise ConfigError(f"run phase {self.phase!r} is not one of {', '.join(PHASES)}")
        if (self.phase == "lift") != (self.packing_id is not None):
            raise ConfigError("a 'lift' run needs the id of its packing, and only a 'lift' run has one")


def template_text() -> str:
    return resources.files("strawcal_templates").joinpath(TEMPLATE_NAME).read_text()


def _num(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"deck value {value!r} is not a finite number")
    return repr(int(value)) if isinstance(value, int) else f"{value:.10g}"


def _pairs(matrix: Any) -> str:
    return " ".join(_num(v) for row in matrix for v in row)


def _check_context(value: Any, where: str = "deck") -> None:
    if isinstance(value, bool):
        raise ConfigError(f"{where}: booleans must be rendered as keywords")
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r} is not finite; refusing to write a deck")
        return
    if isinstance(value, str):
        if not _SAFE_WORD.match(value):
            raise ConfigError(f"{where} = {value!r} is not a plain keyword (letters, digits, '_', "
                              "'.', '-'); refusing to write it into a LIGGGHTS deck")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            _check_context(v, f"{where}.{k}")
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_context(v, f"{where}[{i}]")
        return
    raise ConfigError(f"{where}: unsupported deck value of type {type(value).__name__}")


def _prime_at_least(n: int) -> int:
    def is_prime(k: int) -> bool:
        if k < 2 or k % 2 == 0:
            return k == 2
        return all(k % d for d in range(3, int(k**0.5) + 1, 2))
    while not is_prime(n):
        n += 1
    return n


def liggghts_seeds(seed: int, count: int) -> list[int]:
    """Distinct primes > 10000 derived from one run seed (LIGGGHTS wants primes)."""
    out, base = [], 10007 + (seed % 100_000) * 97
    for _ in range(count):
        p = _prime_at_least(base if not out else out[-1] + 1 + (seed % 13))
        out.append(p)
    return out


def rayleigh_time(radius_m: float, density: float, shear_modulus: float, poisson: float) -> float:
    """Rayleigh time pi r sqrt(rho/G) / (0.1631 nu + 0.8766), in s."""
    return math.pi * radius_m * math.sqrt(density / shear_modulus) / (0.1631 * poisson + 0.8766)


def rolling_coefficients(config: Config, straw_straw: float, straw_steel: float) -> list[list[float]]:
    """LIGGGHTS rolling-friction matrix from EDEM-style coefficients.

    epsd2/cdt scale the rolling torque with R* = RiRj/(Ri+Rj); EDEM uses the particle
    radius. With the "edem" convention a straw-straw coefficient is doubled (equal spheres:
    R* = r/2) so that the torque matches EDEM's; wall contacts already have R* = r.
    """
    factor = 2.0 if config.contact.rolling_friction_convention == "edem" else 1.0
    return [[straw_straw * factor, straw_steel], [straw_steel, straw_steel]]


def contact_matrices(config: Config, p: dict[str, float], radius_m: float,
                     similarity: float = 1.0) -> dict[str, Any]:
    """Per type-pair matrices (1 = straw, 2 = steel) of restitution, friction, rolling
    friction and sjkr energy density for natural parameter values ``p``."""
    e_ss = effective_modulus(config.straw, config.straw)
    e_sw = effective_modulus(config.straw, config.steel)
    gamma = p["jkr_surface_energy"]
    k_ss = similarity * sjkr_energy_density(gamma, e_ss, effective_radius(radius_m, radius_m))
    k_sw = similarity * sjkr_energy_density(gamma, e_sw, effective_radius(radius_m, None))
    return {
        "restitution": [[p["restitution_straw_straw"], p["restitution_straw_steel"]],
                        [p["restitution_straw_steel"], p["restitution_straw_steel"]]],
        "friction": [[p["static_friction_straw_straw"], p["static_friction_straw_steel"]],
                     [p["static_friction_straw_steel"], p["static_friction_straw_steel"]]],
        "rolling_friction": rolling_coefficients(config, p["rolling_friction_straw_straw"],
                                                 p["rolling_friction_straw_steel"]),
        "cohesion": [[k_ss, k_sw], [k_sw, 0.0]],
        "cohesion_energy_density_straw_straw": k_ss,
        "cohesion_energy_density_straw_steel": k_sw,
    }


def deck_context(config: Config, spec: RunSpec, run_id: str) -> tuple[dict[str, Any], list[StrawTemplate]]:
    """The validated template context of a run (numbers and keywords only)."""
    fid: Fidelity = config.fidelity(spec.fidelity)
    config.space.validate_point(spec.parameters)
    p = {**config.space.defaults(), **spec.parameters}
    if isinstance(spec.seed, bool) or not isinstance(spec.seed, int) or not 0 <= spec.seed < 2**31:
        raise ConfigError(f"seed = {spec.seed!r} must be a whole number in [0, 2^31).")

    r = config.particles.sphere_radius_mm * 1e-3
    radius_cyl = 0.5 * config.apparatus.cylinder_inner_diameter_mm * 1e-3 * fid.cylinder_scale
    height_cyl = config.apparatus.cylinder_height_mm * 1e-3 * fid.cylinder_scale
    if radius_cyl < 3 * r:
        raise ConfigError(f"the cylinder radius at fidelity {fid.name} ({radius_cyl * 1e3:.1f} mm) is"
                          f" smaller than 3 sphere radii ({3 * r * 1e3:.1f} mm); raise cylinder_scale.")
    if config.particles.model == "straw":
        templates = straw_templates(config, fid)
    else:
        templates = [StrawTemplate("sphere", 1, r, 0.0, 1.0, 2 * r)]

    t_r = rayleigh_time(r, config.straw.density_kg_m3, config.straw.shear_modulus_pa,
                        config.straw.poisson_ratio)
    dt = fid.timestep_rayleigh_fraction * t_r
    # a shared packing's lift run fills nothing: it steps at dt throughout
    dt_fill = (fid.fill_timestep_rayleigh_fraction or fid.timestep_rayleigh_fraction) * t_r
    if spec.phase == "lift":
        dt_fill = dt
    check_steps = max(1, round(fid.check_interval_s / dt))
    fill_check_steps = max(1, round(fid.check_interval_s / dt_fill))
    clearance = 5 * r
    lift_dist = height_cyl + clearance
    straw_e = config.straw.youngs_modulus_pa

    similarity = fid.effective_cohesion_scale  # see Fidelity.cohesion_scale
    matrices = contact_matrices(config, p, r, similarity)

    seeds = liggghts_seeds(spec.seed, len(templates) + 2)
    ctx: dict[str, Any] = {
        "strawcal_version": __version__,
        "run_id": run_id,
        "phase": spec.phase,
        "packing_id": spec.packing_id or "none",
        "restart_file": RESTART_NAME,
        # contact-property fixes get other ids after read_restart, so that no value stored in
        # the packing's restart file can come back in place of this point's own
        "prop": "c" if spec.phase == "lift" else "m",
        "resettle_steps": max(1, round(fid.resettle_s / dt)),
        "fidelity": fid.name,
        "seed": spec.seed,
        "parameters": [[k, float(v)] for k, v in sorted(p.items())],
        "model": config.particles.model,
        "half_width": max(5.0 * radius_cyl, radius_cyl + 0.6 * height_cyl / math.tan(math.radians(12))),
        "z_min": -2.0 * r,
        "z_max": max(height_cyl + lift_dist, fid.fill_height_ratio * height_cyl) + 2 * clearance,
        "skin": r,
        "youngs_straw": straw_e,
        "youngs_steel": config.steel.youngs_modulus_pa,
        "poisson_straw": config.straw.poisson_ratio,
        "poisson_steel": config.steel.poisson_ratio,
        "density_straw": config.straw.density_kg_m3,
        **matrices,
        "cohesion_similarity_scale": similarity,
        "rolling_model": config.contact.rolling_friction_model,
        "tangential_reduce": "on" if config.contact.tangential_reduce else "off",
        "timestep": dt,
        "fill_timestep": dt_fill,
        "rayleigh_time": t_r,
        "radius": r,
        "templates": [{"seed": s, "n_spheres": t.n_spheres, "file": f"straw_{t.name}.multisphere",
                       "fraction": t.mass_fraction} for s, t in zip(seeds, templates, strict=False)],
        "pdd_seed": seeds[-2],
        "insert_seed": seeds[-1],
        "cylinder_radius": radius_cyl,
        "cylinder_height": height_cyl,
        "fill_radius": radius_cyl - 1.05 * r,
        "fill_z_low": 1.05 * r,
        "fill_z_high": fid.fill_height_ratio * height_cyl - 1.05 * r,
        "fill_volume_fraction": fid.fill_volume_fraction,
        "strike_z": height_cyl,
        "check_steps": check_steps,
        "fill_check_steps": fill_check_steps,
        "settle_checks": max(1, round(fid.settle_max_s / (fill_check_steps * dt_fill))),
        "settle_vrms": fid.rest_vrms_m_s,
        "lift_speed": config.apparatus.lift_speed_m_s,
        "lift_steps": max(1, math.ceil(lift_dist / config.apparatus.lift_speed_m_s / dt)),
        "rest_min_steps": max(1, round(fid.rest_min_s / dt)),
        "rest_checks": max(1, round((fid.rest_max_s - fid.rest_min_s) / (check_steps * dt))),
        "rest_vrms": fid.rest_vrms_m_s,
        "rest_checkpoints": [{"index": i, "after_lift_s": t, "steps": max(1, round(t / dt))}
                             for i, t in enumerate(fid.rest_checkpoints_s, start=1)],
        "vtk": fid.vtk,
        "movie": "yes" if fid.movie else "no",
        "frame_steps": max(1, round(fid.frame_interval_s / dt)),
    }
    _check_context(ctx)
    ctx["vtk_fields"] = " ".join(VTK_FIELDS[config.particles.model])  # constant keywords
    return ctx, templates


@functools.lru_cache(maxsize=1)
def _template() -> jinja2.Template:
    """The compiled deck template: once per process, and from Jinja's bytecode cache (keyed
    by the template's checksum) across processes when the temporary directory allows one."""
    try:
        cache = jinja2.FileSystemBytecodeCache()
    except (OSError, RuntimeError):  # pragma: no cover - no usable or no safe temporary directory
        cache = None
    env = jinja2.Environment(loader=jinja2.FunctionLoader(
                                 lambda name: template_text() if name == TEMPLATE_NAME else None),
                             bytecode_cache=cache, undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, autoescape=False)
    env.filters["num"] = _num
    env.filters["pairs"] = _pairs
    return env.get_template(TEMPLATE_NAME)


def render_deck(ctx: dict[str, Any]) -> str:
    """Render the repose deck; a missing variable is a bug reported with its name."""
    try:
        return _template().render(**ctx)
    except jinja2.UndefinedError as exc:  # pragma: no cover - template/context mismatch
        raise ConfigError(f"deck template {TEMPLATE_NAME} needs a value it was not given: {exc}") from None


def run_inputs(config: Config, fidelity: str, *, hashed: bool = False) -> dict[str, Any]:
    """The config's part in a run besides its parameters and seed: the fidelity's physics,
    materials, apparatus, contact law, particle model and angle method (result.json's
    ``inputs``, so that a stored run says what it simulated, and how its angle was fitted).
    ``hashed``: as the run id hashes them, without the options that are off or at their
    defaults (no rest checkpoints, straight straw, the 20-80 % flank band), so that runs from
    before those options keep their ids."""
    fid = config.fidelity(fidelity)
    band = {} if hashed and config.flank_band == DEFAULT_FLANK_BAND else {"flank_band": list(config.flank_band)}
    return {
        "fidelity": fid.physics() if hashed else
        {k: v for k, v in asdict(fid).items() if k not in fid.OUTPUT_FIELDS},
        "straw": asdict(config.straw), "steel": asdict(config.steel),
        "apparatus": asdict(config.apparatus), "contact": asdict(config.contact),
        "particles": config.particles.physics() if hashed else asdict(config.particles),
        "angle_method": config.campaign.angle_method,
        **band,
    }


def run_id_for(config: Config, spec: RunSpec, liggghts_version: str) -> str:
    """A short hash of the resolved inputs: parameters, seed, fidelity, physics, template."""
    payload = {
        "parameters": {k: float(v) for k, v in sorted({**config.space.defaults(),
                                                        **spec.parameters}.items())},
        "seed": spec.seed,
        "phase": spec.phase,
        "packing_id": spec.packing_id,
        **run_inputs(config, spec.fidelity, hashed=True),
        "template": hashlib.sha256(template_text().encode()).hexdigest(),
        "liggghts": liggghts_version,
    }
    digest = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    return digest[:16]


def write_deck(run_dir: Path, config: Config, spec: RunSpec, run_id: str) -> dict[str, Any]:
    """Write in.repose and its inputs into run_dir; return the context used."""
    ctx, templates = deck_context(config, spec, run_id)
    deck = render_deck(ctx)
    from .particles import write_inputs  # local import keeps the module graph flat
    write_inputs(run_dir, templates if config.particles.model == "straw" else [],
                 tube_stl(ctx["cylinder_radius"], ctx["cylinder_height"], 0.0005))
    wanted = {"post": ctx["vtk"] != "off", "frames": ctx["movie"] == "yes"}
    for folder in OUTPUT_FOLDERS:  # LIGGGHTS writes into them but does not make them
        if wanted[folder] and spec.phase != "pack":
            (run_dir / folder).mkdir(exist_ok=True)
    (run_dir / DECK_NAME).write_text(deck)
    return ctx


def copy_deck(run_dir: Path, dest: Path) -> Path:
    """Copy a run's deck and the inputs it reads (no outputs) into a new folder ``dest``, where
    ``liggghts -in in.repose`` reruns it by hand; return ``dest``."""
    dest.mkdir(parents=True)
    for f in [run_dir / DECK_NAME, *run_dir.glob("straw_*.multisphere"), run_dir / "tube.stl",
              run_dir / RESTART_NAME]:
        if f.exists():
            shutil.copy(f, dest / f.name)
    for folder in OUTPUT_FOLDERS:  # the deck writes into them; LIGGGHTS does not make folders
        if (run_dir / folder).is_dir():
            (dest / folder).mkdir()
    return dest
