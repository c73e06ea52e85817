"""Simulations needed to reach a verified mean within 0.42 deg of 42.3 deg: classical chain
(PB 12 + steepest ascent 6 + CCD 23 + verification 3) against Bayesian optimisation, on the
paper stand-in (strawcal.standin: Table 7 main effects, Table 11 quadratic, noise sd 0.25),
over 20 seeds. Prints the table and the medians. Usage: python benchmarks/bo_vs_classic.py
"""

import argparse
import statistics
import tempfile
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.stages.bo import run_bo
from strawcal.stages.ccd import run_ccd
from strawcal.stages.pb import run_pb
from strawcal.stages.steepest import run_steepest
from strawcal.stages.verify import run_verify

BACKEND = "python:strawcal.standin:paper_response"


def classical(cfg, d: Path, tol: float):
    ev = Evaluator(cfg, d, backend=BACKEND, jobs=1)
    run_pb(cfg, d / "pb", evaluator=ev)
    # the paper's significant factors, whatever this seed's PB says (fair to the chain)
    run_steepest(cfg, d / "steepest", pb_dir=d / "pb", factors=["C", "E", "G"], evaluator=ev)
    ccd = run_ccd(cfg, d / "ccd", steepest_dir=d / "steepest", evaluator=ev)
    used = len(list((d / "runs").iterdir()))
    if not ccd.optimum.reachable:
        return used, None, False
    v = run_verify(cfg, d / "verify", ccd_dir=d / "ccd", evaluator=ev)
    used = len(list((d / "runs").iterdir()))
    mean = v.mean_angle_deg
    return used, mean, mean is not None and abs(mean - cfg.campaign.target_angle_deg) <= tol


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    a = ap.parse_args()
    rows = []
    for s in range(1, a.seeds + 1):
        # the stand-in is the paper's response surface: search it over the paper's Table 5 range
        # of G (the embedded default reaches further for real LIGGGHTS at bulk-matched density)
        cfg = load_config(overrides={"campaign.seed": s, "parameters.jkr_surface_energy.high": 0.11})
        tol = 0.01 * cfg.campaign.target_angle_deg
        with tempfile.TemporaryDirectory() as tmp:
            c_used, c_mean, c_ok = classical(cfg, Path(tmp) / "classic", tol)
            ev = Evaluator(cfg, Path(tmp) / "bo", backend=BACKEND, jobs=2)
            b = run_bo(cfg, Path(tmp) / "bo" / "bo", ev, factors=["C", "E", "G"], budget=40)
        b_mean = b.verification["mean_angle_deg"] if b.verification else None
        rows.append((s, c_used, c_mean, c_ok, b.simulations_used, b_mean, b.success))
        c_txt = "no optimum" if c_mean is None else f"{c_mean:.2f}"
        print(f"seed {s:2d}: classical {c_used:3d} sims, verified {c_txt} ({'ok' if c_ok else 'miss'}); "
              f"bo {b.simulations_used:3d} sims, verified "
              f"{b_mean if b_mean is None else round(b_mean, 2)} ({'ok' if b.success else 'miss'})", flush=True)
    c_need = [r[1] if r[3] else float("inf") for r in rows]
    b_need = [r[4] if r[6] else float("inf") for r in rows]
    print(f"\nmedian simulations to a verified mean within 0.42 deg over {len(rows)} seeds "
          f"(inf = not reached): classical {statistics.median(c_need)}, bo {statistics.median(b_need)}; "
          f"reached: classical {sum(r[3] for r in rows)}/{len(rows)}, bo {sum(r[6] for r in rows)}/{len(rows)}")


if __name__ == "__main__":
    main()
