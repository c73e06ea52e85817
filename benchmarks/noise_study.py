"""Where the scatter of a simulated repose test comes from, on real LIGGGHTS.

At the default parameters and seeds 1..N (each run fills its own packing), it splits the
scatter of the angle into:

1. measurement only:
   - the same final piles seen by a second view set, rotated by half a step: the sd of
     (set 1 - set 2) / sqrt(2) is the view-choice error of one set;
   - the extractor's own error on rendered piles of known slope (random spheres filling a
     cone of 30-50 degrees, measured through the same silhouettes as a simulated pile);
2. seed: the between-seed sd of three estimators, the image angle (silhouettes, as a photo
   sees the pile), the profile angle (per-sector envelopes) and a cone fitted to the whole
   heightmap (strawcal.geometric.cone_angle);
3. rest time: how far the angle still moves after the rest criterion stopped the run. Each
   run goes on resting to the times of ``--rest`` (seconds after the lift; the fidelity
   option rest_checkpoints_s) and measures the pile again at each, so one run per seed
   gives every rest time (LIGGGHTS is deterministic: its log matches a run that stops at
   the criterion line for line up to that point). The paper simulates 10 s in all; the
   study prints the total each checkpoint reached.

    python benchmarks/noise_study.py --fidelity quick --seeds 5 [--rest 2,9.5] [--jobs 2]

A standard run rested to 10 s took 1.6 h alone on the 2-core build machine (2.85 h for two
side by side), longer than the runs folder lives on some machines. ``--records DIR`` keeps a small record of each finished run with
rest checkpoints (``<fidelity>_seed<N>.json``: its angles, steps and rms velocities, no
dumps) in a folder that can be committed, and part 3 adds the recorded runs of other seeds
whose run id the current code gives too (the same deck, config and LIGGGHTS), so a study
can grow by a seed or two per session:

    python benchmarks/noise_study.py --fidelity standard --first-seed 4 --seeds 1 \
        --rest 2,8.9 --records benchmarks/records   # and the --set the records were made with
"""

import argparse
import datetime
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from strawcal.campaign import Evaluator
from strawcal.config import load_config, split_sets
from strawcal.dump import Snapshot, read_dump
from strawcal.errors import ConfigError
from strawcal.geometric import cone_angle
from strawcal.render import measure_views
from strawcal.simulate import prepare_run
from strawcal.store import atomic_write_json
from strawcal.verdict import ci95_half_width

# what a record keeps of a run's result.json: enough for part 3, no dumps
RECORD_KEYS = ("run_id", "seed", "fidelity", "status", "reason", "angle_deg", "angle_method", "phases",
               "timestep_s", "simulated_time_s", "wall_time_s", "rest_checkpoints", "n_particles",
               "bulk_density_kg_m3", "particle_density_kg_m3", "density_mode", "liggghts_version",
               "strawcal_version")


def sd(v):
    return statistics.stdev(v) if len(v) > 1 else math.nan


def fmt(v):
    return f"{statistics.mean(v):6.2f} +- {sd(v):5.2f} (n = {len(v)})" if v else "none"


def fmt_ci(v):
    """mean +- sd (n), and the 95 % t interval of the mean."""
    if len(v) < 2:
        return fmt(v)
    h = ci95_half_width(sd(v), len(v))
    m = statistics.mean(v)
    return f"{fmt(v)}, 95 % CI {m - h:+.2f} to {m + h:+.2f}"


def write_records(folder: Path, runs: list[dict]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    today = datetime.date.today().isoformat()
    for r in runs:
        rec = {k: r.get(k) for k in RECORD_KEYS}
        rec["image"] = {"angle_deg": r["image"].get("angle_deg")}
        rec["profile"] = {"angle_deg": r["profile"].get("angle_deg")}
        atomic_write_json(folder / f"{r['fidelity']}_seed{r['seed']}.json", {**rec, "recorded": today})


def read_records(folder: Path, config, fidelity: str, skip_seeds: set[int]) -> list[dict]:
    """The recorded runs of other seeds that the current code would run the same (same run id)."""
    found = []
    for f in sorted(folder.glob(f"{fidelity}_seed*.json")):
        try:
            rec = json.loads(f.read_text())
            seed, run_id = int(rec["seed"]), rec["run_id"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"   not used: {f} (not a run record: {exc})")
            continue
        if seed in skip_seeds:
            continue
        now = prepare_run(config, {}, seed, fidelity)[1]
        if now == run_id:
            found.append(rec)
        else:
            print(f"   not used: {f} (run {run_id}; the current code's run for seed {seed} is {now})")
    return found


def synthetic_cone(angle_deg: float, base_radius: float, r: float, rng) -> Snapshot:
    """Random, non-overlapping-ish spheres filling a cone of slope ``angle_deg`` on z = 0."""
    h = base_radius * math.tan(math.radians(angle_deg))
    vol = math.pi * base_radius**2 * h / 3
    n = int(0.5 * vol / (4 / 3 * math.pi * r**3))
    pts = []
    while len(pts) < n:
        p = rng.uniform([-base_radius, -base_radius, 0], [base_radius, base_radius, h], (4 * n, 3))
        rho = np.hypot(p[:, 0], p[:, 1])
        inside = p[:, 2] + r <= (base_radius - rho) * math.tan(math.radians(angle_deg))
        pts.extend(p[inside & (p[:, 2] >= r)][: n - len(pts)])
    p = np.array(pts)
    return Snapshot(0, {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "radius": np.full(len(p), r)})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="tiny", help="fidelity of the runs (tiny, quick, standard)")
    ap.add_argument("--seeds", type=int, default=5, help="number of seeds, one run each at the defaults")
    ap.add_argument("--first-seed", type=int, default=1,
                    help="the seeds are FIRST..FIRST+N-1 (to add seeds to a study in another session)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time")
    ap.add_argument("--rest", default="2,9.5",
                    help="rest checkpoints in s after the lift ('' for none), e.g. 2,9.5")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a dotted config key (repeatable), e.g. material.straw.density_kg_m3=118.34")
    ap.add_argument("--records", default=None, type=Path,
                    help="folder of run records: write the finished runs' there, add other seeds' to part 3")
    ap.add_argument("--out", default="runs/bench_noise",
                    help="store; <out>/<fidelity> keeps the runs, and a rerun reuses the finished ones")
    a = ap.parse_args()
    try:
        variants = sorted(float(v) for v in a.rest.split(",") if v.strip())
    except ValueError:
        ap.error(f"--rest {a.rest!r}: give times in seconds after the lift, separated by commas")
    try:
        params, over = split_sets(a.sets)
        fid = load_config(overrides=over).fidelity(a.fidelity)
    except ConfigError as exc:
        ap.error(str(exc))
    if params:
        ap.error(f"--set {', '.join(params)}: the study runs at the default contact parameters; "
                 "change a dotted config key instead (parameters.NAME.default)")
    if variants:  # the checkpoints lengthen each run: let its time limit grow with them
        over |= {f"fidelity.{a.fidelity}.rest_checkpoints_s": variants,
                 f"fidelity.{a.fidelity}.timeout_s": round(max(fid.timeout_s, fid.timeout_s * (
                    1 + variants[-1]) / (1 + fid.rest_max_s)))}
    try:
        cfg = load_config(overrides=over)
    except ConfigError as exc:
        ap.error(f"--rest {a.rest!r} --set {' '.join(a.sets)}: {exc}")
    fid = cfg.fidelity(a.fidelity)
    if a.seeds < 1 or a.first_seed < 1:
        ap.error(f"--seeds {a.seeds} --first-seed {a.first_seed}: both must be at least 1")
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    t0 = time.perf_counter()
    ev = Evaluator(cfg, Path(a.out) / a.fidelity, fidelity=a.fidelity, jobs=a.jobs, log=print,
                   shared_packings=False)
    base = ev.evaluate([{}] * len(seeds), seeds, "default rest" + (f", then on to {a.rest} s" if variants else ""))
    m = ev.density
    print(f"\nfidelity {a.fidelity}, default parameters, seeds {seeds[0]}-{seeds[-1]}, particles "
          f"{m.particle_density_kg_m3:.2f} kg/m3 ({m.mode}), {fid.n_views} views per set")

    # 1. measurement only
    ok = [r for r in base if r["status"] == "ok"]
    diffs, set1, set2 = [], [], []
    for r in ok:
        snap = read_dump(Path(r["run_dir"]) / "final.dump")
        v2 = measure_views(snap, None, n_views=fid.n_views, azimuth_offset_deg=90.0 / fid.n_views,
                           band=cfg.flank_band)
        v1 = r["image"]["angle_deg"]
        if v1 is not None and v2["angle_deg"] is not None:
            set1.append(v1)
            set2.append(v2["angle_deg"])
            diffs.append(v1 - v2["angle_deg"])
    print("\n1. measurement only")
    print(f"   view set 1 {fmt(set1)}; set 2 (rotated {90 / fid.n_views:g} deg) {fmt(set2)}")
    if len(diffs) > 1:
        print(f"   view-choice sd of one set: sd(set1 - set2)/sqrt(2) = {sd(diffs) / math.sqrt(2):.2f} deg; "
              f"mean flank sd within a pile {statistics.mean(r['image']['sd_deg'] for r in ok):.2f} deg")
    rng = np.random.default_rng(0)
    r_sph = cfg.particles.sphere_radius_mm * 1e-3
    print("   extractor on rendered cones of known slope (base radius 40 sphere radii):")
    errs = []
    for true in (30.0, 35.0, 40.0, 45.0, 50.0):
        snap = synthetic_cone(true, 40 * r_sph, r_sph, rng)
        got = measure_views(snap, None, n_views=fid.n_views, band=cfg.flank_band)["angle_deg"]
        errs.append(got - true)
        print(f"     {true:4.1f} deg -> {got:6.2f} deg (error {got - true:+.2f})")
    print(f"   extractor error: mean {statistics.mean(errs):+.2f} deg, sd {sd(errs):.2f} deg (n = {len(errs)})")

    # 2. seed, per estimator
    print("\n2. between-seed scatter at the default rest criterion")
    rows = {"image": [], "profile": [], "cone": []}
    for r in ok:
        snap = read_dump(Path(r["run_dir"]) / "final.dump")
        c = cone_angle(snap["x"], snap["y"], snap["z"], snap["radius"])
        rows["image"].append(r["image"]["angle_deg"])
        rows["profile"].append(r["profile"]["angle_deg"])
        if math.isfinite(c.angle_deg):
            rows["cone"].append(c.angle_deg)
    for k, v in rows.items():
        print(f"   {k:>8}: {fmt([x for x in v if x is not None])}")
    bulks = [r["bulk_density_kg_m3"] for r in ok]
    print(f"   bulk density of the fills {fmt(bulks)} kg/m3; failed/standing: "
          f"{len(base) - len(ok)} of {len(base)}")

    # 3. rest time, from the checkpoints of the same runs (and of recorded runs of other seeds)
    if variants and a.records is not None:
        write_records(a.records, [r for r in ok if r.get("rest_checkpoints")])
        recorded = read_records(a.records, ev.config, a.fidelity, set(seeds))
        print(f"\n   records in {a.records}: " + (f"the runs of seeds {', '.join(str(r['seed']) for r in recorded)}"
                                                    " added to part 3" if recorded else "no run of another seed to add"))
        ok = sorted(ok + recorded, key=lambda r: r["seed"])
    if variants and ok:
        def at(r, phase):
            dt = r.get("timestep_s")
            if dt is None:  # a run from before timestep_s: simulated_time_s is its last phase's time
                last = max(int(p["step"]) for p in r["phases"].values() if str(p.get("step", "")).isdigit())
                dt = float(r["simulated_time_s"]) / last
            return int(r["phases"][phase]["step"]) * float(dt)
        t_lift = [at(r, "lifted") for r in ok]
        t_stop = [at(r, "rest") for r in ok]
        v_end = [float(r["phases"]["rest"]["vrms"]) for r in ok]
        print(f"\n3. rest time (the criterion stopped {statistics.mean(b - a for a, b in zip(t_lift, t_stop, strict=True)):.2f}"
              f" s after the lift, at {statistics.mean(t_stop):.2f} s in all; rms velocity there "
              f"{min(v_end):.2g}-{max(v_end):.2g} m/s; n = {len(ok)})")
        for k, v in enumerate(variants):
            cps = [(r, r["rest_checkpoints"][k]) for r in ok
                   if len(r.get("rest_checkpoints") or []) > k and "time_s" in r["rest_checkpoints"][k]]
            if not cps:
                print(f"   {v:g} s after the lift: no run has this checkpoint")
                continue
            totals = [c["time_s"] for _, c in cps]
            vrms = [c["vrms"] for _, c in cps]
            label = f"{v:g} s after the lift"
            print(f"   {label:>22}: {min(totals):.2f}-{max(totals):.2f} s in all, rms velocity "
                  f"{min(vrms):.2g}-{max(vrms):.2g} m/s (n = {len(cps)})")
            for method, key in (("image", "image_angle_deg"), ("profile", "profile_angle_deg")):
                got = [c[key] for _, c in cps if c.get(key) is not None]
                d = [c[key] - r[method]["angle_deg"] for r, c in cps
                     if c.get(key) is not None and r[method].get("angle_deg") is not None]
                print(f"   {label:>22}, {method:>7}: {fmt(got)}; minus the criterion's, same pile: {fmt_ci(d)}")
        print("   per seed, image angle (deg) at the criterion, then at each checkpoint:")
        for r in ok:
            steps = " -> ".join("-" if c.get("image_angle_deg") is None else f"{c['image_angle_deg']:.2f}"
                                for c in r.get("rest_checkpoints") or [])
            print(f"     seed {r['seed']}: {r['image']['angle_deg']:.2f} -> {steps}")
    print(f"\n{time.perf_counter() - t0:.0f} s for the study (finished runs are reused)")


if __name__ == "__main__":
    main()
