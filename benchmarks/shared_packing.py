"""Shared packings (common random numbers) against each point's own fill, on real LIGGGHTS.

Two design points A and B (by default G at 25 % and 75 % of its range, the rest at the
defaults) run with seeds 1..N three ways: each with its own fill ("own", the same seed for
A and B, so the insertion is common but the fill settles under each point's contacts), and
from the shared packing of that seed ("shared", filled once at the defaults). Prints:

- wall time per run: own fill, shared (the lift part) and the packing itself;
- the sd of the paired difference B - A: shared, own with the same seed, and independent
  fills (sqrt(sd_A^2 + sd_B^2) of the own runs);
- the bias of a shared packing against the point's own fill: the mean of shared - own over
  the N seeds, per point, with its 95 % t interval.

    python benchmarks/shared_packing.py --fidelity tiny --seeds 8 [--jobs 2] [--angle image]
"""

import argparse
import math
import statistics
import time
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.verdict import ci95_half_width


def mean_ci(values):
    n = len(values)
    m = statistics.mean(values)
    if n < 2:
        return m, math.nan, math.nan
    half = ci95_half_width(statistics.stdev(values), n)
    return m, m - half, m + half


def angle(r, method):
    if r["status"] != "ok":
        return None
    return (r.get(method) or {}).get("angle_deg")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="tiny")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--low", type=float, default=0.25, help="point A: G at this share of its range")
    ap.add_argument("--high", type=float, default=0.75, help="point B: G at this share of its range")
    ap.add_argument("--out", default="runs/bench_packing")
    a = ap.parse_args()
    cfg = load_config()
    g = cfg.space.factor("G")
    pa = {"G": g.low + a.low * (g.high - g.low)}
    pb = {"G": g.low + a.high * (g.high - g.low)}
    seeds = list(range(1, a.seeds + 1))
    root = Path(a.out) / a.fidelity
    own = Evaluator(cfg, root, fidelity=a.fidelity, jobs=a.jobs, shared_packings=False, log=print)
    shared = Evaluator(cfg, root, fidelity=a.fidelity, jobs=a.jobs, shared_packings=True, log=print)
    t0 = time.perf_counter()
    res = {("own", "A"): own.evaluate([pa] * len(seeds), seeds, "own A"),
           ("own", "B"): own.evaluate([pb] * len(seeds), seeds, "own B")}
    packs = shared.ensure_packings(seeds, "shared")
    res[("shared", "A")] = shared.evaluate([pa] * len(seeds), seeds, "shared A")
    res[("shared", "B")] = shared.evaluate([pb] * len(seeds), seeds, "shared B")
    wall = time.perf_counter() - t0
    m = own.density
    print(f"\nfidelity {a.fidelity}, {len(seeds)} seeds, {a.jobs} jobs sharing the cores, {wall:.0f} s for "
          f"the whole benchmark (finished runs are reused); A: G = {pa['G']:.4f}, B: G = {pb['G']:.4f} "
          f"J/m2; particles {m.particle_density_kg_m3:.2f} kg/m3 ({m.mode})")
    walls = {k: [r["wall_time_s"] for r in v if r["status"] == "ok"] for k, v in res.items()}
    pack_walls = [p["wall_time_s"] for p in packs.values() if p["status"] == "ok"]
    own_w = statistics.mean(walls[("own", "A")] + walls[("own", "B")])
    lift_w = statistics.mean(walls[("shared", "A")] + walls[("shared", "B")])
    pack_w = statistics.mean(pack_walls)
    print(f"wall per run: own fill {own_w:.1f} s; from a shared packing {lift_w:.1f} s "
          f"(+ {pack_w:.1f} s once per seed for the packing); ratio {lift_w / own_w:.2f}")
    bulks = [p["bulk_density_kg_m3"] for p in packs.values() if p["status"] == "ok"]
    print(f"packings' bulk density {statistics.mean(bulks):.2f} +- {statistics.stdev(bulks):.2f} kg/m3 "
          f"(n = {len(bulks)})")
    for method in ("image", "profile"):
        print(f"\n{method} angle")
        print(f"{'seed':>5} {'own A':>8} {'own B':>8} {'shared A':>9} {'shared B':>9}")
        table = {k: [angle(r, method) for r in v] for k, v in res.items()}
        for i, s in enumerate(seeds):
            row = [table[k][i] for k in (("own", "A"), ("own", "B"), ("shared", "A"), ("shared", "B"))]
            print(f"{s:>5} " + " ".join(f"{v:8.2f}" if v is not None else f"{'-':>8}" for v in row))
        ok = [i for i in range(len(seeds)) if all(table[k][i] is not None for k in table)]
        if len(ok) < 3:
            print(f"only {len(ok)} seeds with all four runs ok; no statistics")
            continue
        col = {k: [table[k][i] for i in ok] for k in table}
        d_sh = [b - x for x, b in zip(col[("shared", "A")], col[("shared", "B")], strict=True)]
        d_own = [b - x for x, b in zip(col[("own", "A")], col[("own", "B")], strict=True)]
        sd_ind = math.hypot(statistics.stdev(col[("own", "A")]), statistics.stdev(col[("own", "B")]))
        print(f"n = {len(ok)} seeds. mean B - A: shared {statistics.mean(d_sh):.2f}, own "
              f"{statistics.mean(d_own):.2f} deg")
        print(f"sd of the paired difference B - A: shared packing {statistics.stdev(d_sh):.2f} deg; own "
              f"fills, same seed {statistics.stdev(d_own):.2f} deg; independent fills {sd_ind:.2f} deg")
        for p in ("A", "B"):
            bias = [s - o for s, o in zip(col[("shared", p)], col[("own", p)], strict=True)]
            mb, lo, hi = mean_ci(bias)
            print(f"bias of the shared packing at {p} (shared - own): {mb:+.2f} deg, 95 % CI "
                  f"[{lo:+.2f}, {hi:+.2f}] (sd {statistics.stdev(bias):.2f}, n = {len(bias)})")


if __name__ == "__main__":
    main()
