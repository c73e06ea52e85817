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
3. rest time: the same seeds with the default rest criterion, at least 2 s of rest, and a
   10 s total as in the paper (``--rest 2,10``; a value of 10 or more is a total).

    python benchmarks/noise_study.py --fidelity quick --seeds 5 [--rest 2,10] [--jobs 2]
"""

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.dump import Snapshot, read_dump
from strawcal.geometric import cone_angle
from strawcal.render import measure_views


def sd(v):
    return statistics.stdev(v) if len(v) > 1 else math.nan


def fmt(v):
    return f"{statistics.mean(v):6.2f} +- {sd(v):5.2f} (n = {len(v)})" if v else "none"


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
    ap.add_argument("--fidelity", default="tiny")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--rest", default="2,10", help="rest variants in s ('' for none); >= 10: a total")
    ap.add_argument("--out", default="runs/bench_noise")
    a = ap.parse_args()
    cfg = load_config()
    fid = cfg.fidelity(a.fidelity)
    seeds = list(range(1, a.seeds + 1))
    t0 = time.perf_counter()
    ev = Evaluator(cfg, Path(a.out) / a.fidelity, fidelity=a.fidelity, jobs=a.jobs, log=print,
                   shared_packings=False)
    base = ev.evaluate([{}] * len(seeds), seeds, "default rest")
    m = ev.density
    print(f"\nfidelity {a.fidelity}, default parameters, seeds {seeds[0]}-{seeds[-1]}, particles "
          f"{m.particle_density_kg_m3:.2f} kg/m3 ({m.mode}), {fid.n_views} views per set")

    # 1. measurement only
    ok = [r for r in base if r["status"] == "ok"]
    diffs, set1, set2 = [], [], []
    for r in ok:
        snap = read_dump(Path(r["run_dir"]) / "final.dump")
        v2 = measure_views(snap, None, n_views=fid.n_views, azimuth_offset_deg=90.0 / fid.n_views)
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
        got = measure_views(snap, None, n_views=fid.n_views)["angle_deg"]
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

    # 3. rest time
    variants = [float(v) for v in a.rest.split(",") if v.strip()]
    if variants:
        dt_step = [float(r["simulated_time_s"]) / int(r["phases"]["done"]["step"]) for r in ok]
        t_lift = statistics.mean(int(r["phases"]["lifted"]["step"]) * d for r, d in zip(ok, dt_step, strict=True))
        t_rest = statistics.mean(r["simulated_time_s"] - int(r["phases"]["lifted"]["step"]) * d
                                 for r, d in zip(ok, dt_step, strict=True))
        v_end = [float(r["phases"]["rest"]["vrms"]) for r in ok]
        print(f"\n3. rest time (the default criterion stopped {t_rest:.2f} s after the lift, at "
              f"{t_lift + t_rest:.2f} s in all; final rms velocity {min(v_end):.2g}-{max(v_end):.2g} m/s)")
        ref = {r["seed"]: r for r in ok}
        for v in variants:
            rest = v - t_lift if v >= 10 else v
            over = {f"fidelity.{a.fidelity}.rest_min_s": round(rest, 3),
                    f"fidelity.{a.fidelity}.rest_max_s": round(rest + fid.check_interval_s, 3)}
            evv = Evaluator(load_config(overrides=over), Path(a.out) / a.fidelity, fidelity=a.fidelity,
                            jobs=a.jobs, log=print, shared_packings=False)
            res = [r for r in evv.evaluate([{}] * len(seeds), seeds, f"rest {v:g} s") if r["status"] == "ok"]
            label = f"{v:g} s total" if v >= 10 else f"at least {v:g} s of rest"
            v_end = [float(r["phases"]["rest"]["vrms"]) for r in res]
            print(f"   {label:>22}: final rms velocity {min(v_end):.2g}-{max(v_end):.2g} m/s "
                  f"(n = {len(res)})")
            for method in ("image", "profile"):
                d = [r[method]["angle_deg"] - ref[r["seed"]][method]["angle_deg"] for r in res if r["seed"] in ref]
                print(f"   {label:>22}, {method:>7}: {fmt([r[method]['angle_deg'] for r in res])}; "
                      f"minus the default rest, same seed: {fmt(d)}")
    print(f"\n{time.perf_counter() - t0:.0f} s for the study (finished runs are reused)")


if __name__ == "__main__":
    main()
