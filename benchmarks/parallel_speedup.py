"""Local parallel speed-up and Dask overhead on real LIGGGHTS tiny runs.

8 tiny runs (different seeds) with 1 local worker, then 2 local workers, then a Dask
LocalCluster of 2 workers (fresh run folders each time). Prints the wall times, the
2-worker/1-worker ratio, and Dask's extra seconds per run. As a hardware baseline it then
runs the same 8 decks by hand (`liggghts -in`, no strawcal), one at a time and two at a
time: the ratio of those is what two LIGGGHTS processes on this machine allow at best.
Run it on an otherwise idle machine: python benchmarks/parallel_speedup.py [--runs 8]
"""

import argparse
import shutil
import subprocess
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


def by_hand(run_dirs: list[Path], root: Path, jobs: int) -> float:
    """Wall time of the decks run with `liggghts -in`, ``jobs`` processes at a time."""
    dirs = []
    for i, src in enumerate(run_dirs):
        d = root / f"hand{jobs}_{i}"
        d.mkdir(parents=True)
        for f in src.iterdir():
            if f.suffix in (".repose", ".multisphere", ".stl"):
                shutil.copy(f, d / f.name)
        dirs.append(d)
    t = time.perf_counter()
    running: list[subprocess.Popen] = []
    for d in dirs:
        while len(running) >= jobs:
            running.pop(0).wait()
        running.append(subprocess.Popen(["liggghts", "-in", "in.repose"], cwd=d,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    for p in running:
        p.wait()
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    a = ap.parse_args()
    cfg = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        t1 = timed(cfg, Path(tmp) / "one", a.runs, jobs=1)
        t2 = timed(cfg, Path(tmp) / "two", a.runs, jobs=2)
        td = timed(cfg, Path(tmp) / "dask", a.runs, jobs=2, executor="dask")
        decks = sorted(p for p in (Path(tmp) / "one" / "runs").iterdir() if p.is_dir())
        h1 = by_hand(decks, Path(tmp), 1)
        h2 = by_hand(decks, Path(tmp), 2)
    print(f"{a.runs} tiny runs: 1 local worker {t1:.1f} s, 2 local workers {t2:.1f} s "
          f"(ratio {t2 / t1:.2f}), Dask LocalCluster with 2 workers {td:.1f} s "
          f"(Dask adds {(td - t2) / a.runs:+.2f} s per run, cluster start-up included)")
    print(f"the same {len(decks)} decks by hand: 1 at a time {h1:.1f} s, 2 at a time {h2:.1f} s "
          f"(ratio {h2 / h1:.2f}: the machine's own limit for two LIGGGHTS processes)")


if __name__ == "__main__":
    main()
