"""Multi-fidelity calibration against single-fidelity BO at the high fidelity, on the
two-fidelity stand-in of tests/backends.py (``two_fidelity``: the low fidelity biased by -4 deg
and 0.8 of the slope with seed noise of sd 2 deg, cost 1; the high fidelity with sd 3 deg,
cost 20). Both run `strawcal.stages.mfbo.run_mfbo` (one fidelity is plain BO with the same
rules) until a verification at the high fidelity is verified or consistent with a 95 % CI
half-width of at most 2 deg. Prints the total cost per seed and the medians.

    PYTHONPATH=. python benchmarks/mfbo_vs_bo.py --seeds 10
"""

import argparse
import statistics
import tempfile
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.stages.mfbo import run_mfbo

BACKEND = "python:tests.backends:two_fidelity"
COSTS = {"quick": 1.0, "standard": 20.0}
TRUE_G = 0.0715  # the target line at C = 0.14: G = 0.0715 - 0.1 (C - 0.14)


def one(cfg, fids, seed, budget):
    with tempfile.TemporaryDirectory() as tmp:
        evs = {f: Evaluator(cfg, Path(tmp), fidelity=f, backend=BACKEND, jobs=2) for f in fids}
        s = run_mfbo(cfg, Path(tmp) / "mf", evs, factors=["C", "G"], costs={f: COSTS[f] for f in fids},
                     budget=budget, ci_half_width_deg=2.0, seed=seed)
    v = s.verification or {}
    p = s.parameters or {}
    g_err = (p["jkr_surface_energy"] - (TRUE_G - 0.1 * (p["rolling_friction_straw_straw"] - 0.14))) if p else None
    return s.cost_used if s.success else float("inf"), s, v, g_err


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10, help="seeds 1..N (at least 2, for the quartiles)")
    ap.add_argument("--budget", type=float, default=2000.0)
    a = ap.parse_args()
    if a.seeds < 2:
        ap.error(f"--seeds {a.seeds}: the quartiles need at least 2 seeds; give --seeds 2 or more")
    cfg = load_config(overrides={"parameters.jkr_surface_energy.high": 0.11})
    rows = {"mfbo": [], "bo": []}
    for seed in range(1, a.seeds + 1):
        for name, fids in (("mfbo", ["quick", "standard"]), ("bo", ["standard"])):
            cost, s, v, g_err = one(cfg, fids, 1000 * seed, a.budget)
            rows[name].append(cost)
            runs = ", ".join(f"{f} {d['simulations']}" for f, d in s.per_fidelity.items())
            print(f"seed {seed:2d} {name:4s}: cost {cost:6.0f} ({runs}; rho {s.rho:.2f}); "
                  f"{v.get('verdict', 'none')} {v.get('mean_angle_deg', float('nan')):.2f} deg, CI half-width "
                  f"{v.get('ci95_half_width_deg', float('nan')):.2f}; G off the true line by "
                  f"{g_err if g_err is not None else float('nan'):+.4f} J/m2", flush=True)
    for name, costs in rows.items():
        ok = [c for c in costs if c != float("inf")]
        q1, _, q3 = statistics.quantiles(costs, n=4)
        print(f"{name}: median total cost {statistics.median(costs):.0f} (quartiles {q1:.0f}-{q3:.0f}), "
              f"{len(ok)}/{len(costs)} reached the goal within {a.budget:g}")
    print(f"cost ratio mfbo / bo (medians): {statistics.median(rows['mfbo']) / statistics.median(rows['bo']):.2f}")


if __name__ == "__main__":
    main()
