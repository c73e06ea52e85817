"""Local parallel speed-up and Dask overhead on real LIGGGHTS tiny runs.

8 tiny runs (different seeds) with 1 local worker, then 2 local workers, then a Dask
LocalCluster of 2 workers (fresh run folders each time). Prints the wall times, the
2-worker/1-worker ratio, and Dask's extra seconds per run. Run it on an otherwise idle
machine: python benchmarks/parallel_speedup.py [--runs 8]
"""

import argparse
import tempfile
import time
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config


def timed(cfg, root: Path, n: int, **kw) -> float:
    ev = Evaluator(cfg, root, fidelity="tiny", render_views=True, **kw)
    t = time.perf_counter()
    res = ev.evaluate([{"G": 0.02}] * n, list(range(100, 100 + n)), "bench")
    wall = time.perf_counter() - t
    bad = [r["status"] for r in res if r["status"] not in ("ok", "standing")]
    if bad:
        print(f"  warning: {len(bad)} runs did not finish ok: {bad}")
    return wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    a = ap.parse_args()
    cfg = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        t1 = timed(cfg, Path(tmp) / "one", a.runs, jobs=1)
        t2 = timed(cfg, Path(tmp) / "two", a.runs, jobs=2)
        td = timed(cfg, Path(tmp) / "dask", a.runs, jobs=2, executor="dask")
    print(f"{a.runs} tiny runs: 1 local worker {t1:.1f} s, 2 local workers {t2:.1f} s "
          f"(ratio {t2 / t1:.2f}), Dask LocalCluster with 2 workers {td:.1f} s "
          f"(Dask adds {(td - t2) / a.runs:+.2f} s per run, cluster start-up included)")


if __name__ == "__main__":
    main()
