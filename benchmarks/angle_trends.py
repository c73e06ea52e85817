"""Does the simulated angle rise with straw-straw rolling friction and surface energy?

Runs real LIGGGHTS at one fidelity (default quick) over the Table 5 ranges of C (low,
centre, high, at G = 0.01 so that cohesion does not mask friction) and G (low, centre,
high), the other factors at their defaults, and prints a table and the means over seeds
with their standard errors. Usage:

    python benchmarks/angle_trends.py [--fidelity quick] [--jobs 2] [--seeds 1]
        [--levels G=0.11,0.16,0.22,0.3]

``--levels CODE=V1,V2,...`` runs only that factor at those values (the others at their
defaults), widening the config's range where a value lies outside it: how far beyond the
Table 5 range the target lies.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.errors import StrawcalError


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--levels", default=None, metavar="CODE=V1,V2,...")
    ap.add_argument("--out", default="runs/bench_trends")
    a = ap.parse_args()
    cfg = load_config()
    points, labels = [], []
    if a.levels:
        code, _, values = a.levels.partition("=")
        try:
            f = cfg.space.factor(code.strip())
            levels = [float(v) for v in values.split(",")]
        except (StrawcalError, ValueError) as exc:
            ap.error(f"--levels {a.levels!r} must be CODE=V1,V2,... (e.g. G=0.11,0.16): {exc}")
        cfg = load_config(overrides={f"parameters.{f.name}.low": min(f.low, *levels),
                                     f"parameters.{f.name}.high": max(f.high, *levels)})
        for v in levels:
            points.append({f.code: v})
            labels.append((f.code, v))
    else:
        C, G = cfg.space.factor("C"), cfg.space.factor("G")
        for c in (C.low, C.center, C.high):
            points.append({"C": c, "G": 0.01})
            labels.append(("C", c))
        for g in (G.low, G.center, G.high):
            points.append({"C": C.default, "G": g})
            labels.append(("G", g))
    ev = Evaluator(cfg, Path(a.out), fidelity=a.fidelity, jobs=a.jobs)
    pts = [p for p in points for _ in range(a.seeds)]
    seeds = [cfg.campaign.seed + i for _ in points for i in range(a.seeds)]
    t0 = time.perf_counter()
    res = ev.evaluate(pts, seeds, "trends")
    print(f"fidelity {a.fidelity}, {len(res)} runs in {time.perf_counter() - t0:.0f} s wall, jobs {a.jobs}")
    print(f"{'varied':>6} {'value':>7} {'seed':>10} {'status':>9} {'image deg':>10} {'sd':>6} {'profile deg':>12} {'wall s':>7}")
    for (name, v), _p, r in zip([lab for lab in labels for _ in range(a.seeds)], pts, res, strict=True):
        img = r.get("image") or {}
        prof = r.get("profile") or {}
        fmt = lambda x: f"{x:.2f}" if isinstance(x, float) else "-"  # noqa: E731
        print(f"{name:>6} {v:7.3f} {r['seed']:>10} {r['status']:>9} {fmt(img.get('angle_deg')):>10} "
              f"{fmt(img.get('sd_deg')):>6} {fmt(prof.get('angle_deg')):>12} {fmt(r.get('wall_time_s')):>7}")
    print("means over seeds (ok runs):")
    for (name, v), vals in _means([lab for lab in labels for _ in range(a.seeds)], res).items():
        img = [i for i, _ in vals if i is not None]
        prof = [p for _, p in vals if p is not None]
        print(f"  {name} = {v:.3f}: image {_mean_se(img)} deg, profile {_mean_se(prof)} deg "
              f"(n = {len(vals)})")


def _mean_se(xs):
    if not xs:
        return "-"
    m = statistics.fmean(xs)
    se = statistics.stdev(xs) / len(xs) ** 0.5 if len(xs) > 1 else float("nan")
    return f"{m:.2f} +- {se:.2f}"


def _means(labels, res):
    out = {}
    for lab, r in zip(labels, res, strict=True):
        if r["status"] == "ok":
            out.setdefault(lab, []).append(((r.get("image") or {}).get("angle_deg"),
                                            (r.get("profile") or {}).get("angle_deg")))
    return out


if __name__ == "__main__":
    sys.exit(main())
