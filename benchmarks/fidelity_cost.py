"""Cost and seed-to-seed scatter of a fidelity profile on real LIGGGHTS.

Runs the same parameters with N seeds and prints the wall time, sphere count, and the
mean and sd over seeds of the image and profile angles. Usage:

    python benchmarks/fidelity_cost.py --fidelity quick --seeds 5 [--jobs 2] [--set G=0.01]
        [--override fidelity.quick.fill_height_ratio=3.0]
"""

import argparse
import statistics
import time
from pathlib import Path

from strawcal_cli.main import parse_sets

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.errors import ConfigError


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="tiny")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="CODE=VALUE")
    ap.add_argument("--override", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a config value, e.g. fidelity.quick.fill_height_ratio=3.0")
    ap.add_argument("--out", default="runs/bench_fidelity")
    a = ap.parse_args()
    # the CLI's own --set parser: contact parameters by code or name, dotted config keys
    try:
        params, overrides = parse_sets(tuple(a.sets + a.overrides))
        cfg = load_config(overrides=overrides)
    except ConfigError as exc:
        ap.error(str(exc))
    ev = Evaluator(cfg, Path(a.out), fidelity=a.fidelity, jobs=a.jobs, shared_packings=False)  # own fills: whole-run cost
    t0 = time.perf_counter()
    res = ev.evaluate([params] * a.seeds, list(range(1, a.seeds + 1)), a.fidelity)
    wall = time.perf_counter() - t0
    print(f"fidelity {a.fidelity}, parameters {params or 'defaults'}, overrides {a.overrides or 'none'}, "
          f"{a.seeds} seeds, "
          f"{a.jobs} jobs, {wall:.0f} s wall for the batch")
    print(f"{'seed':>5} {'status':>9} {'spheres':>8} {'wall s':>7} {'image deg':>10} {'profile deg':>12}")
    img, prof, walls = [], [], []
    for r in res:
        i = (r.get("image") or {}).get("angle_deg")
        p = (r.get("profile") or {}).get("angle_deg")
        print(f"{r['seed']:>5} {r['status']:>9} {r.get('n_particles') or 0:>8} {r.get('wall_time_s') or 0:7.1f} "
              f"{i if i is None else round(i, 2)!s:>10} {p if p is None else round(p, 2)!s:>12}")
        if r["status"] == "ok":
            img.append(i)
            prof.append(p)
            walls.append(r["wall_time_s"])
    if len(img) > 1:
        print(f"image angle {statistics.mean(img):.2f} +- {statistics.stdev(img):.2f} deg; profile angle "
              f"{statistics.mean(prof):.2f} +- {statistics.stdev(prof):.2f} deg; wall per run "
              f"{statistics.mean(walls):.1f} s (with {a.jobs} runs sharing the cores)")


if __name__ == "__main__":
    main()
