"""Typed, validated configuration.

A configuration is TOML. Every section maps onto a frozen dataclass whose fields carry
their type and bounds; anything else is rejected with a message that names the key, the
value, the rule and the fix (with a "did you mean" for misspelt keys). Strings are only
ever enumerated keywords, so no text from a config file can reach a LIGGGHTS deck as a
command.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .space import Factor, ParameterSpace

DEFAULT_CONFIG_NAME = "wheat_straw.toml"
# the height band of a flank's line fit, as fractions of the pile height (photos and silhouettes)
DEFAULT_FLANK_BAND = (0.2, 0.8)


def _num(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
         lo_open: bool = False, unit: str = "") -> dict[str, Any]:
    return {"kind": "int" if integer else "float", "lo": lo, "hi": hi, "lo_open": lo_open,
            "unit": unit}


def _choice(*options: str) -> dict[str, Any]:
    return {"kind": "choice", "options": options}


def _bool() -> dict[str, Any]:
    return {"kind": "bool"}


def _walltime() -> dict[str, Any]:
    return {"kind": "walltime"}


def _times(hi: float, max_items: int) -> dict[str, Any]:
    # a strictly ascending list of positive times in seconds
    return {"kind": "times", "hi": hi, "max_items": max_items}


def _name() -> dict[str, Any]:
    # Campaign and class names end up in paths, never in decks; still keep them tame.
    return {"kind": "name"}


@dataclass(frozen=True)
class Material:
    """Bulk elastic properties of one body (SI units)."""

    density_kg_m3: float = field(metadata=_num(0, 1e5, lo_open=True, unit="kg/m3"))
    poisson_ratio: float = field(metadata=_num(0.0, 0.5, unit=""))
    shear_modulus_pa: float = field(metadata=_num(0, 1e13, lo_open=True, unit="Pa"))
    # "particle": density_kg_m3 is the particles' own density (the paper's choice, which puts
    # the measured bulk density there). "bulk-matched": the particle density is found per
    # fidelity so that the simulated fill weighs bulk_density_kg_m3 (strawcal.density).
    density_mode: str = field(default="particle", metadata=_choice("particle", "bulk-matched"))
    bulk_density_kg_m3: float = field(default=0.0, metadata=_num(0, 1e5, unit="kg/m3"))

    @property
    def youngs_modulus_pa(self) -> float:
        """E = 2 G (1 + nu) for an isotropic solid."""
        return 2.0 * self.shear_modulus_pa * (1.0 + self.poisson_ratio)


@dataclass(frozen=True)
class Apparatus:
    """The cylinder-lifting repose test (paper section 2.2.6)."""

    cylinder_inner_diameter_mm: float = field(metadata=_num(5, 2000, unit="mm"))
    cylinder_height_mm: float = field(metadata=_num(5, 5000, unit="mm"))
    lift_speed_m_s: float = field(metadata=_num(0, 20, lo_open=True, unit="m/s"))


@dataclass(frozen=True)
class Contact:
    """Choices of the LIGGGHTS contact model (enumerated keywords only)."""

    rolling_friction_model: str = field(default="epsd2", metadata=_choice("epsd2", "cdt"))
    rolling_friction_convention: str = field(default="edem", metadata=_choice("edem", "liggghts"))
    cohesion_conversion: str = field(default="pulloff", metadata=_choice("pulloff"))
    # on: friction and rolling limits ignore the sjkr force, as EDEM's JKR (net normal force)
    tangential_reduce: bool = field(default=True, metadata=_bool())


@dataclass(frozen=True)
class SizeClass:
    """One sieve class of Table 1."""

    name: str = field(metadata=_name())
    mean_length_mm: float = field(metadata=_num(0, 1000, lo_open=True, unit="mm"))
    mass_percent: float = field(metadata=_num(0, 100, lo_open=True, unit="%"))
    hollow_fraction: float = field(default=0.0, metadata=_num(0, 1, unit=""))


@dataclass(frozen=True)
class Particles:
    """Particle model: multisphere straw chains, or plain spheres (faster, rounder)."""

    model: str = field(default="straw", metadata=_choice("straw", "spheres"))
    sphere_radius_mm: float = field(default=2.0, metadata=_num(0.1, 50, unit="mm"))
    # "ribbon": a flattened straw is two chains side by side (width = chain pitch + a sphere
    # diameter, about pi/2 of the tube's), a hollow one a single chain; "chain": both one chain
    flattened_shape: str = field(default="ribbon", metadata=_choice("ribbon", "chain"))
    # a straw's centre line bent into a circular arc turning by this angle from end to end
    # (length kept; ribbons bend across their width); 0: straight chains
    curvature_deg: float = field(default=0.0, metadata=_num(0, 180, unit="deg"))
    classes: tuple[SizeClass, ...] = ()

    def physics(self) -> dict[str, Any]:
        """The fields that shape a run (what its id hashes). A straight straw leaves the
        curvature out, as before the option existed, so that its runs keep their ids."""
        return {k: v for k, v in dataclasses.asdict(self).items()
                if not (k == "curvature_deg" and v == 0)}


@dataclass(frozen=True)
class Campaign:
    """Campaign-wide settings shared by the stages."""

    name: str = field(default="wheat_straw", metadata=_name())
    target_angle_deg: float = field(default=42.3, metadata=_num(1, 89, unit="deg"))
    # the target's own uncertainty: the sd over target_n repetitions of the physical test
    # (`strawcal measure` of several photos gives both); 0 and 0: the target is taken as exact
    target_sd_deg: float = field(default=0.0, metadata=_num(0, 30, unit="deg"))
    target_n: int = field(default=0, metadata=_num(0, 10000, integer=True))
    # a verification is "verified" when the 90 % CI of (mean - target) lies within this % of
    # the target (two one-sided tests at 5 %; strawcal.verdict)
    tolerance_percent: float = field(default=1.0, metadata=_num(0, 50, lo_open=True, unit="%"))
    seed: int = field(default=1, metadata=_num(0, 2**31 - 1, integer=True))
    significance_level: float = field(default=0.1, metadata=_num(0, 1, lo_open=True))
    ccd_center_points: int = field(default=9, metadata=_num(1, 50, integer=True))
    steepest_steps: int = field(default=6, metadata=_num(2, 30, integer=True))
    # steepest ascent and the CCD (and BO in a campaign with a PB stage) follow at most this
    # many of PB's significant factors, the largest effects (the paper's 3: a CCD in k factors
    # takes 2^k + 2k + centre runs)
    max_surface_factors: int = field(default=3, metadata=_num(2, 6, integer=True))
    verification_seeds: int = field(default=3, metadata=_num(1, 50, integer=True))
    # replicated designs (--replicates N|auto): each design point runs N seeds in N blocks;
    # "auto" runs pilot_seeds centre runs and picks the smallest N (up to max_replicates)
    # that detects smallest_effect_deg with power 0.8 at the stage's significance level
    replicates: int = field(default=1, metadata=_num(1, 100, integer=True))
    smallest_effect_deg: float = field(default=2.0, metadata=_num(0, 45, lo_open=True, unit="deg"))
    pilot_seeds: int = field(default=4, metadata=_num(2, 100, integer=True))
    max_replicates: int = field(default=8, metadata=_num(1, 100, integer=True))
    # centre points added to the Plackett-Burman design (per block): noise and curvature
    pb_center_points: int = field(default=0, metadata=_num(0, 50, integer=True))
    # which measured angle is a run's response: "image" (silhouettes measured like photos)
    # or "profile" (radial surface profiles from positions; less seed scatter, lower values)
    angle_method: str = field(default="image", metadata=_choice("image", "profile"))
    # the height band of the silhouettes' flank fit, as fractions of the pile height: fit the
    # lab's photos with the same band (`strawcal measure --config` takes it from here)
    flank_band_low: float = field(default=DEFAULT_FLANK_BAND[0], metadata=_num(0, 1))
    flank_band_high: float = field(default=DEFAULT_FLANK_BAND[1], metadata=_num(0, 1, lo_open=True))
    # Bayesian optimisation: factors to calibrate when no PB screening is at hand
    bo_factors: str = field(default="C,E,G", metadata={"kind": "codes"})
    bo_budget: int = field(default=40, metadata=_num(5, 10000, integer=True))
    bo_tolerance_percent: float = field(default=1.0, metadata=_num(0, 50, lo_open=True, unit="%"))
    # most fresh seeds in one verification set; a set of n resolves about 1.5 sd / sqrt(n)
    bo_max_verify: int = field(default=8, metadata=_num(1, 1000, integer=True))
    # fill and settle each (seed, fidelity, particle model, density) once and start every
    # design point with that seed from it (common random numbers; strawcal.packing)
    shared_packings: bool = field(default=True, metadata=_bool())
    # bulk-matched density: the simulated fill's bulk density within this % of the measured
    density_tolerance_percent: float = field(default=3.0, metadata=_num(0, 50, lo_open=True, unit="%"))


@dataclass(frozen=True)
class Slurm:
    """Slurm workers through dask-jobqueue (``--executor slurm``). Every value is checked:
    the job script is a shell script."""

    queue: str = field(default="", metadata={"kind": "optional_name"})
    account: str = field(default="", metadata={"kind": "optional_name"})
    interface: str = field(default="", metadata={"kind": "optional_name"})
    jobs: int = field(default=4, metadata=_num(1, 10000, integer=True))
    cores_per_job: int = field(default=1, metadata=_num(1, 256, integer=True))
    memory_gb: float = field(default=4.0, metadata=_num(0.1, 4096, unit="GB"))
    walltime: str = field(default="04:00:00", metadata=_walltime())


@dataclass(frozen=True)
class Fidelity:
    """How much of the apparatus and how much simulated time one run costs.

    ``standard`` is the paper's apparatus at full size; ``quick`` and ``tiny`` shrink the
    cylinder and the straws by the same kind of factor so that a run takes seconds.
    """

    name: str = field(metadata=_name())
    cylinder_scale: float = field(metadata=_num(0.05, 1.0, unit=""))
    length_scale: float = field(metadata=_num(0.05, 1.0, unit=""))
    sphere_spacing_ratio: float = field(metadata=_num(0.3, 1.0, unit="x diameter"))
    fill_volume_fraction: float = field(metadata=_num(0.01, 0.3, unit=""))
    timestep_rayleigh_fraction: float = field(metadata=_num(0.01, 0.4, unit=""))
    settle_max_s: float = field(metadata=_num(0.01, 20, unit="s"))
    rest_min_s: float = field(metadata=_num(0.0, 20, unit="s"))
    rest_max_s: float = field(metadata=_num(0.01, 60, unit="s"))
    rest_vrms_m_s: float = field(metadata=_num(0, 1, lo_open=True, unit="m/s"))
    check_interval_s: float = field(metadata=_num(0.001, 1, unit="s"))
    n_sectors: int = field(metadata=_num(4, 64, integer=True))
    n_views: int = field(metadata=_num(1, 16, integer=True))
    timeout_s: float = field(metadata=_num(1, 7 * 24 * 3600, unit="s"))
    # Cohesive similarity: the stability of a cohesive heap scales with c / (rho g H), so a
    # cylinder shrunk by s keeps full-size behaviour when the cohesion is scaled by s too.
    # A negative value means "use cylinder_scale"; 1.0 switches the scaling off.
    cohesion_scale: float = field(default=-1.0, metadata=_num(-1.0, 1.0, unit=""))
    # Height of the insertion region over the cylinder height. Straws packed loosely at
    # fill_volume_fraction settle to about 40 % of the region's height; with a region 3 times
    # the cylinder's the fill reaches 95 % of it at quick and overfills it at standard, where
    # the strike-off trims it to the brim as in the paper (measured; standard's default).
    fill_height_ratio: float = field(default=1.0, metadata=_num(1.0, 5.0, unit="x cylinder height"))
    # a run that starts from a shared packing first re-settles it this long under its own
    # contact parameters (the packing was settled under the defaults)
    resettle_s: float = field(default=0.05, metadata=_num(0.0, 5.0, unit="s"))
    # What a run leaves to look at (strawcal.media); none of it changes a run's id. vtk:
    # ParaView files through LIGGGHTS' own dumps: "states" = the filled and the final pile
    # with the cylinder, "series" = also a frame every frame_interval_s through lift and rest,
    # all in one post/repose.pvd. movie: a collapse movie (collapse.webp, collapse.mp4) from
    # side views of frames every frame_interval_s (the frames are removed once it is made).
    # Measured at quick (benchmarks/media_cost.py): states +0.45 MB a run, series +5 MB,
    # the movie +0.2 MB and 0.25 s; no LIGGGHTS wall time beyond the seed-to-seed spread.
    vtk: str = field(default="states", metadata=_choice("off", "states", "series"))
    movie: bool = field(default=True, metadata=_bool())
    frame_interval_s: float = field(default=0.02, metadata=_num(0.001, 1.0, unit="s"))
    # Rest checkpoints, in seconds after the lift: once the rest criterion has stopped the
    # run (final.dump, the run's angle), LIGGGHTS goes on to each of these times and dumps
    # the pile again (rest_1.dump, ...), measured the same way into result.json's
    # rest_checkpoints. One run so shows how far the angle still moves with more rest
    # (benchmarks/noise_study.py). A checkpoint the criterion has already passed is taken
    # where it stopped. Empty (the default): the run ends at its criterion.
    rest_checkpoints_s: tuple[float, ...] = field(default=(), metadata=_times(60.0, 8))
    # The rescue of a blown-up run: a run that blows up (spheres thrown out of the domain, a
    # NaN; strawcal.runner) is run once more in its folder at this smaller fraction of the
    # Rayleigh time, the blown-up attempt kept beside it in blown_up/ (strawcal.simulate). A
    # blow-up is numerical, not physical: a heap that is left out for it leaves the mean short
    # of the heaps that blow up more often. 0 (the default): no second attempt, the run stays
    # unstable. At friction 1.0 on Table 5's corner 14 of 95 standard runs blew up at 0.15, and
    # 9 of the 10 rerun at 0.1 kept their spheres (docs/standard_probes.md).
    rescue_timestep_rayleigh_fraction: float = field(default=0.0, metadata=_num(0.0, 0.4, unit=""))
    # The fill's own step: a run fills and settles its column at this fraction of the Rayleigh
    # time, then steps on at timestep_rayleigh_fraction through the strike-off, the lift and
    # the collapse, where the friction corner's blow-ups were measured. At standard the fill
    # takes about half a run's steps and its loop time (benchmarks/fill_share.py; README).
    # 0 (the default): the run's step throughout. The fill-only runs of the density match and
    # the shared packings fill the same way, so that what they weigh is what a run fills. A
    # run whose fill blows up at this step is run once more at timestep_rayleigh_fraction
    # throughout, the blown-up attempt kept in blown_up_fill/ (strawcal.simulate.execute_run).
    # At standard on the friction corner a fill at 0.25 under a lift at 0.1 blew up 11 of 30
    # fills and, with those rerun, cut the wall a heap by 22 %; at 0.2, 6 of 30 blew up, the
    # others took 0.758 of the steps, about 0.82 of a run with the reruns paid
    # (docs/standard_probes.md, "The timestep").
    fill_timestep_rayleigh_fraction: float = field(default=0.0, metadata=_num(0.0, 0.4, unit=""))

    # the fields that say what a run leaves to look at, not what it simulates
    OUTPUT_FIELDS = ("vtk", "movie", "frame_interval_s")

    def physics(self) -> dict[str, Any]:
        """The fields that shape a run's result (what its id hashes). No rest checkpoints and
        no rescue are left out, as before the options existed, so that a run without them keeps
        its id."""
        return {k: v for k, v in dataclasses.asdict(self).items()
                if k not in self.OUTPUT_FIELDS
                and not (k in ("rest_checkpoints_s", "rescue_timestep_rayleigh_fraction",
                               "fill_timestep_rayleigh_fraction") and not v)}

    @property
    def effective_cohesion_scale(self) -> float:
        return self.cylinder_scale if self.cohesion_scale < 0 else self.cohesion_scale


# Built-in fidelity profiles; a config's [fidelity.NAME] table overrides fields of these
# or defines new profiles. Costs and scatter are measured by benchmarks/fidelity_cost.py.
BUILTIN_FIDELITIES: dict[str, dict[str, Any]] = {
    "tiny": dict(cylinder_scale=0.5, length_scale=0.4, sphere_spacing_ratio=0.6,
                 fill_volume_fraction=0.15, timestep_rayleigh_fraction=0.2,
                 settle_max_s=0.15, rest_min_s=0.1, rest_max_s=0.3, rest_vrms_m_s=0.01,
                 check_interval_s=0.01, n_sectors=8, n_views=4, timeout_s=300),
    "quick": dict(cylinder_scale=0.7, length_scale=0.6, sphere_spacing_ratio=0.6,
                  fill_volume_fraction=0.15, timestep_rayleigh_fraction=0.2,
                  settle_max_s=0.25, rest_min_s=0.15, rest_max_s=0.6, rest_vrms_m_s=0.01,
                  check_interval_s=0.01, n_sectors=12, n_views=6, timeout_s=900),
    # standard is the paper's test: the cylinder filled to the brim, then struck off
    # at 0.15 of the Rayleigh time: 0.3 and 0.25 blew up at the low restitutions (README)
    "standard": dict(cylinder_scale=1.0, length_scale=1.0, sphere_spacing_ratio=0.525,
                     fill_volume_fraction=0.15, fill_height_ratio=3.0, timestep_rayleigh_fraction=0.15,
                     settle_max_s=1.2, rest_min_s=0.3, rest_max_s=2.5, rest_vrms_m_s=0.005,
                     check_interval_s=0.02, n_sectors=16, n_views=8, timeout_s=7200),
}


@dataclass(frozen=True)
class Config:
    """A whole, validated strawcal configuration."""

    campaign: Campaign
    straw: Material
    steel: Material
    apparatus: Apparatus
    contact: Contact
    particles: Particles
    space: ParameterSpace
    fidelities: dict[str, Fidelity]
    slurm: Slurm = Slurm()
    measured: frozenset[str] = frozenset()   # codes whose default is a measured value
    source: str = "<default>"
    # set by strawcal.density.resolve_density: the fidelity whose matched particle density
    # straw.density_kg_m3 now holds ("" while a bulk-matched density is unresolved)
    density_matched_for: str = ""
    # the resolved TOML document (base and changes merged, overrides applied)
    document: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def flank_band(self) -> tuple[float, float]:
        """The height band of the flank fit, (low, high) fractions of the pile height."""
        return self.campaign.flank_band_low, self.campaign.flank_band_high

    def target(self):
        """The target angle with its own uncertainty (``strawcal.verdict.Target``)."""
        from .verdict import Target
        return Target(self.campaign.target_angle_deg, self.campaign.target_sd_deg, self.campaign.target_n)

    def fidelity(self, name: str) -> Fidelity:
        """Return the named fidelity profile or raise ConfigError listing the known ones."""
        try:
            return self.fidelities[name]
        except KeyError:
            raise ConfigError(
                f"unknown fidelity {name!r}; known profiles: {', '.join(sorted(self.fidelities))}"
                f"{_did_you_mean(name, self.fidelities)}. Define [fidelity.{name}] in the config "
                "or pick a known one."
            ) from None


# --------------------------------------------------------------------------- validation

def _did_you_mean(key: str, options) -> str:
    close = difflib.get_close_matches(key, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_value(where: str, value: Any, spec: dict[str, Any]) -> Any:
    kind = spec["kind"]
    if kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(
                f"{where} = {value!r} is not a number; it must be a plain "
                f"{'integer' if kind == 'int' else 'number'} (no quotes, no text). Fix the value in the config."
            )
        if kind == "int" and not float(value).is_integer():
            raise ConfigError(f"{where} = {value!r} must be a whole number.")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where} = {value!r} must be a finite number.")
        lo, hi, unit = spec["lo"], spec["hi"], spec["unit"]
        unit_txt = f" {unit}" if unit else ""
        if lo is not None and (value <= lo if spec["lo_open"] else value < lo):
            rel = ">" if spec["lo_open"] else ">="
            raise ConfigError(f"{where} = {value!r} is out of range: it must be {rel} {lo}{unit_txt}"
                              f" and <= {hi}{unit_txt}. Use a value inside that range.")
        if hi is not None and value > hi:
            raise ConfigError(f"{where} = {value!r} is out of range: it must be <= {hi}{unit_txt}."
                              " Use a value inside that range.")
        return int(value) if kind == "int" else float(value)
    if kind == "choice":
        if not isinstance(value, str) or value not in spec["options"]:
            raise ConfigError(f"{where} = {value!r} is not allowed; choose one of "
                              f"{', '.join(map(repr, spec['options']))}.")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r} must be true or false.")
        return value
    if kind == "walltime":
        import re
        m = re.fullmatch(r"(?:(\d+)-)?(\d{1,3}):([0-5]\d):([0-5]\d)", value) if isinstance(value, str) else None
        if m is None or not any(int(g or 0) for g in m.groups()):
            raise ConfigError(f"{where} = {value!r} must be a Slurm time limit like '02:00:00' or "
                              "'1-00:00:00' (days-hours:minutes:seconds, minutes and seconds below 60, "
                              "not all zero).")
        return value
    if kind == "codes":
        items = value.split(",") if isinstance(value, str) else None
        if not items or any(c.strip() not in "ABCDEFG" or len(c.strip()) != 1 for c in items):
            raise ConfigError(f"{where} = {value!r} must name factors by code, e.g. 'C,E,G'.")
        codes = [c.strip() for c in items]
        if len(set(codes)) < len(codes):
            raise ConfigError(f"{where} = {value!r} names a factor twice; name each once, e.g. 'C,E,G'.")
        return ",".join(codes)
    if kind == "times":
        items = value if isinstance(value, list | tuple) else None
        if (items is None or len(items) > spec["max_items"]
                or any(isinstance(t, bool) or not isinstance(t, int | float) or not 0 < t <= spec["hi"]
                       for t in items)
                or any(b <= a for a, b in zip(items, items[1:], strict=False))):
            raise ConfigError(f"{where} = {value!r} must be a list of at most {spec['max_items']} "
                              f"times in seconds, each > 0 and <= {spec['hi']:g}, in ascending order, "
                              "e.g. [2.0, 8.9].")
        return tuple(float(t) for t in items)
    if kind == "optional_name":
        return "" if value == "" else _check_value(where, value, _name())
    if kind == "name":
        if (not isinstance(value, str) or not value or len(value) > 64
                or not all(c.isalnum() or c in "-_." for c in value) or value.startswith(".")):
            raise ConfigError(f"{where} = {value!r} is not a valid name: use 1-64 letters, digits,"
                              " '-', '_' or '.', not starting with '.'.")
        return value
    raise AssertionError(kind)  # pragma: no cover - schema bug


def _build(cls, table: Any, where: str, **extra):
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table of keys, got {table!r}.")
    specs = {f.name: f for f in dataclasses.fields(cls) if f.metadata}
    for key in table:
        if key not in specs:
            raise ConfigError(f"unknown key {where}.{key}{_did_you_mean(key, specs)}; known keys: "
                              f"{', '.join(specs)}. Remove or rename it.")
    values = dict(extra)
    for name, f in specs.items():
        if name in table:
            values[name] = _check_value(f"{where}.{name}", table[name], f.metadata)
        elif f.default is dataclasses.MISSING and name not in values:
            raise ConfigError(f"missing key {where}.{name}: add it to the config.")
    return cls(**values)


TOP_LEVEL = ("campaign", "material", "apparatus", "contact", "particles", "parameters", "fidelity",
             "slurm")


def _parse_space(table: Any) -> tuple[ParameterSpace, frozenset[str]]:
    if not isinstance(table, dict) or not table:
        raise ConfigError("[parameters] must define the contact parameters as [parameters.NAME] tables.")
    factors = []
    measured: set[str] = set()
    for name, spec in table.items():
        if name not in ParameterSpace.KNOWN:
            raise ConfigError(f"unknown parameter {name!r}{_did_you_mean(name, ParameterSpace.KNOWN)};"
                              f" known: {', '.join(ParameterSpace.KNOWN)}.")
        if not isinstance(spec, dict):
            raise ConfigError(f"[parameters.{name}] must be a table with code, low, high, default.")
        allowed = {"code", "low", "high", "default", "unit", "measured"}
        for key in spec:
            if key not in allowed:
                raise ConfigError(f"unknown key parameters.{name}.{key}{_did_you_mean(key, allowed)};"
                                  f" known keys: {', '.join(sorted(allowed))}.")
        for key in ("code", "low", "high", "default"):
            if key not in spec:
                raise ConfigError(f"missing key parameters.{name}.{key}: add it to the config.")
        code = spec["code"]
        expected = ParameterSpace.KNOWN[name][0]
        if code != expected:
            raise ConfigError(f"parameters.{name}.code = {code!r}, but {name} is factor {expected!r} "
                              "(Table 5 of the paper). Use that code.")
        lo, hi, lo_excluded = ParameterSpace.admissible(name)
        vals = {k: _check_value(f"parameters.{name}.{k}", spec[k], _num(lo, hi, lo_open=lo_excluded))
                for k in ("low", "high", "default")}
        if vals["low"] < vals["high"] and not vals["low"] <= vals["default"] <= vals["high"]:
            raise ConfigError(f"parameters.{name}.default = {vals['default']:g} lies outside its design "
                              f"range [{vals['low']:g}, {vals['high']:g}]; the default must lie within "
                              "[low, high]. Move the default or widen the range.")
        if "measured" in spec:
            if _check_value(f"parameters.{name}.measured", spec["measured"], _bool()):
                measured.add(code)
        factors.append(Factor(code=code, name=name, unit=ParameterSpace.KNOWN[name][1],
                              low=vals["low"], high=vals["high"], default=vals["default"]))
    return ParameterSpace(tuple(factors)), frozenset(measured)


def parse_config(data: dict[str, Any], source: str = "<dict>") -> Config:
    """Validate a parsed TOML document and return a Config (raises ConfigError)."""
    for key in data:
        if key not in TOP_LEVEL:
            raise ConfigError(f"unknown section [{key}]{_did_you_mean(key, TOP_LEVEL)} in {source};"
                              f" known sections: {', '.join(TOP_LEVEL)}.")
    material = data.get("material", {})
    if not isinstance(material, dict):
        raise ConfigError("[material] must hold [material.straw] and [material.steel].")
    for key in material:
        if key not in ("straw", "steel"):
            raise ConfigError(f"unknown section [material.{key}]{_did_you_mean(key, ('straw', 'steel'))};"
                              " known: straw, steel.")
    for key in ("apparatus", "material"):
        if key not in data:
            raise ConfigError(f"missing section [{key}] in {source}.")
    for key in ("straw", "steel"):
        if key not in material:
            raise ConfigError(f"missing section [material.{key}] in {source}.")
    parts = dict(data.get("particles", {}))
    classes_raw = parts.pop("classes", [])
    if not isinstance(classes_raw, list):
        raise ConfigError("particles.classes must be an array of tables ([[particles.classes]]).")
    classes = tuple(_build(SizeClass, c, f"particles.classes[{i}]") for i, c in enumerate(classes_raw))
    particles = _build(Particles, parts, "particles", classes=classes)
    if particles.model == "straw" and not classes:
        raise ConfigError("particles.model = 'straw' needs at least one [[particles.classes]] entry.")
    if particles.model == "spheres" and particles.curvature_deg:
        raise ConfigError(f"particles.curvature_deg = {particles.curvature_deg:g} bends straw chains, but "
                          "particles.model = 'spheres' has none; set curvature_deg = 0 or model = 'straw'.")
    total = sum(c.mass_percent for c in classes)
    if classes and abs(total - 100.0) > 0.5:
        raise ConfigError(f"particles.classes mass_percent adds up to {total:.2f} %; it must add up to"
                          " 100 % (within 0.5). Fix the shares.")

    fid_raw = data.get("fidelity", {})
    if not isinstance(fid_raw, dict):
        raise ConfigError("[fidelity] must hold [fidelity.NAME] tables.")
    fidelities = {}
    for name in set(BUILTIN_FIDELITIES) | set(fid_raw):
        table = dict(BUILTIN_FIDELITIES.get(name, {}))
        override = fid_raw.get(name, {})
        if not isinstance(override, dict):
            raise ConfigError(f"[fidelity.{name}] must be a table.")
        table.update(override)
        fid = _build(Fidelity, table, f"fidelity.{name}", name=_check_value("fidelity name", name, _name()))
        if fid.rest_min_s > fid.rest_max_s:
            raise ConfigError(f"fidelity.{name}: rest_min_s = {fid.rest_min_s} must be <= rest_max_s = "
                              f"{fid.rest_max_s}.")
        rescue = fid.rescue_timestep_rayleigh_fraction
        if rescue and not 0.01 <= rescue < fid.timestep_rayleigh_fraction:
            raise ConfigError(f"fidelity.{name}: rescue_timestep_rayleigh_fraction = {rescue:g} must be 0 "
                              f"(no rescue) or from 0.01 up to below timestep_rayleigh_fraction = "
                              f"{fid.timestep_rayleigh_fraction:g}: the rescue reruns a blown-up run at a "
                              "smaller timestep. Lower it, or set 0.")
        fill = fid.fill_timestep_rayleigh_fraction
        if fill and not fid.timestep_rayleigh_fraction <= fill <= 0.4:
            raise ConfigError(f"fidelity.{name}: fill_timestep_rayleigh_fraction = {fill:g} must be 0 "
                              f"(the run's step throughout) or from timestep_rayleigh_fraction = "
                              f"{fid.timestep_rayleigh_fraction:g} up to 0.4: it lets the fill step "
                              "longer than the lift and the collapse. Raise it, or set 0.")
        fidelities[name] = fid

    space, measured = _parse_space(data.get("parameters"))
    straw = _build(Material, material["straw"], "material.straw")
    steel = _build(Material, material["steel"], "material.steel")
    if steel.density_mode != "particle":
        raise ConfigError(f"material.steel.density_mode = {steel.density_mode!r}: the steel is solid;"
                          " only 'particle' applies. Remove the key.")
    if straw.density_mode == "bulk-matched" and straw.bulk_density_kg_m3 <= 0:
        raise ConfigError("material.straw.density_mode = 'bulk-matched' needs the measured bulk density:"
                          " set material.straw.bulk_density_kg_m3 (kg/m3, > 0), or use"
                          " density_mode = 'particle'.")
    campaign = _build(Campaign, data.get("campaign", {}), "campaign")
    if campaign.flank_band_low >= campaign.flank_band_high:
        raise ConfigError(f"campaign.flank_band_low = {campaign.flank_band_low:g} must lie below "
                          f"campaign.flank_band_high = {campaign.flank_band_high:g} (fractions of the pile "
                          "height, for example 0.2 and 0.8). Swap or correct them.")
    if (campaign.target_n >= 2) != (campaign.target_sd_deg > 0) or campaign.target_n == 1:
        raise ConfigError(f"campaign.target_sd_deg = {campaign.target_sd_deg:g} and campaign.target_n = "
                          f"{campaign.target_n} go together: the sd over n >= 2 repetitions of the physical "
                          "test (`strawcal measure` of their photos prints both), or 0 and 0 for an exact target.")
    config = Config(
        campaign=campaign,
        straw=straw,
        steel=steel,
        apparatus=_build(Apparatus, data["apparatus"], "apparatus"),
        contact=_build(Contact, data.get("contact", {}), "contact"),
        particles=particles,
        space=space,
        measured=measured,
        fidelities=fidelities,
        slurm=_build(Slurm, data.get("slurm", {}), "slurm"),
        source=source,
    )
    if particles.model == "straw":
        from .particles import check_chain_lengths  # particles imports this module
        check_chain_lengths(config)
    return config


def default_config_text() -> str:
    """The TOML text of the embedded default (the paper's wheat straw)."""
    return resources.files("strawcal.configs").joinpath(DEFAULT_CONFIG_NAME).read_text()


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}. Fix the syntax.") from None


def merge_documents(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """``changes`` on top of ``base``: tables merge key by key, anything else replaces.

    >>> merge_documents({"a": {"x": 1, "y": 2}, "l": [1]}, {"a": {"y": 3}, "l": [2]})
    {'a': {'x': 1, 'y': 3}, 'l': [2]}
    """
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_documents(out[key], value)
        else:
            out[key] = value
    return out


def resolve_document(path: str | Path | None, _seen: tuple[Path, ...] = ()) -> tuple[dict[str, Any], str]:
    """The TOML document a config file stands for, and its source description.

    A config holds only what it changes: its top-level ``base`` names what it changes,
    ``"embedded"`` (the default: the embedded wheat straw), another config file (relative
    to this one; it may name its own base) or ``"none"`` (a complete config on its own).
    """
    if path is None:
        return _read_toml(default_config_text(), "<embedded>"), f"<embedded {DEFAULT_CONFIG_NAME}>"
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist; pass an existing TOML file"
                          " (or omit --config for the embedded wheat-straw default).")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ConfigError(f"config file {str(p)!r} cannot be read: {exc.strerror}.") from None
    data = _read_toml(text, str(p))
    base = data.pop("base", "embedded")
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(f"{p}: base = {base!r} must be \"embedded\", \"none\" or the path of "
                          "another config file.")
    if base == "none":
        return data, str(p)
    if base == "embedded":
        doc, src = resolve_document(None)
    else:
        bp = (p.parent / base).resolve()
        if bp in _seen or bp == p.resolve():
            raise ConfigError(f"{p}: base = {base!r} makes a cycle of configs "
                              f"({' -> '.join(str(s) for s in (*_seen, p.resolve(), bp))}); "
                              "end the chain with base = \"embedded\" or \"none\".")
        doc, src = resolve_document(bp, (*_seen, p.resolve()))
    return merge_documents(doc, data), f"{p} (on {src})"


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load a TOML config (the embedded wheat-straw default when ``path`` is None).

    A file holds only what it changes on top of its ``base`` (``resolve_document``).
    ``overrides`` maps dotted keys (``apparatus.lift_speed_m_s``) to values and is applied
    before validation, so an override obeys the same rules as the file.
    """
    data, source = resolve_document(path)
    for dotted, value in (overrides or {}).items():
        _apply_override(data, dotted, value)
    return dataclasses.replace(parse_config(data, source), document=data)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} as TOML")


def document_to_toml(doc: dict[str, Any], prefix: str = "") -> str:
    """A config document as TOML text (scalars, arrays, tables and arrays of tables: what a
    strawcal config holds). Written here because no TOML writer is among the dependencies;
    the round trip through ``tomllib`` is tested.

    >>> print(document_to_toml({"campaign": {"seed": 1}, "p": {"q": {"low": 0.5}}}), end="")
    [campaign]
    seed = 1
    <BLANKLINE>
    [p.q]
    low = 0.5
    """
    lines = []
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict)
               and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for k, v in doc.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            inner = {kk: vv for kk, vv in v.items() if not isinstance(vv, dict)}
            if inner or not v:
                lines.append(f"\n[{name}]")
                lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in inner.items()
                             if not (isinstance(vv, list) and vv and all(isinstance(x, dict) for x in vv)))
            for kk, vv in v.items():
                if isinstance(vv, list) and vv and all(isinstance(x, dict) for x in vv):
                    for item in vv:
                        lines.append(f"\n[[{name}.{kk}]]")
                        lines.extend(f"{a} = {_toml_value(b)}" for a, b in item.items())
            sub = {kk: vv for kk, vv in v.items() if isinstance(vv, dict)}
            if sub:
                lines.append("\n" + document_to_toml(sub, f"{name}.").rstrip("\n"))
        elif k not in scalars:
            for item in v:
                lines.append(f"\n[[{name}]]")
                lines.extend(f"{a} = {_toml_value(b)}" for a, b in item.items())
    return "\n".join(lines).lstrip("\n") + "\n"


def _apply_override(data: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        nxt = node.get(k)
        if nxt is None:
            nxt = node[k] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"cannot set {dotted!r}: {k!r} is not a table.")
        node = nxt
    node[keys[-1]] = value


def parse_value(text: str) -> Any:
    """Parse a --set value the way TOML would (numbers, true/false, quoted strings)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # left as a string; validation rejects it where a number is required


_FACTOR_KEYS = set(ParameterSpace.code_of_key())


def split_sets(values: tuple[str, ...] | list[str],
               option: str = "--set") -> tuple[dict[str, Any], dict[str, Any]]:
    """Split ``--set NAME=VALUE`` items (or another option's) into contact parameters (by name
    or code) and dotted config keys; anything else is an error with a suggestion."""
    params, overrides = {}, {}
    given: dict[str, str] = {}  # one value per parameter or key: a repeated one is refused
    for item in values:
        if "=" not in item:
            raise ConfigError(f"{option} {item!r} must look like NAME=VALUE, e.g. {option} G=0.03")
        key, raw = item.split("=", 1)
        key = key.strip()
        value = parse_value(raw.strip())
        factor = ParameterSpace.known_name(key)
        same = factor or key
        if same in given:
            raise ConfigError(f"{option} {item}: {same} is already set ({option} {given[same]}); "
                              "give each once")
        given[same] = item
        if factor:
            params[key] = value
        elif "." in key:
            overrides[key] = value
        else:
            raise ConfigError(f"{option} {key}: unknown parameter{_did_you_mean(key, sorted(_FACTOR_KEYS))}; use a "
                              "contact parameter (A-G or its name) or a dotted config key like "
                              "apparatus.lift_speed_m_s")
    return params, overrides
