"""Does the simulated angle rise with straw-straw rolling friction and surface energy?

Runs real LIGGGHTS at one fidelity (default quick) over the Table 5 ranges of C (low,
centre, high, at G = 0.01 so that cohesion does not mask friction) and G (low, centre,
high), the other factors at their defaults, and prints a table and the means over seeds
with their standard errors. Usage:

    python benchmarks/angle_trends.py [--fidelity quick] [--jobs 2] [--seeds 1]
        [--levels G=0.11,0.16,0.22,0.3] [--set KEY=VALUE ...]

``--levels CODE=V1,V2,...`` runs only that factor at those values (the others at their
defaults), widening the config's range where a value lies outside it: how far beyond the
Table 5 range the target lies. ``--levels KEY=V1,...`` with a dotted config key instead
(``apparatus.lift_speed_m_s=0.6,0.2``) runs the defaults under each value of that key.
``--set`` changes the config under every level (a dotted key) or the point (a factor),
e.g. ``--set material.straw.density_mode='"particle"' --set
material.straw.density_kg_m3=110.51`` so that a level of an apparatus key does not trigger
a density match of its own.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config, parse_value, split_sets
from strawcal.errors import StrawcalError
from strawcal.geometric import wall_flanks
from strawcal.verdict import target_from_angles


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--levels", default=None, metavar="CODE=V1,V2,...")
    ap.add_argument("--out", default="runs/bench_trends")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a factor (G=0.1) or dotted config key under every level, repeatable")
    a = ap.parse_args()
    try:
        base, over = split_sets(a.sets)
        cfg = load_config(overrides=over)
        base = {cfg.space.factor(k).code: v for k, v in base.items()}  # names and codes alike
        name, _, values = (a.levels or "").partition("=")
        if name.strip() in {f.name for f in cfg.space.factors}:  # a factor's levels by name: by code
            a.levels = cfg.space.factor(name.strip()).code + "=" + values
    except StrawcalError as exc:
        ap.error(str(exc))
    # one (label, config, point) per level; a dotted key gives each level a config of its own
    levels_of: list[tuple[tuple[str, float], object, dict]] = []
    if a.levels:
        key, _, values = a.levels.partition("=")
        key = key.strip()
        if key in over or ("." not in key and key in base):
            ap.error(f"--levels {key} and --set {key}: give the key once (the levels set it)")
        try:
            levels = [float(v) for v in values.split(",")]
            if "." in key:
                for v in levels:
                    levels_of.append(((key.rsplit(".", 1)[-1], v),
                                      load_config(overrides=over | {key: parse_value(repr(v))}), {}))
            else:
                f = cfg.space.factor(key)
                wide = load_config(overrides=over | {
                    f"parameters.{f.name}.low": min(f.low, *levels),
                    f"parameters.{f.name}.high": max(f.high, *levels)})
                levels_of = [((f.code, v), wide, {f.code: v}) for v in levels]
        except (StrawcalError, ValueError) as exc:
            ap.error(f"--levels {a.levels!r} must be CODE=V1,V2,... (e.g. G=0.11,0.16) or "
                     f"KEY=V1,V2,... with a dotted config key: {exc}")
    else:
        if {"C", "G"} & base.keys():
            ap.error("--set C or G: without --levels the script varies C and G itself; "
                     "give --levels CODE=... to vary one factor under the other's --set")
        C, G = cfg.space.factor("C"), cfg.space.factor("G")
        levels_of = [(("C", c), cfg, {"C": c, "G": 0.01}) for c in (C.low, C.center, C.high)]
        levels_of += [(("G", g), cfg, {"C": C.default, "G": g}) for g in (G.low, G.center, G.high)]
    seeds = [cfg.campaign.seed + i for i in range(a.seeds)]
    labels = [lab for lab, _, _ in levels_of for _ in seeds]
    t0 = time.perf_counter()
    res = []
    try:
        for _, level_cfg, point in levels_of:  # one level after the other, its seeds in parallel
            ev = Evaluator(level_cfg, Path(a.out), fidelity=a.fidelity, jobs=a.jobs)
            res += ev.evaluate([base | point] * len(seeds), seeds, "trends")
    except StrawcalError as exc:
        ap.error(str(exc))
    print(f"fidelity {a.fidelity}, {len(res)} runs in {time.perf_counter() - t0:.0f} s wall, jobs {a.jobs}")
    print(f"{'varied':>6} {'value':>7} {'seed':>10} {'status':>9} {'image deg':>10} {'sd':>6} {'profile deg':>12} {'wall s':>7}")
    for (name, v), r in zip(labels, res, strict=True):
        img = r.get("image") or {}
        prof = r.get("profile") or {}
        fmt = lambda x: f"{x:.2f}" if isinstance(x, float) else "-"  # noqa: E731
        print(f"{name:>6} {v:7.3f} {r['seed']:>10} {r['status']:>9} {fmt(img.get('angle_deg')):>10} "
              f"{fmt(img.get('sd_deg')):>6} {fmt(prof.get('angle_deg')):>12} {fmt(r.get('wall_time_s')):>7}")
    print("means +- standard errors over seeds (ok runs):")
    for (name, v), vals in _means(labels, res).items():
        img = [i for i, _, _ in vals if i is not None]
        prof = [p for _, p, _ in vals if p is not None]
        walled = sum(w for _, _, w in vals)
        print(f"  {name} = {v:.3f}: image {_mean_se(img)} deg, profile {_mean_se(prof)} deg "
              f"(n = {len(vals)}; {walled} partly standing, 2 or more flanks above 70 deg)")


def _mean_se(xs):
    if not xs:
        return "-"
    m = statistics.fmean(xs)
    if len(xs) < 2:
        return f"{m:.2f} (n = 1, no interval)"
    lo, hi = target_from_angles(xs)["ci95_deg"]
    return f"{m:.2f} +- {statistics.stdev(xs) / len(xs) ** 0.5:.2f} (95 % CI {lo:.2f}-{hi:.2f})"


def _means(labels, res):
    out = {}
    for lab, r in zip(labels, res, strict=True):
        if r["status"] == "ok":
            out.setdefault(lab, []).append(((r.get("image") or {}).get("angle_deg"),
                                            (r.get("profile") or {}).get("angle_deg"),
                                            wall_flanks(r.get("image"))[0] >= 2))
    return out


if __name__ == "__main__":
    sys.exit(main())
