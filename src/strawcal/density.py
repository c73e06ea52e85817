"""Bulk-matched particle density: the simulated fill weighs what the real straw weighs.

Table 4 gives the straw 45.82 kg/m3, but that is the *bulk* density of the chopped straw
(section 2.2.3, Table 3): the mass of a freely poured, struck container over its volume.
Loosely packed straws fill roughly 40 % of the space, so particles of 45.82 kg/m3 make a
bulk about 2.4 times lighter than the straw that was measured, and cohesion then weighs
2.4 times more against gravity than it should.

``resolve_density`` finds, per fidelity and particle model, the particle density at which
fill-only runs (the "pack" phase of the deck, at the default contact parameters) weigh the
measured bulk density within ``campaign.density_tolerance_percent``. The fixed point
rho <- rho * target / bulk converges in a few steps because the solid fraction hardly
depends on the density. The answer is cached by a hash of everything it depends on and is
reused by every later call.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import math
import os
import shutil
import statistics
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from .config import Config
from .deck import template_text
from .errors import SimulationError
from .runner import tail
from .store import atomic_write_json

CALIBRATION_SEEDS = (1, 2)      # fills per step: the bulk density scatters by ~1-2 % per seed
TYPICAL_SOLID_FRACTION = 0.4    # first guess: loose straw fills about 40 % of the space
MAX_STEPS = 6
RECORD_NAME = "density.json"
# fidelity fields that act only after the strike-off (or only on measurement): a change to
# them leaves the fill, and so the matched density, as it was
AFTER_FILL = ("rest_min_s", "rest_max_s", "rest_checkpoints_s", "resettle_s", "n_sectors", "n_views", "timeout_s", "name")


@dataclass(frozen=True)
class DensityMatch:
    """The outcome of a bulk-density match (or of the configured density in particle mode)."""

    mode: str
    fidelity: str
    particle_density_kg_m3: float
    bulk_density_kg_m3: float | None   # mean of the last step's fills (None: not measured)
    target_bulk_density_kg_m3: float | None
    tolerance_percent: float | None
    steps: tuple[dict, ...] = ()
    key: str = ""

    def to_json(self) -> dict:
        return {**asdict(self), "steps": list(self.steps)}


def _key(config: Config, fidelity: str, version: str) -> str:
    straw = {k: v for k, v in asdict(config.straw).items() if k != "density_kg_m3"}
    fid = {k: v for k, v in config.fidelity(fidelity).physics().items() if k not in AFTER_FILL}
    payload = {"straw": straw, "fidelity": fid,
               "apparatus": asdict(config.apparatus), "contact": asdict(config.contact),
               "particles": config.particles.physics(), "defaults": config.space.defaults(),
               "steel": asdict(config.steel), "seeds": CALIBRATION_SEEDS,
               "tolerance": config.campaign.density_tolerance_percent,
               "template": hashlib.sha256(template_text().encode()).hexdigest(), "liggghts": version}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def with_density(config: Config, fidelity: str, rho: float) -> Config:
    """The config with its straw particle density set to ``rho``, resolved for ``fidelity``."""
    return dataclasses.replace(config, straw=dataclasses.replace(config.straw, density_kg_m3=rho),
                               density_matched_for=fidelity)


def resolve_density(config: Config, fidelity: str, cache_dir: str | Path,
                    executable: str | None = None, jobs: int = 2,
                    log: Callable[[str], None] | None = None) -> tuple[Config, DensityMatch]:
    """Return ``config`` with the particle density its mode asks for, and how it was found.

    In "particle" mode nothing runs. In "bulk-matched" mode the match is read from
    ``cache_dir`` or found by fill-only LIGGGHTS runs there (raises SimulationError when a
    fill fails or the match does not converge).
    """
    from .runner import liggghts_version

    straw = config.straw
    if straw.density_mode == "particle":
        match = DensityMatch("particle", fidelity, straw.density_kg_m3, None, None, None)
        return dataclasses.replace(config, density_matched_for=fidelity), match
    version = liggghts_version(executable)
    key = _key(config, fidelity, version)
    home = Path(cache_dir) / key
    home.mkdir(parents=True, exist_ok=True)
    # one match at a time per key: a second process (two `strawcal simulate` started together)
    # waits, then reads the first one's record instead of deleting its fills
    with open(home / ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            return _match(config, fidelity, home, version, key, executable, jobs, log)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _read_record(record: Path) -> DensityMatch | None:
    try:
        data = json.loads(record.read_text())
        return DensityMatch(**{**data, "steps": tuple(data["steps"])})
    except (OSError, ValueError, TypeError, KeyError):
        return None  # missing, torn or foreign: match again


def _match(config: Config, fidelity: str, home: Path, version: str, key: str,
           executable: str | None, jobs: int,
           log: Callable[[str], None] | None) -> tuple[Config, DensityMatch]:
    from .simulate import execute_run, prepare_run

    straw = config.straw
    record = home / RECORD_NAME
    known = _read_record(record)
    say = log or (lambda _msg: None)
    if known is not None:
        blown = _blown_fill(home, len(known.steps))
        if blown is None:
            return with_density(config, fidelity, known.particle_density_kg_m3), known
        say(f"the cached density match in {home} rests on a fill that blew up ({blown}); matching again")
        record.unlink()
    target = straw.bulk_density_kg_m3
    tol = config.campaign.density_tolerance_percent
    rho = target / TYPICAL_SOLID_FRACTION
    steps: list[dict] = []
    say(f"matching the particle density to the measured bulk density {target:g} kg/m3 at fidelity "
        f"{fidelity} (fill-only runs of {len(CALIBRATION_SEEDS)} seeds; cached in {home})")

    def fill(step: int, seed: int, cfg: Config) -> dict:
        spec, run_id, _ = prepare_run(cfg, {}, seed, fidelity, executable, phase="pack")
        out = home / f"step{step}_seed{seed}"
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        res = execute_run(cfg, spec, run_id, version, out, executable, render_views=False)
        (out / "packing.restart").unlink(missing_ok=True)  # only the weighing is wanted here
        if res.status != "ok" or res.bulk_density_kg_m3 is None:
            raise SimulationError(f"a fill-only run for the density match failed ({res.reason}); "
                                  f"see {res.log_path}", log_path=res.log_path,
                                  log_tail=tail(Path(res.log_path), 8) if res.log_path else "")
        return res.to_json()

    for step in range(1, MAX_STEPS + 1):
        cfg = with_density(config, fidelity, rho)
        with ThreadPoolExecutor(max(1, min(jobs, len(CALIBRATION_SEEDS)))) as pool:
            runs = list(pool.map(lambda s, c=cfg, k=step: fill(k, s, c), CALIBRATION_SEEDS))
        bulks = [r["bulk_density_kg_m3"] for r in runs]
        bulk = statistics.mean(bulks)
        off = 100.0 * (bulk - target) / target
        steps.append({"particle_density_kg_m3": rho, "bulk_density_kg_m3": bulk,
                      "bulk_per_seed_kg_m3": bulks, "off_percent": off,
                      "solid_fraction": [r["bulk"]["solid_fraction"] for r in runs],
                      "wall_time_s": [r["wall_time_s"] for r in runs]})
        say(f"  step {step}: particles {rho:.2f} kg/m3 -> fill {bulk:.2f} kg/m3 ({off:+.1f} %)")
        if abs(off) <= tol:
            match = DensityMatch("bulk-matched", fidelity, rho, bulk, target, tol, tuple(steps), key)
            atomic_write_json(record, match.to_json())
            return with_density(config, fidelity, rho), match
        if not math.isfinite(bulk) or bulk <= 0:
            break
        rho *= target / bulk
    raise SimulationError(
        f"the particle density did not match the bulk density {target:g} kg/m3 within {tol:g} % in "
        f"{len(steps)} steps at fidelity {fidelity} (last: {steps[-1]['bulk_density_kg_m3']:.2f} kg/m3); "
        f"the fills are in {home}. Raise campaign.density_tolerance_percent or use "
        "material.straw.density_mode = 'particle'.")


def _blown_fill(home: Path, n_steps: int) -> str | None:
    """Where a cached match's fill-only runs show a blow-up by this version's rules (matches
    cached before strawcal counted lost spheres averaged such fills in), or None."""
    from .runner import LOG_NAME, stored_instability

    for step in range(1, n_steps + 1):
        for seed in CALIBRATION_SEEDS:
            folder = home / f"step{step}_seed{seed}"
            if (why := stored_instability(folder / LOG_NAME)) is not None:
                return f"{folder.name}: {why}"
    return None


def default_cache_dir() -> Path:
    """Where ``strawcal simulate`` keeps density matches: $XDG_CACHE_HOME/strawcal/density."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "strawcal" / "density"
