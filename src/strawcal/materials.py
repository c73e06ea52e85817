"""An embedded SQLite database of materials and their calibrated parameter sets.

Each parameter set keeps its provenance (campaign, fidelity, angle method, target and
verified angle with its error, LIGGGHTS version, the gamma -> sjkr conversion, date). The
database is created on first use with the paper's wheat straw bench data as its first
entry. Every change is one transaction: on any error nothing is written.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sqlite3
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .cohesion import CONVERSION_TEXT
from .config import Config, default_config_text, load_config, parse_config
from .deck import contact_matrices
from .errors import InputError
from .verdict import set_label

ENV_DB = "STRAWCAL_DB"
SCHEMA = """
CREATE TABLE IF NOT EXISTS materials (
    name TEXT PRIMARY KEY,
    description TEXT NOT NULL,
    bench_json TEXT NOT NULL,
    properties_json TEXT NOT NULL,
    created TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS parameter_sets (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    material TEXT NOT NULL REFERENCES materials(name),
    parameters_json TEXT NOT NULL,
    provenance_json TEXT NOT NULL,
    created TEXT NOT NULL
);
"""

# The paper's bench data: Tables 2 and 3, section 2.2.4 (frictions), Table 4 (elastic).
PAPER_WHEAT_STRAW = {
    "moisture_percent": [12.42, 11.57, 11.85, 11.93, 12.73, 11.03, 10.83, 11.52, 10.83, 11.21],
    "bulk_density_kg_m3": [45.18, 45.72, 47.40, 44.77, 45.17, 46.32, 45.38, 46.55, 45.85, 11.21],
    "bulk_density_note": "sample 10 (11.21) is a copy error; the paper's 45.82 is the mean of 1-9",
    "static_friction": {"straw-straw": 0.52, "straw-steel": 0.47},
    "rolling_friction": {"straw-straw": 0.18, "straw-steel": 0.19},
    "source": "Hu et al., Appl. Sci. 2025, 15, 7668, section 2.2, Tables 2-4",
}


def default_db_path() -> Path:
    env = os.environ.get(ENV_DB)
    if env:
        return Path(env)
    return Path.home() / ".local" / "share" / "strawcal" / "materials.sqlite"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


def _properties(config: Config) -> dict[str, Any]:
    return {"straw": asdict(config.straw), "steel": asdict(config.steel),
            "sphere_radius_mm": config.particles.sphere_radius_mm, "contact": asdict(config.contact)}


VERIFYING_STAGES = {"verify": "strawcal verify (after ccd or pso-bp)",
                    "bo": "strawcal calibrate --method bo", "mfbo": "strawcal calibrate --method mfbo"}


def campaign_verification(d: Path, stage: str | None = None) -> dict[str, Any]:
    """The verification a campaign's ``stage`` (verify, bo or mfbo; default: the only one it
    has) ended with, in one shape: verdict, angles, interval, the calibrated parameters and
    their intervals, and the folders of its runs (for a calibration, the store's runs at
    those parameters and the verifying fidelity)."""
    from .stages.artifacts import BOSummary, MFBOSummary, RunStatus, VerifySummary

    kinds = {"verify": VerifySummary, "bo": BOSummary, "mfbo": MFBOSummary}
    have = [k for k, cls in kinds.items() if cls.exists(d / k)]
    if stage is not None and stage not in kinds:
        raise InputError(f"--stage {stage!r} must be one of {', '.join(kinds)}")
    if stage is None:
        if not have:
            raise InputError(f"{d} has no verification (verify/, bo/ or mfbo/ summary.json): finish the "
                             "campaign with `strawcal verify` or `strawcal calibrate` first")
        if len(have) > 1:
            raise InputError(f"{d} holds verifications of {', '.join(have)}; name the one to store with "
                             f"--stage ({', '.join(have)})")
        stage = have[0]
    elif stage not in have:
        raise InputError(f"{d} has no {stage}/summary.json: run {VERIFYING_STAGES[stage]} first")
    s = kinds[stage].read(d / stage)
    if stage == "verify":
        return {"stage": stage, "folder": d / stage, "verdict": s.verdict, "mean_angle_deg": s.mean_angle_deg,
                "sd_angle_deg": s.sd_angle_deg, "n_ok": s.n_ok, "ci95_deg": s.ci95_deg,
                "tolerance_deg": s.tolerance_deg, "relative_error_percent": s.relative_error_percent,
                "target_angle_deg": s.target_angle_deg, "parameters": s.parameters, "model": s.model,
                "parameter_intervals": s.parameter_intervals,
                "run_dirs": [r.run_dir for r in s.runs if r.status == RunStatus.OK and r.run_dir]}
    v = s.verification or {}
    if not v:
        raise InputError(f"{d / stage}: the calibration ran no verification; nothing to store")
    fidelity = s.fidelities[-1] if stage == "mfbo" else None
    return {"stage": stage, "folder": d / stage, "verdict": v["verdict"], "mean_angle_deg": v["mean_angle_deg"],
            "sd_angle_deg": v.get("sd_angle_deg"), "n_ok": v.get("n_ok", v.get("n")),
            "ci95_deg": v.get("ci95_deg"), "tolerance_deg": s.tolerance_deg,
            "relative_error_percent": v.get("relative_error_percent"), "target_angle_deg": s.target_angle_deg,
            "parameters": v["parameters"], "model": "co-kriging GP" if stage == "mfbo" else "GP",
            "parameter_intervals": s.parameter_intervals,
            "run_dirs": _runs_at(d / "runs", v["parameters"], fidelity)}


def _runs_at(store: Path, parameters: dict[str, float], fidelity: str | None) -> list[str]:
    """The runs in a campaign's store that gave a heap at ``parameters`` (and ``fidelity``)."""
    from .store import read_result

    found = []
    for run_dir in sorted(store.glob("*")) if store.is_dir() else []:
        r = read_result(run_dir)
        if (r and r.get("status") == "ok" and (fidelity is None or r.get("fidelity") == fidelity)
                and all(math.isclose(r.get("parameters", {}).get(k, math.nan), x, rel_tol=1e-9)
                        for k, x in parameters.items())):
            found.append(str(run_dir))
    return found


@dataclass(frozen=True)
class Calibration:
    """A campaign's calibrated parameter set as the database stores it."""

    material: str
    parameters: dict[str, float]
    provenance: dict[str, Any]
    config: Config
    campaign: str  # the campaign folder's name


def campaign_calibration(campaign_dir: str | Path, name: str | None = None,
                         config: Config | None = None, stage: str | None = None) -> Calibration:
    """What ``strawcal materials add`` stores of a campaign: the material name, the calibrated
    parameters and their provenance, read and checked before any database is opened (a refused
    campaign leaves no new database behind)."""
    d = Path(campaign_dir)
    v = campaign_verification(d, stage)
    if v["mean_angle_deg"] is None:
        raise InputError(f"{v['folder']}: no verification run gave an angle; nothing to store")
    if set_label(v["verdict"]) != "calibrated":
        ci = f", 95 % CI {v['ci95_deg'][0]:.2f}-{v['ci95_deg'][1]:.2f} deg" if v["ci95_deg"] else ""
        raise InputError(f"{v['folder']}: the verification {v['verdict']} this parameter set "
                         f"({v['mean_angle_deg']:.2f} deg over {v['n_ok']} seeds{ci}, target "
                         f"{v['target_angle_deg']:g} deg): a candidate that misses its target is not a "
                         "calibration, so it is not stored. Calibrate further (or widen the ranges) "
                         "and verify again.")
    result_file = Path(v["run_dirs"][0]) / "result.json" if v["run_dirs"] else None
    try:
        run = json.loads(result_file.read_text()) if result_file and result_file.is_file() else {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{result_file} cannot be read ({exc}); rerun the verification") from None
    params = run.get("parameters") or v["parameters"]
    config = config or load_config()
    material = name or config.campaign.name
    prov = {"campaign": str(d.resolve()), "stage": v["stage"], "fidelity": run.get("fidelity"),
            "angle_method": run.get("angle_method"), "target_angle_deg": v["target_angle_deg"],
            "verified_mean_deg": v["mean_angle_deg"], "verified_sd_deg": v["sd_angle_deg"],
            "relative_error_percent": v["relative_error_percent"], "n_seeds": v["n_ok"],
            "verdict": v["verdict"], "ci95_deg": v["ci95_deg"], "tolerance_deg": v["tolerance_deg"],
            "parameter_intervals": v["parameter_intervals"],
            "liggghts_version": run.get("liggghts_version"), "model": v["model"],
            "conversion": (run.get("cohesion") or {}).get("text", CONVERSION_TEXT),
            "cohesion_similarity_scale": (run.get("cohesion") or {}).get("similarity_scale"),
            # a calibrated set belongs to the particle density it was calibrated with
            "density_mode": run.get("density_mode"),
            "particle_density_kg_m3": run.get("particle_density_kg_m3"),
            "bulk_density_kg_m3": run.get("bulk_density_kg_m3"),
            # and to its particle model (shape, curvature, classes: result.json's inputs;
            # None for runs from before they were recorded)
            "particles": (run.get("inputs") or {}).get("particles"),
            "date": _now()}
    return Calibration(material, params, prov, config, d.name)


class MaterialDB:
    """A thin, transactional wrapper around the SQLite file."""

    def __init__(self, path: str | Path | None = None, timeout_s: float = 2.0, *, create: bool = True):
        """Open the database; ``create=False`` (reading commands) refuses a path that holds
        none. A named path's folder must exist: a mistyped folder is an error, not a new
        database (the default location's folder is made on first use)."""
        explicit = bool(path) or bool(os.environ.get(ENV_DB))
        self.path = Path(path) if path else default_db_path()
        if self.path.exists() and self.path.is_dir():
            raise InputError(f"material database {self.path} is a directory, not an SQLite file")
        if explicit and not self.path.parent.is_dir():
            raise InputError(f"material database {self.path}: its folder {self.path.parent} does not "
                             "exist; fix the path, or create the folder for a new database")
        if not create and explicit and not self.path.exists():
            raise InputError(f"no material database at {self.path}; fix --db (or ${ENV_DB}), or "
                             "store a set first with `strawcal materials add`")
        try:
            if self.path.exists() and self.path.stat().st_size > 0:
                with open(self.path, "rb") as fh:
                    if fh.read(16) != b"SQLite format 3\x00":
                        raise InputError(f"{self.path} is not an SQLite database; point --db (or "
                                         f"${ENV_DB}) at a strawcal material database or a new file")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.conn = sqlite3.connect(self.path, timeout=timeout_s, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            raise InputError(f"material database {self.path} cannot be opened: "
                             f"{getattr(exc, 'strerror', None) or exc}") from None
        try:
            self._write(lambda c: c.executescript("BEGIN IMMEDIATE;" + SCHEMA + "COMMIT;"), script=True)
            if not self.conn.execute("SELECT 1 FROM materials WHERE name = 'wheat_straw'").fetchone():
                self._seed()
        except sqlite3.DatabaseError as exc:
            self.conn.close()
            raise InputError(f"material database {self.path}: {exc}") from None

    def close(self) -> None:
        self.conn.close()

    def _write(self, fn, script: bool = False):
        try:
            if script:
                return fn(self.conn)
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                out = fn(self.conn)
                self.conn.execute("COMMIT")
                return out
            except BaseException:
                self.conn.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as exc:
            if "locked" in str(exc) or "busy" in str(exc):
                raise InputError(f"material database {self.path} is locked by another process; "
                                 "try again when it has finished (nothing was changed)") from None
            raise InputError(f"material database {self.path}: {exc} (nothing was changed)") from None

    def _seed(self) -> None:
        cfg = load_config()
        bench = dict(PAPER_WHEAT_STRAW)
        self._write(lambda c: c.execute(
            "INSERT INTO materials VALUES (?, ?, ?, ?, ?)",
            ("wheat_straw", "Wheat straw feed, cultivar D1508, Changji, Xinjiang (the paper's)",
             json.dumps(bench), json.dumps(_properties(cfg)), _now())))

    def names(self) -> list[str]:
        return [r[0] for r in self.conn.execute("SELECT name FROM materials ORDER BY name")]

    def list(self) -> list[dict[str, Any]]:
        rows = self.conn.execute(
            "SELECT m.name, m.description, COUNT(p.id) FROM materials m LEFT JOIN parameter_sets p "
            "ON p.material = m.name GROUP BY m.name ORDER BY m.name").fetchall()
        return [{"name": n, "description": d, "parameter_sets": k} for n, d, k in rows]

    def show(self, name: str) -> dict[str, Any]:
        row = self.conn.execute("SELECT name, description, bench_json, properties_json, created "
                                "FROM materials WHERE name = ?", (name,)).fetchone()
        if row is None:
            raise InputError(f"no material {name!r} in {self.path}; known: {', '.join(self.names())}")
        sets = [{"id": i, "parameters": json.loads(p), "provenance": json.loads(v), "created": c}
                for i, p, v, c in self.conn.execute(
                    "SELECT id, parameters_json, provenance_json, created FROM parameter_sets "
                    "WHERE material = ? ORDER BY id", (name,))]
        return {"name": row[0], "description": row[1], "bench": json.loads(row[2]),
                "properties": json.loads(row[3]), "created": row[4], "parameter_sets": sets}

    def add_from_campaign(self, campaign_dir: str | Path, name: str | None = None,
                          config: Config | None = None, stage: str | None = None) -> int:
        """Store a campaign's calibrated parameter set (creating the material if needed), from
        the verification of ``stage`` (verify, bo or mfbo; default: the one the campaign has)."""
        return self.add_calibration(campaign_calibration(campaign_dir, name, config, stage))

    def add_calibration(self, calibration: Calibration) -> int:
        """Store what :func:`campaign_calibration` read; returns the new set's id."""
        material, params, prov = calibration.material, calibration.parameters, calibration.provenance
        config, campaign = calibration.config, calibration.campaign

        def tx(c):
            if not c.execute("SELECT 1 FROM materials WHERE name = ?", (material,)).fetchone():
                c.execute("INSERT INTO materials VALUES (?, ?, ?, ?, ?)",
                          (material, f"calibrated by strawcal campaign {campaign}", json.dumps({}),
                           json.dumps(_properties(config)), _now()))
            cur = c.execute("INSERT INTO parameter_sets (material, parameters_json, provenance_json, "
                            "created) VALUES (?, ?, ?, ?)",
                            (material, json.dumps(params), json.dumps(prov), _now()))
            return int(cur.lastrowid)
        return self._write(tx)

    def export(self, name: str, fmt: str, set_id: int | None = None) -> str:
        m = self.show(name)
        if not m["parameter_sets"]:
            raise InputError(f"material {name!r} has no calibrated parameter set yet; add one with "
                             "`strawcal materials add --from-campaign DIR`")
        ps = m["parameter_sets"][-1] if set_id is None else next(
            (p for p in m["parameter_sets"] if p["id"] == set_id), None)
        if ps is None:
            raise InputError(f"material {name!r} has no parameter set {set_id}")
        if fmt == "json":
            return json.dumps({"material": name, "properties": m["properties"], **ps}, indent=2) + "\n"
        if fmt == "csv":
            lines = ["parameter,value"] + [f"{k},{v:.10g}" for k, v in sorted(ps["parameters"].items())]
            return "\n".join(lines) + "\n"
        if fmt == "liggghts":
            return liggghts_include(m["properties"], ps)
        raise InputError(f"unknown export format {fmt!r}; use liggghts, csv or json")


def liggghts_include(props: dict[str, Any], ps: dict[str, Any]) -> str:
    """``fix property/global`` lines (type 1 straw, type 2 steel) ready for another deck."""
    data = tomllib.loads(default_config_text())
    data["material"] = {"straw": props["straw"], "steel": props["steel"]}
    data["contact"] = props["contact"]
    data["particles"]["sphere_radius_mm"] = props["sphere_radius_mm"]
    cfg = parse_config(data, "<material database>")
    p = {**cfg.space.defaults(), **ps["parameters"]}
    cfg.space.validate_point(p)
    r = cfg.particles.sphere_radius_mm * 1e-3
    m = contact_matrices(cfg, p, r)  # full-size k: no fidelity similarity scale

    def pairs(m):
        return " ".join(f"{v:.10g}" for row in m for v in row)

    prov = ps["provenance"]
    lines = [
        f"# strawcal material export: parameter set {ps['id']}, verified "
        f"{prov.get('verified_mean_deg', float('nan')):.2f} deg at fidelity {prov.get('fidelity')}",
        f"# {CONVERSION_TEXT}",
        f"# sphere radius {r:g} m (k depends on it); k is the full-size value (no fidelity "
        "similarity scaling); types: 1 = straw, 2 = steel",
        "soft_particles yes",
        "hard_particles yes",
        f"fix m1 all property/global youngsModulus peratomtype {cfg.straw.youngs_modulus_pa:.10g} "
        f"{cfg.steel.youngs_modulus_pa:.10g}",
        f"fix m2 all property/global poissonsRatio peratomtype {cfg.straw.poisson_ratio:.10g} "
        f"{cfg.steel.poisson_ratio:.10g}",
        "fix m3 all property/global coefficientRestitution peratomtypepair 2 " + pairs(m["restitution"]),
        "fix m4 all property/global coefficientFriction peratomtypepair 2 " + pairs(m["friction"]),
        "fix m5 all property/global coefficientRollingFriction peratomtypepair 2 " + pairs(m["rolling_friction"]),
        "fix m6 all property/global cohesionEnergyDensity peratomtypepair 2 " + pairs(m["cohesion"]),
    ]
    return "\n".join(lines) + "\n"
